"""
Poincare sections of the rig's response, exact in time, and their classification.

**Forcing period.** The equations are periodic in time with the mesh stiffness (1/fm) and, with an
excitation of order p, with the excitation (Z / (p fm)); their common period is
``T = Z / (gcd(Z, p) fm)``, and ``T = 1 / fm`` without excitation (Z = gear1 teeth).

**Exact strobe.** T is rarely a whole number of the model's dt, so the section is run on a copy of
the state and clock with the same compiled kernel and a step ``h = T / N``,
``N = ceil(T / dt)`` (so ``h <= dt``: never coarser, hence never less stable, than the sweep).
The kernel integrates the mesh phase, so after N steps the phase has advanced by exactly
``fm T`` cycles up to rounding (~1e-13 cycle); every section point is at the same forcing phase.

**Phase.** The section starts at the next forcing phase 0 after the given state (mesh phase a
whole multiple of the forcing period's cycles), reached on the copy with one short run of
``ceil(t / dt)`` equal steps, so every point and both sweep directions strobe at the same phase of
the stiffness and the excitation (a bifurcation diagram needs that).

**Coordinates.** Without a prescribed driver the free rigid-body rotation drifts, and raw
angles never repeat. The section is taken on the coordinates the dynamics depend on (see
:func:`reduced_state`), all as lengths along the line of action: DTE and its rate; with an input
clutch ``r1 (theta_i - theta1)`` and its rate; with an output clutch ``r2 (theta2 - theta_o)``
and its rate. These determine the future uniquely in every clutch configuration.

**Classification** (:func:`classify_section`), on the section points divided by the orbit's own
range (DTE range, and DTE-rate range for the rates, over the Poincare window):

* ``period-n`` for the smallest n <= ``max_period`` with ``max_k |X[k+n] - X[k]| <=
  max(orbit_tolerance, section_tolerance * spread)``, spread being the largest range of a
  coordinate over the section; n = 1 is period-1;
* otherwise ``chaotic`` when the largest Lyapunov exponent per forcing period exceeds
  ``chaos_threshold``, ``undetermined`` when it is below ``-chaos_threshold`` (the section is
  still converging: a settling transient, not a steady response), else ``quasi-periodic``;
* without an exponent, a nearest-neighbour divergence rate of the section itself stands in
  for it (:func:`section_divergence`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model import kernel as K
from ..model.gear_pair import GearPair

CLASSES = ('period-1', 'period-n', 'quasi-periodic', 'chaotic', 'undetermined')


def forcing_cycles(model: GearPair) -> int:
    """Mesh cycles in one forcing period: Z / gcd(Z, p) with an excitation, 1 without."""
    p = model.p
    if p[K.P_THETA_I] == 0.0 and p[K.P_THETA_O] == 0.0:
        return 1
    teeth, order = int(p[K.P_TEETH]), int(p[K.P_ORDER])
    return teeth // math.gcd(teeth, order)


def forcing_period(model: GearPair, mesh_frequency: float) -> float:
    """T = Z / (gcd(Z, p) fm) with an excitation, 1 / fm without (s)."""
    return forcing_cycles(model) / mesh_frequency


def steps_per_period(period: float, dt: float, minimum: int = 1) -> int:
    """N = ceil(T / dt): the section step T/N is never longer than the model's dt."""
    return max(int(minimum), int(math.ceil(period / dt * (1 - 1e-12))))


@njit(cache=True)
def reduced_into(y, clock, p, out):
    """Fill ``out`` with the coordinates the dynamics depend on (module docstring), m and m/s."""
    r1 = p[K.P_R1]
    r2 = p[K.P_R2]
    out[0] = r1 * y[0] - r2 * y[1]
    out[1] = r1 * y[3] - r2 * y[4]
    j = 2
    if p[K.P_CLUTCH_IN] > 0.5:
        # the prescribed driver, theta_i = Theta_i sin(p w t), at the clock's phase
        k = K.TWO_PI * p[K.P_ORDER] / p[K.P_TEETH]
        ang = k * clock[K.C_PHASE]
        w_exc = k * clock[K.C_FM]
        out[j] = r1 * (p[K.P_THETA_I] * math.sin(ang) - y[0])
        out[j + 1] = r1 * (p[K.P_THETA_I] * w_exc * math.cos(ang) - y[3])
        j += 2
    if p[K.P_CLUTCH_OUT] > 0.5:
        out[j] = r2 * (y[1] - y[2])
        out[j + 1] = r2 * (y[4] - y[5])


def reduced_size(model: GearPair) -> int:
    return 2 + 2 * int(model.clutch_in) + 2 * int(model.clutch_out)


def reduced_state(model: GearPair, y: np.ndarray, clock: np.ndarray) -> np.ndarray:
    """Return the section coordinates of one state (m, m/s): see the module docstring."""
    out = np.empty(reduced_size(model))
    reduced_into(np.asarray(y, float), np.asarray(clock, float), model.p, out)
    return out


def is_velocity(model: GearPair) -> np.ndarray:
    """Mask of the rate coordinates in :func:`reduced_state`'s order."""
    return np.array([False, True] * (reduced_size(model) // 2))


@njit(cache=True)
def _strobe(y, clock, p, n_steps, periods, points, dte_out):
    """
    Advance ``periods`` times ``n_steps`` steps, recording the reduced state at each strobe.

    ``points[0]`` is the start; returns how many periods completed before a fault (if any).
    """
    acc = np.zeros(K.A_SIZE)
    K.init_accumulator(y, clock, p, acc)
    row = np.empty(points.shape[1])
    reduced_into(y, clock, p, row)
    points[0, :] = row
    for k in range(periods):
        status, done = K.advance(y, clock, p, n_steps, dte_out[k * n_steps:(k + 1) * n_steps], acc)
        if status != K.STATUS_OK:
            return k
        reduced_into(y, clock, p, row)
        points[k + 1, :] = row
    return periods


@dataclass(frozen=True)
class Section:
    """Poincare section of one point: ``points[k]`` is the reduced state at ``t0 + k T``."""

    points: np.ndarray          # (periods + 1, d) in m and m/s
    period_s: float             # T
    steps_per_period: int       # N; section step T / N
    dte: np.ndarray             # every step's DTE over the section window (for the orbit's range)
    completed: int              # periods run before a fault (== requested without one)
    velocity_mask: np.ndarray
    y_end: np.ndarray           # the copy's state and clock at the last good strobe
    clock_end: np.ndarray

    @property
    def step_s(self) -> float:
        return self.period_s / self.steps_per_period

    def orbit_scale(self) -> np.ndarray:
        """Per coordinate: the orbit's DTE range (positions) or DTE-rate range (rates)."""
        dte = self.dte[:self.completed * self.steps_per_period]
        if dte.size < 2:
            return np.ones(self.points.shape[1])
        a = float(dte.max() - dte.min())
        rate = np.diff(dte) / self.step_s
        v = float(rate.max() - rate.min())
        # a response with no vibration at all (constant stiffness, no forcing) has zero range;
        # a floor keeps the ratios finite and makes any numerical residue read as period-1
        a = max(a, 1e-15)
        v = max(v, 1e-15 / self.step_s)
        return np.where(self.velocity_mask, v, a)


def align_to_forcing_phase(model: GearPair, y: np.ndarray, clock: np.ndarray,
                           min_steps: int = 1) -> bool:
    """
    Advance ``y``, ``clock`` (in place: pass copies) to the next forcing phase 0.

    Forcing phase 0 is a mesh phase that is a whole multiple of the forcing period's mesh
    cycles, so sections of different points (and of the up and down sweeps) strobe at the same
    phase of k(t) and of the excitation. The step is the remaining time over ``ceil(time/dt)``.
    Returns False on a kernel fault.
    """
    fm = float(clock[K.C_FM])
    cycles = forcing_cycles(model)
    rem = (cycles - clock[K.C_PHASE] % cycles) % cycles
    if rem * (1 - 1e-12) <= 1e-12 * cycles:
        return True
    t = rem / fm
    m = steps_per_period(t, model.dt, min_steps)
    p = model.p.copy()
    p[K.P_DT] = t / m
    acc = np.zeros(K.A_SIZE)
    status, _ = K.advance(y, clock, p, m, np.empty(0), acc)
    return status == K.STATUS_OK


def strobe_copy(model: GearPair, y: np.ndarray, clock: np.ndarray, min_steps_per_period: int = 1):
    """
    Return what a run strobed once per forcing period needs.

    ``(T, N, p, y, clock)``, with N steps of T/N in the copy ``p`` of the kernel vector, and copies
    of the state and clock whose speed target is pinned to the current fm (a ramp in progress does
    not carry into the copy).
    """
    period = forcing_period(model, float(clock[K.C_FM]))
    n = steps_per_period(period, model.dt, min_steps_per_period)
    p = model.p.copy()
    p[K.P_DT] = period / n
    yc = np.array(y, dtype=float)
    cc = np.array(clock, dtype=float)
    cc[K.C_FM_TARGET] = cc[K.C_FM]
    return period, n, p, yc, cc


def poincare_section(model: GearPair, y: np.ndarray, clock: np.ndarray, periods: int,
                     min_steps_per_period: int = 1, align: bool = True) -> Section:
    """
    Run ``periods`` forcing periods on copies of ``y`` and ``clock`` (never mutated).

    With ``align`` the copy first runs to the next forcing phase 0 (less than one period), so
    the section's phase is the same at every point. The copy's speed target is pinned to its
    current fm, so a ramp in progress does not carry into the section.
    """
    period, n, p, yc, cc = strobe_copy(model, y, clock, min_steps_per_period)
    points = np.full((periods + 1, reduced_size(model)), np.nan)
    dte = np.empty(periods * n)
    if align and not align_to_forcing_phase(model, yc, cc, min_steps_per_period):
        return Section(points, period, n, dte, 0, is_velocity(model), yc, cc)
    done = _strobe(yc, cc, p, n, periods, points, dte)
    return Section(points, period, n, dte, int(done), is_velocity(model), yc, cc)


# --- classification -------------------------------------------------------------------------

@dataclass(frozen=True)
class Tolerances:
    """Thresholds of :func:`classify_section` (dimensionless; see the module docstring)."""

    orbit_tolerance: float = 1e-4      # of the orbit's range: points this close are one point
    section_tolerance: float = 1e-3    # of the section's spread, for period-n with n >= 2
    max_period: int = 16
    min_repeats: int = 3               # a period-n needs at least this many n-cycles in the window
    chaos_threshold: float = 0.01      # Lyapunov exponent per forcing period deciding chaos
    divergence_threshold: float = 0.1  # section-only stand-in, per period (section_divergence)


def repeat_error(z: np.ndarray, n: int) -> float:
    """Return the max over k and coordinates of |z[k+n] - z[k]|."""
    if len(z) <= n:
        return math.inf
    return float(np.abs(z[n:] - z[:-n]).max())


def section_period(z: np.ndarray, tol: Tolerances = Tolerances()) -> int:
    """Smallest n with the section repeating every n points within tolerance, or 0."""
    spread = float((z.max(axis=0) - z.min(axis=0)).max()) if len(z) else 0.0
    limit = max(tol.orbit_tolerance, tol.section_tolerance * spread)
    for n in range(1, tol.max_period + 1):
        if len(z) < tol.min_repeats * n + 1:
            break
        if repeat_error(z, n) <= limit:
            return n
    return 0


def section_divergence(z: np.ndarray, horizon: int = 3) -> float:
    """
    Median log growth per iterate of the distance between nearest neighbours on the section.

    On an invariant circle (quasi-periodic) the map is conjugate to a rotation, so neighbours
    stay neighbours and the rate is ~0; on a chaotic attractor they separate at roughly the
    largest Lyapunov exponent until they reach the attractor's size. Neighbours closer than
    ``horizon`` iterates in time are excluded (they are the same passage of the orbit).
    """
    m = len(z) - horizon
    if m < 8:
        return float('nan')
    a = z[:m]
    d = np.sqrt(((a[:, None, :] - a[None, :, :]) ** 2).sum(axis=2))
    idx = np.arange(m)
    d[np.abs(idx[:, None] - idx[None, :]) <= horizon] = np.inf
    j = np.argmin(d, axis=1)
    d0 = d[idx, j]
    ok = np.isfinite(d0) & (d0 > 0)
    ds = np.sqrt(((z[idx + horizon] - z[j + horizon]) ** 2).sum(axis=1))
    ok &= ds > 0
    if not ok.any():
        return float('nan')
    return float(np.median(np.log(ds[ok] / d0[ok])) / horizon)


def classify_section(points: np.ndarray, scale: np.ndarray | None = None,
                     lyapunov_per_period: float | None = None,
                     tol: Tolerances = Tolerances()) -> tuple[str, int]:
    """
    (response_class, poincare_period) of a section (rows = successive strobes).

    ``scale`` divides each coordinate (the orbit's range; default: the section's own range,
    with a floor). ``lyapunov_per_period`` (largest exponent times T) decides between chaotic
    and quasi-periodic when given; else the section's nearest-neighbour divergence does.
    """
    pts = np.asarray(points, dtype=float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 2:
        return 'undetermined', 0
    if scale is None:
        rng = pts.max(axis=0) - pts.min(axis=0)
        scale = np.where(rng > 0, rng, 1.0)
    z = pts / np.asarray(scale, dtype=float)
    n = section_period(z, tol)
    if n == 1:
        return 'period-1', 1
    if n > 1:
        return 'period-n', n
    if lyapunov_per_period is None or not math.isfinite(lyapunov_per_period):
        rate = section_divergence(z)
        if not math.isfinite(rate):
            return 'undetermined', 0
        return ('chaotic' if rate > tol.divergence_threshold else 'quasi-periodic'), 0
    if lyapunov_per_period > tol.chaos_threshold:
        return 'chaotic', 0
    if lyapunov_per_period < -tol.chaos_threshold:
        return 'undetermined', 0
    return 'quasi-periodic', 0
