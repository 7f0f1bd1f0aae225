"""
Pseudo-arclength predictor-corrector along one branch, with its step control.

The branch is a curve in w = (Z / u, μ): Z the orbit's states on the m shooting sections
(m = 1: its reduced state z on the Poincaré section), u the arclength unit of a state
(``STATE_UNIT``), and μ the continuation parameter normalised so that the requested range maps
to [0, 1] (through log λ when both bounds are positive, so a parameter spanning decades gets
even steps). Each step predicts along the tangent and corrects with Newton on
[P(z) - z = 0, t·(w - w_i) = ds]; the extra equation is what lets the branch pass a fold,
where λ turns back and M - I is singular. With multiple shooting, chord iterations with the
previous point's Jacobian come first.

:class:`Tracer` does this for one flow map (one period multiple) and hands every accepted
interval to a callback, which looks for special points in it (``special_points``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..model.params import ParameterError
from .branch import ContinuationSettings
from .flow import FlowMap, OrbitFault
from .segments import SPARSE_ABOVE, Segments, auto_segments, factor, solve
from .shooting import NoConvergence, Orbit, find_orbit, make_orbit
from .special_points import special_point_tests

#: Arclength unit of a reduced coordinate, in FD steps: 1e5 x 1e-10 m = 10 µm of DTE, about
#: the size of the DTE's swing on the upper branch, so state and parameter weigh alike.
STATE_UNIT = 1e5


@dataclass
class BranchPoint:
    """
    An accepted point: w = (Z / unit, μ), its tangent and its orbit.

    Z are the states on the m shooting sections (m = 1: the orbit's state z on the section);
    ``jacobians`` the pieces' M_k, to carry a vector at section 0 round the orbit; ``tests``
    the special-point test functions here (``special_points.special_point_tests``).
    """

    w: np.ndarray
    t: np.ndarray
    orbit: Orbit
    tests: dict
    zs: np.ndarray | None = None
    jacobians: list | None = None
    jac: np.ndarray | None = None          # d residual / dw here: the next step's chord


class Tracer:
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

    @property
    def mu_scale(self) -> float:
        """|dg/dμ|: the span of the transformed parameter g (λ or log λ) over the range."""
        return abs(self._g1 - self._g0)

    # --- one linearisation at w ---
    def _evaluate(self, w: np.ndarray):
        """Linearise at w: (Z, λ, linearisation, residual in FD steps, d residual / dw)."""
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
              residual: np.ndarray | None = None) -> BranchPoint:
        zs = np.asarray(zs).reshape(self.seg.m, self.seg.d)
        orbit = make_orbit(self.flow, zs[0], lam, lin, iterations)
        if residual is not None:
            orbit.residual = float(np.max(np.abs(residual)))
        w = self.w_of(zs, self.mu(lam))
        t = self.tangent(jac, t_prev)
        return BranchPoint(w, t, orbit, special_point_tests(orbit, t, self.b), zs,
                           lin.jacobians if hasattr(lin, 'jacobians') else None,
                           jac if self.seg.m > 1 else None)

    def _residual(self, w: np.ndarray) -> np.ndarray:
        """Return the residual alone (m flows, no differences): a chord iteration's cost."""
        zs = (w[:-1] * self.unit).reshape(self.seg.m, self.seg.d)
        lam = self.lam(w[-1])
        ends = np.array([self.seg.piece(zs[k], lam, k).z for k in range(self.seg.m)])
        return ((ends - np.roll(zs, -1, axis=0)) / self.flow.chart.fd_scale).ravel()

    def _lost(self, w: np.ndarray, w_from: np.ndarray, ds: float) -> bool:
        """Tell whether an iterate is so far outside the range (or the step) it lost the branch."""
        return not np.all(np.isfinite(w)) or not -0.25 < w[-1] < 1.25 or \
            abs(w[-1] - w_from[-1]) > 10 * max(ds, self.s.max_parameter_step)

    def _chord(self, w: np.ndarray, w_from: np.ndarray, t_from: np.ndarray, ds: float,
               jac: np.ndarray):
        """
        Take chord iterations with the Jacobian of the point stepped from (multiple shooting).

        Returns (w, iterations, converged). Stops unconverged as soon as the residual fails to
        halve (near a fold the Jacobian changes fast): full Newton then takes over from w.
        """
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

    def correct(self, w_from: np.ndarray, t_from: np.ndarray, ds: float,
                w_guess: np.ndarray | None = None, t_prev: np.ndarray | None = None,
                jac_from: np.ndarray | None = None) -> BranchPoint:
        """
        Correct the predictor by Newton on [P(z) - z, t·(w - w_from) - ds]; NoConvergence if not.

        With ``jac_from`` (multiple shooting: the Jacobian at w_from) chord iterations come
        first, at 1/(2d + 3) of a Newton iteration's flows each.
        """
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

    def first_point(self, z0: np.ndarray) -> BranchPoint:
        lam = self.lam(0.0)
        if self.seg.m > 1:
            return self.newton_fixed(self.seg.chain(z0, lam), 0.0, 4 * self.s.newton_max_iter,
                                     None)
        orbit = find_orbit(self.flow, z0, lam, self.s.newton_tol, 4 * self.s.newton_max_iter)
        z, _, lin, _, jac = self._evaluate(np.r_[orbit.z / self.unit, 0.0])
        return self.point(z, lam, lin, jac, None, orbit.iterations)

    def newton_fixed(self, zs: np.ndarray, mu: float, max_iter: int,
                     t_prev: np.ndarray | None) -> BranchPoint:
        """
        Find the orbit at fixed μ by multiple-shooting Newton from the section states zs (m, d).

        The step is halved while the residual grows, as in ``shooting.find_orbit``.
        """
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

    def trace(self, first: BranchPoint, max_points: int, on_special: Callable, ds0: float
              ) -> tuple[list[BranchPoint], str]:
        """
        Trace the branch from ``first`` until a bound, max_points or a failure.

        Returns the accepted points and the reason it stopped. ``on_special(a, b, ds)`` is
        called for every accepted interval, a to b, ds apart in arclength.
        """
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

    def _end_at_bound(self, cur: BranchPoint, new: BranchPoint,
                      edge: float) -> BranchPoint | None:
        """Find the orbit exactly at the bound by Newton at fixed λ from the interpolated state."""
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
