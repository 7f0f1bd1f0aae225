"""Pseudo-arclength continuation of periodic orbits, with special points located on the way.

The branch is a curve in (z, μ): z the orbit's reduced state on the Poincaré section, μ the
continuation parameter normalised so that the requested range maps to [0, 1] (through
log λ when both bounds are positive, so a parameter spanning decades gets even steps). Each
step predicts along the tangent and corrects with Newton on [P(z) - z = 0, t·(w - w_i) = ds];
the extra equation is what lets the branch pass a fold, where λ turns back and M - I is
singular.

Between two accepted points the sign changes of test functions mark special points, which are
then located by a secant-bisection on the arclength:

* fold: the tangent's μ-component changes sign (a turning point) and det(M - I) with it;
* period doubling: det(M + I) changes sign (a real multiplier through -1);
* Neimark-Sacker: a complex pair crosses |μ| = 1;
* grazing: the orbit's DTE minimum or maximum crosses +b or -b.

:func:`continue_branch` is the entry point: plain validated values + :class:`ContinuationSettings`
in, rows and special points out. It writes nothing (``output`` does).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ..model.gear_pair import GearPair
from ..model.params import BY_NAME, ParameterError
from . import floquet as FQ
from .flow import FlowMap, OrbitFault, check_continuation_parameter
from .segments import SPARSE_ABOVE, Segments, auto_segments, factor, propagate, solve
from .shooting import NoConvergence, Orbit, find_orbit, make_orbit, settle

#: Arclength unit of a reduced coordinate, in FD steps: 1e5 x 1e-10 m = 10 µm of DTE, about
#: the size of the DTE's swing on the upper branch, so state and parameter weigh alike.
STATE_UNIT = 1e5


@dataclass(frozen=True)
class ContinuationSettings:
    """How to trace a branch. ``start < stop`` bound the parameter; the branch starts at start."""
    parameter: str = 'mesh_frequency'
    start: float = 1000.0
    stop: float = 5000.0
    steps_per_mesh_period: int = 128
    period_multiple: int = 1
    max_points: int = 3000
    log_parameter: bool | None = None          # None: log when both bounds are > 0
    ds_initial: float = 0.01
    ds_min: float = 1e-7
    ds_max: float = 0.1
    max_parameter_step: float = 0.005          # of the normalised range, per step
    newton_tol: float = 1e-2                   # FD steps (1e-12 m on the DTE)
    newton_max_iter: int = 8
    locate_tol: float = 1e-7                   # relative, on the parameter value
    settle_periods: int = 0
    section_phase: float = 0.0
    branch_switching: bool = True
    max_branches: int = 3
    shooting_segments: int | None = None       # pieces per forcing period; None: auto

    def check(self) -> None:
        check_continuation_parameter(self.parameter)
        spec = BY_NAME[self.parameter]
        for name in ('start', 'stop'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(name, f'{v!r} is not a finite number')
            spec.check(float(v))
        if self.parameter == 'mesh_frequency' and not self.start > 0:
            raise ParameterError('start', f'{self.start} must be > 0 Hz')
        if not self.start < self.stop:
            raise ParameterError('start', f'{self.start!r} must be below stop = {self.stop!r}')
        if self.log_parameter and not self.start > 0:
            raise ParameterError('log_parameter', 'needs bounds > 0')
        for name, lo in (('steps_per_mesh_period', 8), ('period_multiple', 1), ('max_points', 1),
                         ('newton_max_iter', 1), ('max_branches', 0), ('settle_periods', 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ParameterError(name, f'{v!r} must be a whole number >= {lo}')
        for name in ('ds_initial', 'ds_min', 'ds_max', 'max_parameter_step', 'newton_tol',
                     'locate_tol'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(name, f'{v!r} must be a number > 0')
        v = self.shooting_segments
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ParameterError('shooting_segments', f'{v!r} must be a whole number >= 1')
        if not self.ds_min <= self.ds_initial <= self.ds_max:
            raise ParameterError('ds_initial', 'must lie in [ds_min, ds_max]')

    @property
    def use_log(self) -> bool:
        return self.start > 0 if self.log_parameter is None else bool(self.log_parameter)


@dataclass
class ContinuationResult:
    parameter: str
    column: str                               # the parameter's CSV column name
    rows: list[dict]
    special_points: list[dict]
    stop_reason: str                          # of the primary branch (branch 0)
    branches: list[dict]
    multiplier_count: int
    free_rotation: bool
    fault: str | None = None                  # a numerical fault ended a branch
    inputs: dict = field(default_factory=dict)


def parameter_column(parameter: str) -> str:
    return 'mesh_frequency_hz' if parameter == 'mesh_frequency' else parameter


def segments_per_period(settings: ContinuationSettings, mesh_cycles: int) -> int:
    """Multiple-shooting pieces per forcing period: the setting, or 1 without excitation and
    one per mesh period with it (``segments.auto_segments``)."""
    if settings.shooting_segments is not None:
        return settings.shooting_segments
    return 1 if mesh_cycles == 1 else mesh_cycles


def steps_per_period(values: Mapping[str, Any], settings: ContinuationSettings,
                     mesh_cycles: int) -> int:
    """Steps per forcing period, fixed for the branch: the setting, or finer if that would
    be coarser than the model's dt at the lowest mesh frequency of the range; a whole number
    of steps per shooting piece."""
    n = settings.steps_per_mesh_period * mesh_cycles
    f_low = settings.start if settings.parameter == 'mesh_frequency' else values['mesh_frequency']
    n = max(n, math.ceil(mesh_cycles / f_low / values['dt'] - 1e-9))
    m = segments_per_period(settings, mesh_cycles)
    return -(-n // m) * m


@dataclass
class _Point:
    """An accepted point: w = (Z / unit, μ), its tangent and its orbit.

    Z are the states on the m shooting sections (m = 1: the orbit's state z on the section);
    ``jacobians`` the pieces' M_k, to carry a vector at section 0 round the orbit."""
    w: np.ndarray
    t: np.ndarray
    orbit: Orbit
    tests: dict
    zs: np.ndarray | None = None
    jacobians: list | None = None
    jac: np.ndarray | None = None          # d residual / dw here: the next step's chord


class _Tracer:
    """Predictor-corrector along one branch of one flow map (one period multiple)."""

    def __init__(self, flow: FlowMap, settings: ContinuationSettings):
        self.flow = flow
        self.s = settings
        m = auto_segments(flow) if settings.shooting_segments is None else \
            settings.shooting_segments * flow.period_multiple
        self.seg = Segments(flow, m)
        # the arclength weighs the orbit's states at the m sections by 1/√m (an RMS over the
        # orbit), so that ds means the same whatever m
        self.d_unit = flow.chart.fd_scale * STATE_UNIT * math.sqrt(m)
        self.unit = np.tile(self.d_unit, m)
        a, b = settings.start, settings.stop
        self._g = (math.log if settings.use_log else float)
        self._g0, self._g1 = self._g(a), self._g(b)
        self.b = 0.5 * flow.values['backlash']
        self.d_mu = 1e-6

    # --- parameter transform ---
    def lam(self, mu: float) -> float:
        if mu == 0.0 or mu == 1.0:               # the bounds exactly, not through exp(log)
            return float(self.s.start if mu == 0.0 else self.s.stop)
        g = self._g0 + mu * (self._g1 - self._g0)
        return math.exp(g) if self.s.use_log else g

    def mu(self, lam: float) -> float:
        return (self._g(lam) - self._g0) / (self._g1 - self._g0)

    # --- one linearisation at w ---
    def _evaluate(self, w: np.ndarray):
        """(Z, λ, linearisation, residual in FD steps, Jacobian d residual / dw) at w."""
        zs = (w[:-1] * self.unit).reshape(self.seg.m, self.seg.d)
        mu = w[-1]
        lam = self.lam(mu)
        lin = self.seg.linearise(zs, lam, record=True,
                                 mu_step=(self.lam(mu - self.d_mu), self.lam(mu + self.d_mu)))
        g = self.seg.residual(zs, lin)
        return zs, lam, lin, g, self.seg.jacobian(lin, self.d_unit, self.d_mu)

    def w_of(self, zs: np.ndarray, mu: float) -> np.ndarray:
        return np.r_[np.asarray(zs).ravel() / self.unit, mu]

    def tangent(self, jac: np.ndarray, t_prev: np.ndarray | None) -> np.ndarray:
        if t_prev is None and len(jac) > SPARSE_ABOVE:
            # the first point, a regular one: the tangent with t_μ = 1, normalised
            t_prev = np.zeros(jac.shape[1])
            t_prev[-1] = 1.0
        if t_prev is None:
            t = np.linalg.svd(jac)[2][-1]
            return t if t[-1] >= 0 else -t      # towards stop
        t = solve(np.vstack([jac, t_prev]), np.r_[np.zeros(len(jac)), 1.0])
        return t / np.linalg.norm(t)

    def point(self, zs: np.ndarray, lam: float, lin, jac, t_prev, iterations: int,
              residual: np.ndarray | None = None) -> _Point:
        zs = np.asarray(zs).reshape(self.seg.m, self.seg.d)
        orbit = make_orbit(self.flow, zs[0], lam, lin, iterations)
        if residual is not None:
            orbit.residual = float(np.max(np.abs(residual)))
        w = self.w_of(zs, self.mu(lam))
        t = self.tangent(jac, t_prev)
        return _Point(w, t, orbit, self.tests(orbit, t), zs, lin.jacobians
                      if hasattr(lin, 'jacobians') else None, jac if self.seg.m > 1 else None)

    def _residual(self, w: np.ndarray) -> np.ndarray:
        """The residual alone (m flows, no differences): a chord iteration's cost."""
        zs = (w[:-1] * self.unit).reshape(self.seg.m, self.seg.d)
        lam = self.lam(w[-1])
        ends = np.array([self.seg.piece(zs[k], lam, k).z for k in range(self.seg.m)])
        return ((ends - np.roll(zs, -1, axis=0)) / self.flow.chart.fd_scale).ravel()

    def _lost(self, w: np.ndarray, w_from: np.ndarray, ds: float) -> bool:
        """An iterate far outside the range (or the step) has lost the branch."""
        return not np.all(np.isfinite(w)) or not -0.25 < w[-1] < 1.25 or \
            abs(w[-1] - w_from[-1]) > 10 * max(ds, self.s.max_parameter_step)

    def _chord(self, w: np.ndarray, w_from: np.ndarray, t_from: np.ndarray, ds: float,
               jac: np.ndarray):
        """Chord iterations with the Jacobian of the point stepped from (multiple shooting).

        Returns (w, iterations, converged). Stops unconverged as soon as the residual fails to
        halve (near a fold the Jacobian changes fast): full Newton then takes over from w."""
        try:
            lu = factor(np.vstack([jac, t_from]))
        except np.linalg.LinAlgError:
            return w, 0, False
        prev = math.inf
        for it in range(self.s.newton_max_iter):
            g = self._residual(w)
            res = float(np.max(np.abs(g)))
            if res < self.s.newton_tol:
                return w, it, True
            if not res < 0.5 * prev:
                return w, it, False
            prev = res
            w_new = w + lu(-np.r_[g, t_from @ (w - w_from) - ds])
            if self._lost(w_new, w_from, ds):
                return w, it, False
            w = w_new
        return w, self.s.newton_max_iter, False

    def tests(self, orbit: Orbit, t: np.ndarray) -> dict:
        st, mu, b = orbit.stats, orbit.multipliers, self.b
        return {'fold': t[-1], 'det_m_minus_i': FQ.fold_test(mu),
                'period_doubling': FQ.period_doubling_test(mu),
                'neimark_sacker': FQ.neimark_sacker_test(mu),
                'graze_min_+b': st.dte_min_m - b, 'graze_max_+b': st.dte_max_m - b,
                'graze_min_-b': st.dte_min_m + b, 'graze_max_-b': st.dte_max_m + b}

    def correct(self, w_from: np.ndarray, t_from: np.ndarray, ds: float,
                w_guess: np.ndarray | None = None, t_prev: np.ndarray | None = None,
                jac_from: np.ndarray | None = None) -> _Point:
        """Newton on [P(z) - z, t·(w - w_from) - ds] from the predictor. NoConvergence if not.

        With ``jac_from`` (multiple shooting: the Jacobian at w_from) chord iterations come
        first, at 1/(2d + 3) of a Newton iteration's flows each."""
        w = w_from + ds * t_from if w_guess is None else w_guess.copy()
        res = math.inf
        first = 0
        if jac_from is not None:
            try:
                w, first, done = self._chord(w, w_from, t_from, ds, jac_from)
            except ParameterError as exc:
                raise NoConvergence(f'corrector left the range of {exc.name}: {exc.reason}')
            except OrbitFault as exc:
                raise NoConvergence(f'kernel fault in a corrector iterate: {exc}')
            if done:                            # one full linearisation at the solution
                z, lam, lin, g, jac = self._evaluate(w)
                return self.point(z, lam, lin, jac, t_from if t_prev is None else t_prev,
                                  first, g)
        last = first + self.s.newton_max_iter   # full Newton gets its own budget
        for it in range(first, last + 1):
            try:
                z, lam, lin, g, jac = self._evaluate(w)
            except ParameterError as exc:      # the iterate left the parameter's range
                raise NoConvergence(f'corrector left the range of {exc.name}: {exc.reason}')
            except OrbitFault as exc:          # a wild iterate, not an orbit of the branch
                raise NoConvergence(f'kernel fault in a corrector iterate: {exc}')
            res = float(np.max(np.abs(g)))
            if res < self.s.newton_tol:
                return self.point(z, lam, lin, jac, t_from if t_prev is None else t_prev, it, g)
            if it == last:
                break
            f = np.r_[g, t_from @ (w - w_from) - ds]
            try:
                dw = solve(np.vstack([jac, t_from]), -f)
            except np.linalg.LinAlgError:
                break
            w = w + dw
            if self._lost(w, w_from, ds):
                break
        raise NoConvergence(f'corrector did not converge near {self.flow.parameter} = '
                            f'{self.lam(w[-1]):.9g} (residual {res:.3g} FD steps)')

    def first_point(self, z0: np.ndarray) -> _Point:
        lam = self.lam(0.0)
        if self.seg.m > 1:
            return self.newton_fixed(self.seg.chain(z0, lam), 0.0, 4 * self.s.newton_max_iter,
                                     None)
        orbit = find_orbit(self.flow, z0, lam, self.s.newton_tol, 4 * self.s.newton_max_iter)
        z, _, lin, _, jac = self._evaluate(np.r_[orbit.z / self.unit, 0.0])
        return self.point(z, lam, lin, jac, None, orbit.iterations)

    def newton_fixed(self, zs: np.ndarray, mu: float, max_iter: int,
                     t_prev: np.ndarray | None) -> _Point:
        """Multiple-shooting Newton at fixed μ from the section states zs (m, d).

        The step is halved while the residual grows, as in ``shooting.find_orbit``."""
        w = self.w_of(zs, mu)
        res = math.inf
        for it in range(max_iter + 1):
            zs, lam, lin, g, jac = self._evaluate(w)
            res = float(np.max(np.abs(g)))
            if res < self.s.newton_tol:
                return self.point(zs, lam, lin, jac, t_prev, it, g)
            if it == max_iter:
                break
            try:
                step = solve(jac[:, :-1], -g)
            except np.linalg.LinAlgError:
                break
            for _ in range(6):
                trial = w.copy()
                trial[:-1] += step
                zt = (trial[:-1] * self.unit).reshape(self.seg.m, self.seg.d)
                ends = np.array([self.seg.piece(zt[k], lam, k).z for k in range(self.seg.m)])
                g_new = (ends - np.roll(zt, -1, axis=0)) / self.flow.chart.fd_scale
                if np.max(np.abs(g_new)) < res:
                    break
                step *= 0.5
            w = trial
        raise NoConvergence(f'multiple-shooting Newton did not converge at {self.flow.parameter}'
                            f' = {self.lam(mu)!r} (residual {res:.3g} FD steps)')

    def trace(self, first: _Point, max_points: int, on_special: Callable, ds0: float
              ) -> tuple[list[_Point], str]:
        """Accepted points from ``first`` until a bound, max_points or a failure; the reason."""
        pts = self.points = [first]          # kept on the tracer, so a fault loses none
        ds = ds0
        s = self.s
        while len(pts) < max_points:
            cur = pts[-1]
            step = min(ds, s.max_parameter_step / max(abs(cur.t[-1]), 1e-12))
            try:
                new = self.correct(cur.w, cur.t, step, jac_from=cur.jac)
            except NoConvergence as exc:
                ds = 0.5 * step
                if ds < s.ds_min:
                    return pts, f'newton_failed: {exc} (step below ds_min = {s.ds_min:g})'
                continue
            if new.t @ cur.t < 0.9 and step > 4 * s.ds_min:
                ds = 0.5 * step                 # the tangent turned too far: refine
                continue
            mu_new = new.w[-1]
            if mu_new > 1.0 or mu_new < 0.0:
                edge = 1.0 if mu_new > 1.0 else 0.0
                end = self._end_at_bound(cur, new, edge)
                if end is not None:
                    on_special(cur, end, end.w[-1] - cur.w[-1])
                    pts.append(end)
                which = 'stop' if edge == 1.0 else 'start'
                return pts, (f'parameter_bound: reached {which} = '
                             f'{s.stop if edge == 1.0 else s.start!r}')
            on_special(cur, new, step)
            cur.jac = None                      # only the newest point's chord is kept
            pts.append(new)
            it = new.orbit.iterations
            if self.seg.m > 1:
                # chord iterations converge linearly at a fraction of the cost: two count
                # as one Newton iteration for the step control
                it = math.ceil(it / 2)
            ds = min(s.ds_max, step * (1.6 if it <= 2 else 1.2 if it <= 3 else 0.7 if it >= 5
                                       else 1.0))
        return pts, f'max_points: {max_points} points'

    def _end_at_bound(self, cur: _Point, new: _Point, edge: float) -> _Point | None:
        """The orbit exactly at the bound, by Newton at fixed λ from the interpolated state."""
        a = (edge - cur.w[-1]) / (new.w[-1] - cur.w[-1])
        wz = cur.w + a * (new.w - cur.w)
        lam = self.lam(edge)
        if self.seg.m > 1:
            try:
                return self.newton_fixed(wz[:-1] * self.unit, edge, self.s.newton_max_iter,
                                         cur.t)
            except NoConvergence:
                return None
        try:
            orbit = find_orbit(self.flow, wz[:-1] * self.unit, lam, self.s.newton_tol,
                               self.s.newton_max_iter)
        except NoConvergence:
            return None
        z, _, lin, _, jac = self._evaluate(np.r_[orbit.z / self.unit, edge])
        return self.point(z, lam, lin, jac, cur.t, orbit.iterations)

    def locate(self, a: _Point, b: _Point, ds: float, key: str) -> _Point:
        """The point between a (s = 0) and b (s = ds) where tests[key] = 0.

        Illinois (secant with bisection's guarantee) on the arclength s from a along a's
        tangent; every trial point is corrected onto the branch. Stops when the corrected
        parameter values at both ends of the bracket, and the change the tangent allows across
        it, agree to ``locate_tol`` (relative).
        """
        lo, hi, p_lo, p_hi = 0.0, ds, a, b
        flo, fhi = a.tests[key], b.tests[key]
        side = 0
        scale = abs(self._g1 - self._g0)
        for _ in range(60):
            lam_ref = max(abs(p_lo.orbit.lam), abs(p_hi.orbit.lam), 1e-300)
            spread = abs(p_hi.orbit.lam - p_lo.orbit.lam)
            # dλ/dμ = (g1 - g0) λ through log λ, (g1 - g0) otherwise
            slope = max(abs(p_lo.t[-1]), abs(p_hi.t[-1])) * (hi - lo) * scale * (
                lam_ref if self.s.use_log else 1.0)
            # a fold is also driven to t_μ ≈ 0, so that its multiplier sits on +1
            f_best = min(abs(flo), abs(fhi))
            if (max(spread, slope) <= self.s.locate_tol * lam_ref
                    and (key != 'fold' or f_best < 1e-7)) or hi - lo < 1e-12 * ds:
                break
            s_try = hi - fhi * (hi - lo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
            if not (lo + 0.01 * (hi - lo) < s_try < hi - 0.01 * (hi - lo)):
                s_try = 0.5 * (lo + hi)
            try:
                p = self.correct(a.w, a.t, s_try, t_prev=a.t, jac_from=a.jac)
            except NoConvergence:
                break                      # the best end of the bracket so far
            f = p.tests[key]
            if f == 0.0:
                return p
            if (f > 0) == (fhi > 0):
                hi, fhi, p_hi = s_try, f, p
                if side == 1:
                    flo *= 0.5
                side = 1
            else:
                lo, flo, p_lo = s_try, f, p
                if side == -1:
                    fhi *= 0.5
                side = -1
        return p_lo if abs(flo) <= abs(fhi) else p_hi


# --- the branch driver ---

#: test function -> (kind, edge, extreme) for the grazing tests
_GRAZING = {'graze_min_+b': ('+b', 'min'), 'graze_max_+b': ('+b', 'max'),
            'graze_min_-b': ('-b', 'min'), 'graze_max_-b': ('-b', 'max')}

#: two turning points in a row within this fraction of the parameter are one zigzag of the
#: fixed-step map's roughness, not two folds (``_Run._zigzag``)
ZIGZAG = 1e-3

#: a grazing is "shortly before" a fold that follows it on the branch within this fraction
#: of the parameter value
SHORTLY_BEFORE = 0.02


def _changes(a: _Point, b: _Point, key: str) -> bool:
    return (a.tests[key] > 0) != (b.tests[key] > 0)


class _Run:
    """One continuation: the primary branch and any period-doubled branches switched onto."""

    def __init__(self, values: dict, settings: ContinuationSettings):
        self.values = values
        self.s = settings
        self.column = parameter_column(settings.parameter)
        probe = FlowMap(values, settings.parameter, 1, settings.period_multiple,
                        settings.section_phase)
        self.spp = steps_per_period(values, settings, probe.mesh_cycles)
        self.flow = FlowMap(values, settings.parameter, self.spp, settings.period_multiple,
                            settings.section_phase)
        self.rows: list[dict] = []
        self.special: list[dict] = []
        self.branches: list[dict] = []
        self.fault: str | None = None
        self.zigzags: dict[int, int] = {}

    # records
    def _row(self, p: _Point, tracer: _Tracer, branch: int, index: int) -> dict:
        o = p.orbit
        row = {self.column: o.lam, 'branch': branch, 'point': index,
               'period_multiple': o.period_multiple}
        row.update({k: float(v) for k, v in asdict(o.stats).items()})
        row['max_abs_multiplier'] = o.max_abs_multiplier
        row['stable'] = 1 if o.stable else 0
        for i, m in enumerate(o.multipliers, 1):
            row[f'multiplier_{i}_re'] = float(m.real)
            row[f'multiplier_{i}_im'] = float(m.imag)
        if tracer.flow.chart.has_free_rotation:
            row['free_rotation_multiplier'] = float(o.free_rotation_multiplier)
        for name, v in zip(tracer.flow.chart.names, o.z):
            row[f'state_{name}'] = float(v)
        row['newton_iterations'] = o.iterations
        return row

    def _record(self, kind: str, p: _Point, branch: int, position: float, **extra) -> dict:
        o = p.orbit
        rec = {'kind': kind, self.column: o.lam, 'branch': branch,
               'period_multiple': o.period_multiple,
               'multipliers': [[float(m.real), float(m.imag)] for m in o.multipliers],
               'odte_m': o.stats.odte_m, 'dte_min_m': o.stats.dte_min_m,
               'dte_max_m': o.stats.dte_max_m, 'stable': bool(o.stable),
               'state': [float(v) for v in o.z], '_position': position, '_point': p}
        rec.update(extra)
        return rec

    def _specials(self, tracer: _Tracer, branch: int, index: int, a: _Point, b: _Point,
                  ds: float) -> None:
        found = []
        turning = _changes(a, b, 'fold')
        crossing = _changes(a, b, 'det_m_minus_i')
        if turning or crossing:
            key = 'fold' if turning else 'det_m_minus_i'
            p = tracer.locate(a, b, ds, key)
            kind = 'fold' if turning and crossing else 'turning_point' if turning \
                else 'branch_point'
            found.append(self._record(kind, p, branch, index,
                                      real_multiplier_through_plus_one=bool(crossing),
                                      parameter_turns=bool(turning)))
        if _changes(a, b, 'period_doubling'):
            found.append(self._record('period_doubling', tracer.locate(a, b, ds, 'period_doubling'),
                                      branch, index))
        if _changes(a, b, 'neimark_sacker'):
            p = tracer.locate(a, b, ds, 'neimark_sacker')
            if FQ.complex_pair_on_circle(p.orbit.multipliers, 1e-2):
                found.append(self._record('neimark_sacker', p, branch, index))
        for key, (edge, extreme) in _GRAZING.items():
            if _changes(a, b, key):
                found.append(self._record('grazing', tracer.locate(a, b, ds, key), branch, index,
                                          edge=edge, extreme=extreme))
        # a vertical stretch of branch (the linear Mathieu-Hill tongue boundary, where the
        # doubled orbit's amplitude is free while the teeth stay in contact) turns in λ at
        # rounding level again and again: one turning point there, not many
        last = {}
        for rec in reversed(self.special):
            if rec['branch'] == branch:
                last.setdefault(rec['kind'], rec)
        keep = []
        for rec in found:
            prev = last.get(rec['kind'])
            if prev is not None and rec['kind'] in ('fold', 'turning_point') and abs(
                    prev[self.column] - rec[self.column]) <= 10 * self.s.locate_tol * abs(
                    rec[self.column]):
                continue
            if rec['kind'] in ('fold', 'turning_point') and self._zigzag(rec, branch):
                continue
            keep.append(rec)
        found = keep
        # order within the interval by the position along the branch
        for rec in found:
            rec['_position'] = index + float(np.clip(
                (rec['_point'].w - a.w) @ a.t / ds, 0.0, 1.0))
        self.special.extend(sorted(found, key=lambda r: r['_position']))

    def _zigzag(self, rec: dict, branch: int) -> bool:
        """Two turning points in a row closer than ZIGZAG of the parameter: the branch goes
        on as before them, so they are the fixed-step map's roughness near a fold (see
        docs/orbits.md), not two folds. Drop both (the earlier one from the list) and count."""
        prev = next((r for r in reversed(self.special) if r['branch'] == branch
                     and r['kind'] in ('fold', 'turning_point')), None)
        if prev is None or abs(prev[self.column] - rec[self.column]) > ZIGZAG * abs(
                rec[self.column]):
            return False
        self.special.remove(prev)
        self.zigzags[branch] = self.zigzags.get(branch, 0) + 1
        return True

    def branch(self, tracer: _Tracer, first: _Point, branch: int, budget: int,
               source: str) -> str:
        base = len(self.rows)
        n = [0]

        def on_special(a, b, ds):
            self._specials(tracer, branch, n[0], a, b, ds)
            n[0] += 1
        try:
            pts, reason = tracer.trace(first, budget, on_special, self.s.ds_initial)
        except OrbitFault as exc:
            self.fault = str(exc)
            pts, reason = tracer.points, f'numerical_fault: {exc}'
        for i, p in enumerate(pts):
            self.rows.append(self._row(p, tracer, branch, i))
        self.branches.append({'branch': branch, 'period_multiple': tracer.flow.period_multiple,
                              'points': len(self.rows) - base, 'stop_reason': reason,
                              'source': source, 'shooting_segments': tracer.seg.m,
                              'fold_zigzags_dropped': self.zigzags.get(branch, 0)})
        return reason

    def switch_at(self, pd: dict, branch: int, budget: int) -> str | None:
        """Start the doubled branch at a period doubling: the 2nT map's pitchfork.

        At the PD point the doubled orbits leave along the eigenvector v of μ = -1 with the
        parameter stationary, so the first point is corrected on the hyperplane v·(w - w_PD) = ds.
        """
        src_pt: _Point = pd['_point']
        n2 = 2 * src_pt.orbit.period_multiple
        tracer = _Tracer(self.flow.with_period_multiple(n2), self.s)
        mu, v = FQ.eigenvector(src_pt.orbit.monodromy, -1.0)
        if abs(mu.imag) > 1e-9:
            return None
        if tracer.seg.m == 1:
            w_src = src_pt.w
            vw = np.r_[v / tracer.unit, 0.0]        # v in z units, so divide by the w unit
        else:
            # the doubled orbit's pieces: the source's twice round, v carried round once and
            # come back as -v (μ = -1) for the second round
            zs, jacs = src_pt.zs, src_pt.jacobians
            vs = propagate(v, jacs)
            if tracer.seg.m != 2 * len(zs):
                return None
            w_src = tracer.w_of(np.vstack([zs, zs]), src_pt.w[-1])
            vw = tracer.w_of(np.vstack([vs, -vs]), 0.0)
        t0 = vw / np.linalg.norm(vw)
        for ds in (0.02, 0.005, 0.05, 0.001):
            try:
                first = tracer.correct(w_src, t0, ds)
            except NoConvergence:
                continue
            # it must be a new orbit: not a fixed point of the single-period map
            one = self.flow.flow(first.orbit.z, first.orbit.lam).z
            if np.max(np.abs(one - first.orbit.z) / self.flow.chart.fd_scale) > 1e3:
                break
        else:
            self.branches.append({'branch': branch, 'period_multiple': n2, 'points': 0,
                                  'stop_reason': 'branch_switch_failed: no doubled orbit found',
                                  'source': f'period_doubling at {pd[self.column]!r}'})
            return None
        # orient the tangent away from the period-n branch
        if first.t @ (first.w - w_src) < 0:
            first.t = -first.t
            first.tests = tracer.tests(first.orbit, first.t)
        return self.branch(tracer, first, branch, budget,
                           f'period_doubling at {self.column} = {pd[self.column]!r}')


def _mark_grazing_before_folds(special: list[dict], column: str) -> None:
    """Say of each grazing whether a fold follows it on the same branch shortly after."""
    for i, g in enumerate(special):
        if g['kind'] != 'grazing':
            continue
        nxt = next((s for s in special[i + 1:] if s['branch'] == g['branch']
                    and s['kind'] in ('fold', 'turning_point')), None)
        g['next_fold'] = None if nxt is None else nxt[column]
        g['shortly_before_fold'] = bool(
            nxt is not None and abs(nxt[column] - g[column]) <= SHORTLY_BEFORE * abs(nxt[column]))


def prepare(values: Mapping[str, Any], settings: ContinuationSettings) -> GearPair:
    """Check settings and values (at both bounds) without running; ParameterError if bad."""
    settings.check()
    model = GearPair.from_values({**dict(values), **(
        {settings.parameter: float(settings.start)} if settings.parameter != 'mesh_frequency'
        else {})})
    for bound in (settings.start, settings.stop):            # both ends must validate
        GearPair.from_values({**model.values, settings.parameter: float(bound)})
    return model


def continue_branch(values: Mapping[str, Any], settings: ContinuationSettings,
                    initial_state: np.ndarray | None = None) -> ContinuationResult:
    """Trace the branch of periodic orbits from ``settings.start`` towards ``settings.stop``.

    ``values``: model parameter values (checked here with ``gear_pair.validate``; a plain dict,
    so it pickles for a Dask task). ``initial_state``: a kernel state (6 floats) on the section
    phase to start Newton from, e.g. a sweep's end state; default the static equilibrium.
    Raises ParameterError on bad input; returns rows and special points; writes nothing.
    A Newton that fails ends the branch with ``stop_reason`` saying so; a numerical fault of
    the kernel does too and sets ``fault``.
    """
    model = prepare(values, settings)
    vals = dict(model.values)
    run = _Run(vals, settings)
    tracer = _Tracer(run.flow, settings)
    y0 = model.static_equilibrium(settings.section_phase) if initial_state is None \
        else np.asarray(initial_state, dtype=float)
    if y0.shape != (6,):
        raise ParameterError('initial_state', f'expected 6 kernel state values, got {y0.shape}')
    z0 = run.flow.chart.reduce(y0)
    stop_reason = ''
    try:
        z0 = settle(run.flow, z0, tracer.lam(0.0), settings.settle_periods)
        first = tracer.first_point(z0)
    except NoConvergence as exc:
        stop_reason = f'newton_failed: no orbit at the start: {exc}'
        run.branches.append({'branch': 0, 'period_multiple': settings.period_multiple,
                             'points': 0, 'stop_reason': stop_reason, 'source': 'start'})
    except OrbitFault as exc:
        run.fault = str(exc)
        stop_reason = f'numerical_fault: {exc}'
        run.branches.append({'branch': 0, 'period_multiple': settings.period_multiple,
                             'points': 0, 'stop_reason': stop_reason, 'source': 'start'})
    else:
        stop_reason = run.branch(tracer, first, 0, settings.max_points, 'start')
        if settings.branch_switching and run.fault is None:
            done = 0
            queue = [s for s in run.special if s['kind'] == 'period_doubling']
            while queue and done < settings.max_branches and run.fault is None:
                pd = queue.pop(0)
                before = len(run.special)
                run.switch_at(pd, done + 1, settings.max_points)
                done += 1
                queue += [s for s in run.special[before:] if s['kind'] == 'period_doubling']
    _mark_grazing_before_folds(run.special, run.column)
    special = [{k: v for k, v in s.items() if not k.startswith('_')} for s in run.special]
    chart = run.flow.chart
    return ContinuationResult(
        parameter=settings.parameter, column=run.column, rows=run.rows, special_points=special,
        stop_reason=stop_reason, branches=run.branches, multiplier_count=chart.dim,
        free_rotation=chart.has_free_rotation, fault=run.fault,
        inputs={'settings': asdict(settings), 'model_values': vals,
                'steps_per_period': run.spp, 'forcing_mesh_cycles': run.flow.mesh_cycles,
                'reduced_coordinates': list(chart.names), 'log_parameter': settings.use_log})


def run_branch(task: tuple[Mapping[str, Any], ContinuationSettings]) -> ContinuationResult:
    """One continuation as one task (``scale.run_tasks``): ``(values, settings)`` in, the result
    out, nothing written where it runs."""
    values, settings = task
    return continue_branch(values, settings)
