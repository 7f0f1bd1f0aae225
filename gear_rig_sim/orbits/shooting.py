"""
Periodic orbits by shooting: Newton on P(z) - z = 0 in the reduced coordinates.

P is the flow map over n forcing periods (``flow.FlowMap``); its Jacobian is the monodromy from
``floquet.monodromy``. Unknowns and residuals are scaled by the finite-difference step of each
coordinate, so that one tolerance means the same for a DTE in m and an angular rate in rad/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model import kernel as K
from .floquet import (Linearisation, free_rotation_multiplier, is_stable, monodromy,
                      multipliers, product_multipliers)
from .flow import FlowMap

#: Newton stops when the residual |P(z) - z| is below this many FD steps in every coordinate
#: (1e-12 m on the DTE, 1e-8 m/s on its rate).
NEWTON_TOL = 1e-2
NEWTON_MAX_ITER = 12


class NoConvergence(RuntimeError):
    """Newton did not reach the tolerance; the message says how far it got."""


@dataclass
class OrbitStats:
    """One period of the orbit, in the sweep's terms (``metrics.WindowStats`` names)."""

    odte_m: float
    dte_rms_m: float
    dte_mean_m: float
    dte_min_m: float
    dte_max_m: float
    separation_fraction: float
    backside_contact_fraction: float
    clutch_in_disengaged_fraction: float
    clutch_out_disengaged_fraction: float


@dataclass
class Orbit:
    """A converged periodic orbit at parameter value ``lam``, with its stability."""

    lam: float
    z: np.ndarray
    period_multiple: int
    stats: OrbitStats
    multipliers: np.ndarray
    monodromy: np.ndarray
    free_rotation_multiplier: float | None
    iterations: int
    residual: float                   # max |P(z) - z| / h_i at the solution
    extra: dict = field(default_factory=dict)

    @property
    def stable(self) -> bool:
        return is_stable(self.multipliers)

    @property
    def max_abs_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers)))


def odte_at(dte: np.ndarray, period: float, dt: float) -> float:
    """
    Eq. (8) at step dt for a periodic DTE sampled uniformly over one period.

    ODTE² is the time average of (x(t + dt) - x(t))² over the period. With x = Σ c_k e^{iω_k t}
    (ω_k = 2πk/T, the samples' trigonometric interpolant) that average is
    Σ |c_k|² · 4 sin²(ω_k dt / 2) (Parseval). A long sweep window samples the orbit at
    equidistributed phases, so its mean over steps tends to the same time average.
    """
    n = len(dte)
    c = np.fft.fft(dte - dte.mean()) / n
    k = np.fft.fftfreq(n, d=1.0 / n)
    if n % 2 == 0:
        # the Nyquist term of a real signal is split between ±n/2 in the interpolant
        w = 4.0 * np.sin(np.pi * k * dt / period) ** 2
        w[n // 2] = 0.5 * (4.0 * np.sin(np.pi * (n / 2) * dt / period) ** 2
                           + 4.0 * np.sin(np.pi * (-n / 2) * dt / period) ** 2)
    else:
        w = 4.0 * np.sin(np.pi * k * dt / period) ** 2
    return math.sqrt(float(np.sum(np.abs(c) ** 2 * w)))


def _refined_extreme(x: np.ndarray, largest: bool) -> float:
    """
    Extreme of a periodic sample sequence, refined by a parabola through the best 3 samples.

    Grazing is located where the extreme crosses ±b, so it needs the extreme between samples.
    """
    i = int(np.argmax(x) if largest else np.argmin(x))
    a, b, c = x[i - 1], x[i], x[(i + 1) % len(x)]
    den = a - 2 * b + c
    if den == 0.0:
        return float(b)
    return float(b - 0.125 * (c - a) ** 2 / den)


def orbit_stats(flow: FlowMap, lin: Linearisation, lam: float) -> OrbitStats:
    """Statistics over one nT of the base flow (which must have been recorded)."""
    dte = lin.base.dte
    acc = lin.base.acc
    n = acc[K.A_N]
    dt = flow.values['dt']
    return OrbitStats(
        odte_m=odte_at(dte, flow.period(lam), dt),
        dte_rms_m=float(np.std(dte)),
        dte_mean_m=float(np.mean(dte)),
        dte_min_m=_refined_extreme(dte, False),
        dte_max_m=_refined_extreme(dte, True),
        separation_fraction=acc[K.A_SEPARATED] / n,
        backside_contact_fraction=acc[K.A_BACKSIDE] / n,
        clutch_in_disengaged_fraction=acc[K.A_IN_DISENGAGED] / n,
        clutch_out_disengaged_fraction=acc[K.A_OUT_DISENGAGED] / n,
    )


def make_orbit(flow: FlowMap, z: np.ndarray, lam: float, lin: Linearisation | None = None,
               iterations: int = 0) -> Orbit:
    """Orbit record at (z, λ): stats, monodromy and multipliers (computes ``lin`` if not given)."""
    if lin is None or lin.base.dte is None:
        lin = monodromy(flow, z, lam, record=True)
    h = flow.chart.fd_scale
    res = float(np.max(np.abs(lin.base.z - z) / h))
    jacs = getattr(lin, 'jacobians', None)
    mu = product_multipliers(jacs) if jacs is not None and len(jacs) > 1 else \
        multipliers(lin.monodromy)
    return Orbit(lam=float(lam), z=np.array(z, dtype=float), period_multiple=flow.period_multiple,
                 stats=orbit_stats(flow, lin, lam), multipliers=mu, monodromy=lin.monodromy,
                 free_rotation_multiplier=free_rotation_multiplier(flow, z, lam),
                 iterations=iterations, residual=res)


def find_orbit(flow: FlowMap, z0: np.ndarray, lam: float, tol: float = NEWTON_TOL,
               max_iter: int = NEWTON_MAX_ITER) -> Orbit:
    """Newton at fixed λ from the guess z0. Raises NoConvergence (with the last residual)."""
    h = flow.chart.fd_scale
    z = np.array(z0, dtype=float)
    d = len(z)
    res_norm = math.inf
    for it in range(1, max_iter + 1):
        lin = monodromy(flow, z, lam, record=True)
        g = (lin.base.z - z) / h
        res_norm = float(np.max(np.abs(g)))
        if res_norm < tol:
            return make_orbit(flow, z, lam, lin, it - 1)
        a = (lin.monodromy - np.eye(d)) * h[None, :] / h[:, None]     # scaled M - I
        try:
            step = np.linalg.solve(a, -g)
        except np.linalg.LinAlgError:
            raise NoConvergence(f'singular M - I at {flow.parameter} = {lam!r} (a fold or '
                                'branch point; use continuation)') from None
        # damp the step while the residual grows: a guess far from the orbit can overshoot
        for _ in range(6):
            trial = z + step * h
            g_new = (flow.flow(trial, lam).z - trial) / h
            if np.max(np.abs(g_new)) < res_norm or np.max(np.abs(step)) < 1.0:
                break
            step *= 0.5
        z = trial
    raise NoConvergence(f'Newton did not converge at {flow.parameter} = {lam!r} in {max_iter} '
                        f'iterations (residual {res_norm:.3g} FD steps, tolerance {tol:g})')


def settle(flow: FlowMap, z0: np.ndarray, lam: float, periods: int) -> np.ndarray:
    """
    Return z after ``periods`` periods of plain integration.

    It is a better guess for a stable orbit.
    """
    if periods <= 0:
        return np.asarray(z0, dtype=float)
    return flow.flow(z0, lam, periods=periods).z
