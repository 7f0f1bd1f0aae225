"""
An independent, plain-Python statement of the gear pair's equations, for checking the kernel.

Written from the paper's equations (1), (2), (5), (7) and the choices in docs/model.md, sharing
no code with ``gear_rig_sim.model.kernel`` but the parameter values. Time-based (constant mesh
frequency), so it also serves ``scipy.integrate.solve_ivp``.
"""
import math

import numpy as np

from gear_rig_sim.model.gear_pair import clutch_damping, mesh_damping, stiffness_harmonics


class Reference:
    def __init__(self, values, fm):
        v = dict(values)
        self.v = v
        self.fm = fm
        self.cin = v['clutch_config'] in ('CI', 'CB')
        self.cout = v['clutch_config'] in ('CO', 'CB')
        self.r1, self.r2 = v['gear1_base_radius'], v['gear2_base_radius']
        self.b = v['backlash'] / 2
        self.kr, self.phi = stiffness_harmonics(v)
        self.c = mesh_damping(v)
        self.cc = clutch_damping(v)
        self.kc = v['clutch_stiffness']
        self.ti = v['input_torque']
        self.to = self.r2 / self.r1 * self.ti
        amp = v['excitation_amplitude']
        self.th_i = amp / self.r1 if v['excitation'] in ('driver', 'both') else 0.0
        self.th_o = amp / self.r2 if v['excitation'] in ('load', 'both') else 0.0
        self.w = v['excitation_order'] * 2 * math.pi * fm / v['gear1_teeth']
        self.j1 = v['gear1_inertia'] + (0 if self.cin else v['driver_inertia'])
        self.j2 = v['gear2_inertia'] + (0 if self.cout else v['load_inertia'])
        self.jo = v['load_inertia']
        self.gap_damping = v['mesh_damping_in_backlash']
        self.clamp = v['clutch_torque_clamp']

    def k(self, t):
        r = np.arange(1, len(self.kr) + 1)
        return self.v['mesh_stiffness'] + float(np.sum(
            self.kr * np.cos(2 * math.pi * r * self.fm * t - self.phi)))

    def clutch(self, rel, rate):
        if rel <= 0:
            return 0.0
        t = self.kc * rel + self.cc * rate
        return max(t, 0.0) if self.clamp else t

    def f(self, t, y):
        q1, q2, qo, w1, w2, wo = y
        x = self.r1 * q1 - self.r2 * q2
        xd = self.r1 * w1 - self.r2 * w2
        if x > self.b:
            beta = x - self.b
        elif x < -self.b:
            beta = x + self.b
        else:
            beta = 0.0
        damp = self.c * xd if (beta != 0.0 or self.gap_damping) else 0.0
        force = self.k(t) * beta + damp
        s = math.sin(self.w * t)
        if self.cin:
            qi = self.th_i * s
            wi = self.th_i * self.w * math.cos(self.w * t)
            a1 = (self.clutch(qi - q1, wi - w1) - self.r1 * force) / self.j1
        else:
            a1 = (self.ti - self.r1 * force - self.j1 * self.th_i * self.w ** 2 * s) / self.j1
        if self.cout:
            tc2 = self.clutch(q2 - qo, w2 - wo)
            a2 = (self.r2 * force - tc2) / self.j2
            ao = (tc2 - self.to - self.jo * self.th_o * self.w ** 2 * s) / self.jo
        else:
            a2 = (self.r2 * force - self.to - self.j2 * self.th_o * self.w ** 2 * s) / self.j2
            ao = a2
        return np.array([w1, w2, wo, a1, a2, ao])

    def dte(self, y):
        return self.r1 * y[0] - self.r2 * y[1]


# Butcher tableau of Dormand and Prince (1980), 5th-order weights, typed from the literature.
DP_A = [[],
        [1 / 5],
        [3 / 40, 9 / 40],
        [44 / 45, -56 / 15, 32 / 9],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]]
DP_B = [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]
DP_C = [0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1]


def dp5_step(f, t, y, h):
    ks = []
    for i in range(6):
        yi = y + h * sum((a * k for a, k in zip(DP_A[i], ks)), np.zeros_like(y))
        ks.append(f(t + DP_C[i] * h, yi))
    return y + h * sum(b * k for b, k in zip(DP_B, ks))


def dte_stats(dte, dte_before, half_backlash):
    """Window statistics of DTE samples by plain numpy formulas (eq. 8 and the rest)."""
    dte = np.asarray(dte, dtype=float)
    diffs = np.diff(dte, prepend=dte_before)
    return {
        'steps': int(dte.size),
        'odte_m': float(np.sqrt(np.mean(diffs * diffs))),
        'dte_rms_m': float(np.std(dte)),
        'dte_mean_m': float(np.mean(dte)),
        'dte_min_m': float(dte.min()),
        'dte_max_m': float(dte.max()),
        'backside_contact_fraction': float(np.mean(dte < -half_backlash)),
        'separation_fraction': float(np.mean(np.abs(dte) <= half_backlash)),
    }
