"""
What the linearised model says (teeth and clutches engaged), for the verdicts.

The numbers the verdicts set the sweeps against, computed from the model rather than from sweep
rows.
"""
from __future__ import annotations

import math

import numpy as np

from ..model.gear_pair import linear_system, stable_dt_limit
from ..model.params import model_defaults
from .cases import KC_NOM


def mesh_mode_frequency(values: dict) -> float:
    """
    Return the frequency (Hz) of the mesh mode of the linearised model.

    The mesh mode is the linearised mode (teeth and clutches engaged) that stores the largest
    fraction of its strain energy in the mesh, whatever the clutch stiffness.
    """
    m, k, _ = linear_system(values)
    r1, r2 = values['gear1_base_radius'], values['gear2_base_radius']
    s = 1.0 / np.sqrt(np.diag(m))                  # M is diagonal
    w2, q = np.linalg.eigh(k * s[:, None] * s[None, :])
    best = (-1.0, 0.0)
    for i in range(len(w2)):
        if w2[i] <= 1e-9 * w2.max():
            continue                               # the rigid-body mode
        phi = q[:, i] * s
        share = values['mesh_stiffness'] * (r1 * phi[0] - r2 * phi[1]) ** 2 / (phi @ k @ phi)
        if share > best[0]:
            best = (share, math.sqrt(w2[i]) / (2 * math.pi))
    return best[1]


def kc_dt_limit_multiple(dt: float) -> float:
    """Largest clutch stiffness multiple (CB) for which dt passes the stability check."""
    v = model_defaults()
    v['clutch_config'] = 'CB'
    v['dt'] = dt

    def ok(mult):
        v['clutch_stiffness'] = KC_NOM * mult
        return stable_dt_limit(v)[0] >= dt

    lo, hi = 1.0, 1e7
    if not ok(lo):
        return 0.0
    for _ in range(50):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def excitation_transfer(cfg: str, side: str, f_lo: float, f_hi: float, n: int = 41) -> dict:
    """
    Return the smallest and largest |gear-1 vibration| / Theta over f_lo..f_hi Hz.

    Of the linearised system (teeth, clutches engaged) under the model's excitation (prescribed
    driver with an input clutch, else a torque ripple J Theta w^2), at ``n`` geometrically spaced
    shaft frequencies f_lo..f_hi Hz.
    """
    v = model_defaults()
    v['clutch_config'] = cfg
    mm, kk, cc = linear_system(v)
    cin, cout = cfg in ('CI', 'CB'), cfg in ('CO', 'CB')
    kc, ccl = v['clutch_stiffness'], 2 * v['clutch_damping_ratio'] * math.sqrt(
        v['clutch_stiffness'] * v['driver_inertia'])
    out = []
    for f in np.geomspace(f_lo, f_hi, n):
        w = 2 * math.pi * f
        rhs = np.zeros(len(mm), dtype=complex)
        if side == 'driver':
            if cin:
                rhs[0] = kc + 1j * w * ccl
            else:
                rhs[0] = mm[0, 0] * w * w
        else:
            idx = 2 if cout else 1
            rhs[idx] = mm[idx, idx] * w * w
        q = np.linalg.solve(kk - w * w * mm + 1j * w * cc, rhs)
        out.append(abs(q[0]))
    return {'f_lo_hz': f_lo, 'f_hi_hz': f_hi, 'min': float(min(out)), 'max': float(max(out))}
