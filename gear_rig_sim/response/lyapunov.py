"""
Largest Lyapunov exponent of a sweep point from the rig's own kernel (Benettin's method).

Two copies of the state run side by side on the same clock (same step T/N as the Poincare
section, so each renormalisation falls on a section point). Their separation is measured on the
reduced coordinates of :mod:`.poincare` divided by the orbit's range: the free rigid-body rotation
of NC and CO is neutral and invisible there, so it cannot fake or mask growth. After each forcing
period the log of the growth is summed and the perturbation (the full state difference) is
scaled back to ``eps``. The first ``discard`` periods are not counted: they let the perturbation
turn into the most-expanding direction.

The estimate is ``sum log(d_k / eps) / (K T)`` in 1/s. Its statistical error falls like 1/K;
for a periodic orbit it converges to the (negative) largest Floquet exponent, for a
quasi-periodic one to 0 (slowly), and for chaos to a positive value. A separation that reaches
a fault (a copy leaves the kernel's limits) stops the run early; the estimate then uses the
periods done.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model import kernel as K
from ..model.gear_pair import GearPair
from .poincare import reduced_into, reduced_size, strobe_copy


@njit(cache=True)
def _distance(ya, yb, clock, p, scale, ra, rb):
    reduced_into(ya, clock, p, ra)
    reduced_into(yb, clock, p, rb)
    s = 0.0
    for j in range(ra.shape[0]):
        d = (rb[j] - ra[j]) / scale[j]
        s += d * d
    return math.sqrt(s)


@njit(cache=True)
def _benettin(ya, clock, p, n_steps, periods, discard, scale, eps, direction, history):
    """Return (sum of logs over counted periods, periods counted). Mutates its arguments."""
    d_out = np.empty(0)
    acc = np.zeros(K.A_SIZE)
    ra = np.empty(scale.shape[0])
    rb = np.empty(scale.shape[0])
    # initial perturbation: ``direction`` in the full state, scaled to eps on the reduced norm
    yb = ya + direction
    d = _distance(ya, yb, clock, p, scale, ra, rb)
    if not d > 0.0:
        return 0.0, 0
    for j in range(6):
        yb[j] = ya[j] + (yb[j] - ya[j]) * eps / d
    total = 0.0
    counted = 0
    for k in range(periods):
        cb = clock.copy()
        status, _ = K.advance(ya, clock, p, n_steps, d_out, acc)
        if status != K.STATUS_OK:
            break
        status, _ = K.advance(yb, cb, p, n_steps, d_out, acc)
        if status != K.STATUS_OK:
            break
        d = _distance(ya, yb, clock, p, scale, ra, rb)
        if not d > 0.0:
            break
        if k >= discard:
            total += math.log(d / eps)
            counted += 1
            history[counted - 1] = total
        for j in range(6):
            yb[j] = ya[j] + (yb[j] - ya[j]) * eps / d
    return total, counted


@dataclass(frozen=True)
class LyapunovEstimate:
    exponent_per_s: float           # NaN when no period was counted
    period_s: float
    periods: int                    # periods counted
    running_per_s: np.ndarray       # the estimate after each counted period (convergence)

    @property
    def per_period(self) -> float:
        return self.exponent_per_s * self.period_s


def largest_lyapunov(model: GearPair, y: np.ndarray, clock: np.ndarray, periods: int,
                     scale: np.ndarray, discard: int = 10, eps: float = 1e-7,
                     seed: int = 0, min_steps_per_period: int = 1) -> LyapunovEstimate:
    """
    Benettin's estimate over ``periods`` forcing periods from copies of ``y`` and ``clock``.

    ``scale`` is the per-coordinate normaliser of the reduced state (the section's orbit
    scale); ``eps`` is the perturbation in those units (1e-7 of the orbit's range: far above
    rounding, far below the orbit, so the growth is the linearised one).
    """
    period, n, p, ya, cc = strobe_copy(model, y, clock, min_steps_per_period)
    rng = np.random.default_rng(seed)
    # a random direction with every state component at its own scale, so none dominates
    ang = float(np.max(scale[~_velocity_mask(model)])) / model.values['gear1_base_radius']
    vel = float(np.max(scale[_velocity_mask(model)])) / model.values['gear1_base_radius']
    direction = rng.standard_normal(6) * np.array([ang, ang, ang, vel, vel, vel]) * 1e-3
    history = np.full(max(periods - discard, 0), np.nan)
    total, counted = _benettin(ya, cc, p, n, periods, discard, np.asarray(scale, float),
                               eps, direction, history)
    if counted == 0:
        return LyapunovEstimate(float('nan'), period, 0, np.empty(0))
    running = history[:counted] / (np.arange(1, counted + 1) * period)
    return LyapunovEstimate(float(total / (counted * period)), period, int(counted), running)


def _velocity_mask(model: GearPair) -> np.ndarray:
    return np.array([False, True] * (reduced_size(model) // 2))
