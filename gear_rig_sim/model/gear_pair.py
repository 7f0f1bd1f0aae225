"""
A spur gear pair with optional one-way clutches at the driver and the load.

The model of the paper's section 2, as implemented (``docs/model.md`` gives the full derivation
and every reading of an ambiguity):

* Degrees of freedom: gear 1, gear 2 and the load (rad, about the nominal rigid-body rotation).
  With an input clutch (CI, CB) the driver is prescribed, ``theta_i = Theta_i sin(p w t)``, and
  ``I1 th1'' = Tc1 - r1 F``; without one the driver is lumped, ``(I1+Ii) th1'' = Ti - r1 F``.
  With an output clutch (CO, CB) ``I2 th2'' = r2 F - Tc2`` and ``Io tho'' = Tc2 - To``;
  without one ``(I2+Io) th2'' = r2 F - To``.
* Mesh force ``F = c (r1 w1 - r2 w2) + k(t) beta``, beta the backlash function of eq. (5) on
  ``DTE = r1 th1 - r2 th2`` with total backlash 2b; k(t) the Fourier series (eq. 4) of a
  rectangular double/single contact wave.
* Clutch torque, eq. (2): ``Kc rel + Cc rel'`` while the relative angle is positive, else 0.
* Excitation at ``p * w``, ``w = 2 pi fm / Z``: a prescribed motion on a prescribed driver, and a
  torque ripple ``-J Theta (p w)^2 sin(p w t)`` on a dynamic DOF of inertia J.

Inputs are the named parameters of :mod:`gear_rig_sim.model.params`, in SI units. The
compiled kernel is :mod:`gear_rig_sim.model.kernel`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

from . import kernel as K
from .params import BY_NAME, ParameterError, check_values, model_defaults


def stiffness_wave(values: Mapping[str, Any]) -> tuple[float, float]:
    """Double- and single-contact stiffness (N/m) of the rectangular wave with mean k0."""
    k0 = values['mesh_stiffness']
    ratio = values['mesh_stiffness_ratio']
    frac = values['contact_ratio'] - 1.0          # fraction of the period in double contact
    k_single = k0 / (frac * ratio + (1.0 - frac))
    return ratio * k_single, k_single


def stiffness_harmonics(values: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """
    Fourier amplitudes k_r and phases phi_r (eq. 4) of the rectangular stiffness wave.

    Double contact occupies ``[0, contact_ratio - 1)`` of each mesh cycle. Returns arrays of
    length R, so that ``k(t) = k0 + sum k_r cos(2 pi r fm t - phi_r)``.
    """
    kd, ks = stiffness_wave(values)
    frac = values['contact_ratio'] - 1.0
    r = np.arange(1, values['mesh_stiffness_harmonics'] + 1, dtype=float)
    a = 2.0 * (kd - ks) * np.sin(2 * np.pi * r * frac) / (2 * np.pi * r)
    b = 2.0 * (kd - ks) * (1.0 - np.cos(2 * np.pi * r * frac)) / (2 * np.pi * r)
    return np.hypot(a, b), np.arctan2(b, a)


@dataclass(frozen=True)
class GearPair:
    """The validated model values, their derived constants and the packed kernel vector."""

    values: dict
    p: np.ndarray

    @classmethod
    def from_values(cls, values: Mapping[str, Any] | None = None, **overrides) -> 'GearPair':
        merged = dict(values or {})
        merged.update(overrides)
        full = validate(merged)
        return cls(full, pack(full))

    # convenience accessors
    @property
    def clutch_in(self) -> bool:
        return self.values['clutch_config'] in ('CI', 'CB')

    @property
    def clutch_out(self) -> bool:
        return self.values['clutch_config'] in ('CO', 'CB')

    @property
    def half_backlash(self) -> float:
        return 0.5 * self.values['backlash']

    @property
    def dt(self) -> float:
        return self.values['dt']

    def static_dte(self) -> float:
        v = self.values
        return (self.half_backlash
                + v['input_torque'] / (v['gear1_base_radius'] * v['mesh_stiffness']))

    def static_equilibrium(self, phase: float = 0.0) -> np.ndarray:
        """
        Return the state of static equilibrium at k0.

        Teeth in contact under Ti, clutches wound to Ti/Kc.
        """
        v = self.values
        r1, r2 = v['gear1_base_radius'], v['gear2_base_radius']
        ti = v['input_torque']
        to = r2 / r1 * ti
        y = np.zeros(6)
        if self.clutch_in:
            theta_i = self.p[K.P_THETA_I] * math.sin(
                2 * math.pi * v['excitation_order'] * phase / v['gear1_teeth'])
            y[0] = theta_i - ti / v['clutch_stiffness']
        y[1] = (r1 * y[0] - self.static_dte()) / r2
        y[2] = y[1] - to / v['clutch_stiffness'] if self.clutch_out else y[1]
        return y

    def new_clock(self, mesh_frequency: float | None = None, phase: float = 0.0) -> np.ndarray:
        f = self.values['mesh_frequency'] if mesh_frequency is None else mesh_frequency
        return np.array([phase, f, f, 0.0])

    def natural_frequencies(self, stiffness: float | None = None) -> np.ndarray:
        """
        Return the undamped natural frequencies (Hz) of the linearised system.

        Teeth and clutches engaged.
        """
        m, k, _ = linear_system(self.values, stiffness)
        w2 = np.linalg.eigvals(np.linalg.solve(m, k)).real
        return np.sort(np.sqrt(np.clip(w2, 0.0, None))) / (2 * np.pi)


def pack(v: Mapping[str, Any]) -> np.ndarray:
    """Return the kernel's parameter vector from a complete, checked value set."""
    p = np.zeros(K.P_SIZE)
    cfg = v['clutch_config']
    cin, cout = cfg in ('CI', 'CB'), cfg in ('CO', 'CB')
    r1, r2 = v['gear1_base_radius'], v['gear2_base_radius']
    i1, i2, ii, io = v['gear1_inertia'], v['gear2_inertia'], v['driver_inertia'], v['load_inertia']
    p[K.P_R1], p[K.P_R2] = r1, r2
    p[K.P_J1] = i1 if cin else i1 + ii
    p[K.P_J2] = i2 if cout else i2 + io
    p[K.P_JO] = io
    p[K.P_HALF_B] = 0.5 * v['backlash']
    p[K.P_K0] = v['mesh_stiffness']
    p[K.P_C] = mesh_damping(v)
    p[K.P_DAMP_GAP] = 1.0 if v['mesh_damping_in_backlash'] else 0.0
    p[K.P_KC] = v['clutch_stiffness']
    # eq. (6) gives one clutch damping, Cc = 2 zeta_c sqrt(Kc Ii), for both clutches
    p[K.P_CC1] = p[K.P_CC2] = clutch_damping(v)
    p[K.P_CLAMP] = 1.0 if v['clutch_torque_clamp'] else 0.0
    p[K.P_TI] = v['input_torque']
    p[K.P_TO] = r2 / r1 * v['input_torque']
    p[K.P_CLUTCH_IN] = 1.0 if cin else 0.0
    p[K.P_CLUTCH_OUT] = 1.0 if cout else 0.0
    exc, amp = v['excitation'], v['excitation_amplitude']
    p[K.P_THETA_I] = amp / r1 if exc in ('driver', 'both') else 0.0
    p[K.P_THETA_O] = amp / r2 if exc in ('load', 'both') else 0.0
    p[K.P_TEETH] = v['gear1_teeth']
    p[K.P_ORDER] = v['excitation_order']
    p[K.P_DT] = v['dt']
    p[K.P_METHOD] = K.METHOD_RK4 if v['integrator'] == 'rk4' else K.METHOD_DP5
    p[K.P_RAMP] = v['speed_ramp_rate']
    p[K.P_DTE_LIMIT] = v['fault_dte_limit']
    p[K.P_VEL_LIMIT] = v['fault_velocity_limit']
    kr, phi = stiffness_harmonics(v)
    n = len(kr)
    p[K.P_NHARM] = n
    # k_r cos(r th - phi_r) = (k_r cos phi_r) cos(r th) + (k_r sin phi_r) sin(r th)
    p[K.P_HARM:K.P_HARM + n] = kr * np.cos(phi)
    p[K.P_HARM + K.MAX_HARMONICS:K.P_HARM + K.MAX_HARMONICS + n] = kr * np.sin(phi)
    return p


def mesh_damping(v: Mapping[str, Any]) -> float:
    """Eq. (6): c = 2 zeta sqrt(k0 / (r1^2/I1 + r2^2/I2)), with the gear inertias, N s/m."""
    inv_m = v['gear1_base_radius'] ** 2 / v['gear1_inertia'] + \
        v['gear2_base_radius'] ** 2 / v['gear2_inertia']
    return 2.0 * v['mesh_damping_ratio'] * math.sqrt(v['mesh_stiffness'] / inv_m)


def clutch_damping(v: Mapping[str, Any]) -> float:
    """Eq. (6): Cc = 2 zeta_c sqrt(Kc Ii), N m s/rad."""
    return 2.0 * v['clutch_damping_ratio'] * math.sqrt(v['clutch_stiffness'] * v['driver_inertia'])


def peak_stiffness(v: Mapping[str, Any]) -> float:
    """Largest value of the truncated series k(t) over a mesh cycle, N/m."""
    kr, phi = stiffness_harmonics(v)
    th = np.linspace(0.0, 2 * np.pi, 2001)
    r = np.arange(1, len(kr) + 1)[:, None]
    k = v['mesh_stiffness'] + (kr[:, None] * np.cos(r * th - phi[:, None])).sum(axis=0)
    return float(k.max())


def linear_system(v: Mapping[str, Any], stiffness: float | None = None):
    """
    Mass, stiffness and damping matrices linearised with the teeth and clutches engaged.

    DOFs ``[theta1, theta2]`` plus ``theta_o`` with an output clutch. ``stiffness`` defaults to k0.
    """
    cfg = v['clutch_config']
    cin, cout = cfg in ('CI', 'CB'), cfg in ('CO', 'CB')
    k = v['mesh_stiffness'] if stiffness is None else stiffness
    r1, r2 = v['gear1_base_radius'], v['gear2_base_radius']
    n = 3 if cout else 2
    m = np.zeros((n, n))
    kk = np.zeros((n, n))
    cc = np.zeros((n, n))
    m[0, 0] = v['gear1_inertia'] + (0.0 if cin else v['driver_inertia'])
    m[1, 1] = v['gear2_inertia'] + (0.0 if cout else v['load_inertia'])
    g = np.array([[r1 * r1, -r1 * r2], [-r1 * r2, r2 * r2]])
    kk[:2, :2] += k * g
    cc[:2, :2] += mesh_damping(v) * g
    kc, ccl = v['clutch_stiffness'], clutch_damping(v)
    if cin:
        kk[0, 0] += kc
        cc[0, 0] += ccl
    if cout:
        m[2, 2] = v['load_inertia']
        sub = np.array([[1.0, -1.0], [-1.0, 1.0]])
        kk[1:, 1:] += kc * sub
        cc[1:, 1:] += ccl * sub
    return m, kk, cc


def _tableau(method: str):
    if method == 'rk4':
        a = np.array([[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]], float)
        b = np.array([1, 2, 2, 1], float) / 6
    else:
        a = np.zeros((6, 6))
        a[1, 0] = K.A21
        a[2, :2] = K.A31, K.A32
        a[3, :3] = K.A41, K.A42, K.A43
        a[4, :4] = K.A51, K.A52, K.A53, K.A54
        a[5, :5] = K.A61, K.A62, K.A63, K.A64, K.A65
        b = np.array([K.B1, 0.0, K.B3, K.B4, K.B5, K.B6])
    return a, b


@lru_cache(maxsize=None)
def stability_polynomial(method: str) -> np.ndarray:
    """
    Return the coefficients of the stability polynomial R(z) of a scheme, highest power first.

    R(z) = 1 + z b^T (I - z A)^-1 1 = sum_j b^T A^(j-1) 1 z^j. A is strictly lower triangular for
    an explicit scheme, so the series ends at z^s.
    """
    a, b = _tableau(method)
    coeffs = [1.0]
    v = np.ones(len(b))
    for _ in range(len(b)):
        coeffs.append(float(b @ v))
        v = a @ v
    return np.array(coeffs[::-1])


def amplification(method: str, z) -> np.ndarray:
    """|R(z)| of the explicit scheme for an array of z."""
    return np.abs(np.polyval(stability_polynomial(method), np.asarray(z)))


def stable_dt_limit(v: Mapping[str, Any]) -> tuple[float, float]:
    """
    Return the largest stable dt (s) and the stiffest mode (Hz) of the linearised system.

    Both at peak stiffness.
    """
    m, k, c = linear_system(v, peak_stiffness(v))
    n = len(m)
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    lam = np.linalg.eigvals(a)
    # drop the free rigid-body modes (a defective double zero, which rounding splits into
    # +-1e-4 rad/s or so): the ODE is neutral there, and no dt is stable on a positive root
    lam = lam[np.abs(lam) > 1e-6 * max(1.0, np.abs(lam).max())]
    f_max = float(np.abs(lam).max() / (2 * np.pi))
    method = v['integrator']

    def stable(dt):
        return bool(np.all(amplification(method, lam * dt) <= 1.0 + 1e-12))

    lo, hi = 0.0, 1.0 / np.abs(lam).max()
    while stable(hi):
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo, f_max


def check_stability(v: Mapping[str, Any]) -> None:
    """Refuse a dt for which the scheme is unstable on the stiffest linearised mode."""
    limit, f_max = stable_dt_limit(v)
    if v['dt'] > limit:
        raise ParameterError(
            'dt', f'{v["dt"]:g} s is unstable for {v["integrator"]} on the stiffest mode '
            f'({f_max:.0f} Hz at peak mesh stiffness); it needs dt <= {limit:.3g} s')


#: Fewer integration steps than this per mesh period resolve the stiffness wave too coarsely to
#: trust (the rectangular wave's harmonics need several steps each); it is allowed, with a warning.
MIN_STEPS_PER_MESH_PERIOD = 10


def coarse_step_warning(mesh_frequency: float, dt: float) -> str | None:
    """
    Return a warning if ``dt`` is too long for the mesh period at ``mesh_frequency``.

    None when it is not, or when ``mesh_frequency`` is not positive.
    """
    if mesh_frequency <= 0:
        return None
    steps = 1.0 / (mesh_frequency * dt)
    if steps >= MIN_STEPS_PER_MESH_PERIOD:
        return None
    return (f'mesh_frequency {mesh_frequency:g} Hz with dt {dt:g} s is {steps:.3g} steps per mesh '
            f'period (fewer than {MIN_STEPS_PER_MESH_PERIOD}): the stiffness wave is not '
            'resolved, so the results are not to be trusted; lower dt')


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """
    Check a complete or partial set of model values, merged over the defaults.

    Raises :class:`ParameterError` naming the first offending parameter. Checks combinations as
    well as single values, including integrator stability of the stiffest linearised mode.
    Returns the complete, coerced model value set; names of sim_node settings are ignored.
    """
    full = model_defaults()
    full.update(check_values({k: v for k, v in values.items() if BY_NAME.get(k) is None
                              or BY_NAME[k].group == 'model'}))
    check_stability(full)
    return full
