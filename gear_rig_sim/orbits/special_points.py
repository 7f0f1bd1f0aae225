"""
Special points of a branch: their test functions, their detection and their location.

Between two accepted points the sign changes of test functions mark special points, which are
then located by a secant-bisection on the arclength (:func:`locate`):

* fold: the tangent's μ-component changes sign (a turning point) and det(M - I) with it;
* period doubling: det(M + I) changes sign (a real multiplier through -1);
* Neimark-Sacker: a complex pair crosses |μ| = 1;
* grazing: the orbit's DTE minimum or maximum crosses +b or -b.

:class:`SpecialPoints` keeps the records of one continuation (every branch), drops the
turning points that are the fixed-step map's roughness rather than folds, and marks the
grazings that come shortly before a fold.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import floquet as FQ
from .shooting import NoConvergence, Orbit

if TYPE_CHECKING:                      # arclength imports this module
    from .arclength import BranchPoint, Tracer

#: test function -> (kind, edge, extreme) for the grazing tests
_GRAZING = {'graze_min_+b': ('+b', 'min'), 'graze_max_+b': ('+b', 'max'),
            'graze_min_-b': ('-b', 'min'), 'graze_max_-b': ('-b', 'max')}

#: two turning points in a row within this fraction of the parameter are one zigzag of the
#: fixed-step map's roughness, not two folds (``SpecialPoints._zigzag``)
ZIGZAG = 1e-3

#: a grazing is "shortly before" a fold that follows it on the branch within this fraction
#: of the parameter value
SHORTLY_BEFORE = 0.02


def special_point_tests(orbit: Orbit, t: np.ndarray, b: float) -> dict:
    """Return the test functions at an orbit with tangent t; b is half the backlash."""
    st, mu = orbit.stats, orbit.multipliers
    return {'fold': t[-1], 'det_m_minus_i': FQ.fold_test(mu),
            'period_doubling': FQ.period_doubling_test(mu),
            'neimark_sacker': FQ.neimark_sacker_test(mu),
            'graze_min_+b': st.dte_min_m - b, 'graze_max_+b': st.dte_max_m - b,
            'graze_min_-b': st.dte_min_m + b, 'graze_max_-b': st.dte_max_m + b}


def locate(tracer: Tracer, a: BranchPoint, b: BranchPoint, ds: float, key: str) -> BranchPoint:
    """
    Find the point between a (s = 0) and b (s = ds) where tests[key] = 0.

    Illinois (secant with bisection's guarantee) on the arclength s from a along a's
    tangent; every trial point is corrected onto the branch. Stops when the corrected
    parameter values at both ends of the bracket, and the change the tangent allows across
    it, agree to ``locate_tol`` (relative).
    """
    lo, hi, p_lo, p_hi = 0.0, ds, a, b
    flo, fhi = a.tests[key], b.tests[key]
    side = 0
    scale = tracer.mu_scale
    for _ in range(60):
        lam_ref = max(abs(p_lo.orbit.lam), abs(p_hi.orbit.lam), 1e-300)
        spread = abs(p_hi.orbit.lam - p_lo.orbit.lam)
        # dλ/dμ = (g1 - g0) λ through log λ, (g1 - g0) otherwise
        slope = max(abs(p_lo.t[-1]), abs(p_hi.t[-1])) * (hi - lo) * scale * (
            lam_ref if tracer.s.use_log else 1.0)
        # a fold is also driven to t_μ ≈ 0, so that its multiplier sits on +1
        f_best = min(abs(flo), abs(fhi))
        if (max(spread, slope) <= tracer.s.locate_tol * lam_ref
                and (key != 'fold' or f_best < 1e-7)) or hi - lo < 1e-12 * ds:
            break
        s_try = hi - fhi * (hi - lo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
        if not (lo + 0.01 * (hi - lo) < s_try < hi - 0.01 * (hi - lo)):
            s_try = 0.5 * (lo + hi)
        try:
            p = tracer.correct(a.w, a.t, s_try, t_prev=a.t, jac_from=a.jac)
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


def _changes(a: BranchPoint, b: BranchPoint, key: str) -> bool:
    return (a.tests[key] > 0) != (b.tests[key] > 0)


class SpecialPoints:
    """
    The special points of one continuation, every branch, in the order they were found.

    ``records`` are dicts: the kind, the parameter (under ``column``), the branch, the orbit's
    multipliers, ODTE, DTE extremes, stability and state, and per kind what else is known;
    keys that start with ``_`` are for the run only (:meth:`public` drops them).
    """

    def __init__(self, column: str, locate_tol: float):
        self.column = column
        self.locate_tol = locate_tol
        self.records: list[dict] = []
        self.zigzags: dict[int, int] = {}       # branch -> turning-point pairs dropped

    def _record(self, kind: str, p: BranchPoint, branch: int, position: float,
                **extra) -> dict:
        o = p.orbit
        rec = {'kind': kind, self.column: o.lam, 'branch': branch,
               'period_multiple': o.period_multiple,
               'multipliers': [[float(m.real), float(m.imag)] for m in o.multipliers],
               'odte_m': o.stats.odte_m, 'dte_min_m': o.stats.dte_min_m,
               'dte_max_m': o.stats.dte_max_m, 'stable': bool(o.stable),
               'state': [float(v) for v in o.z], '_position': position, '_point': p}
        rec.update(extra)
        return rec

    def detect(self, tracer: Tracer, branch: int, index: int, a: BranchPoint, b: BranchPoint,
               ds: float) -> None:
        """Locate and record the special points between accepted points a and b, ds apart."""
        found = []
        turning = _changes(a, b, 'fold')
        crossing = _changes(a, b, 'det_m_minus_i')
        if turning or crossing:
            key = 'fold' if turning else 'det_m_minus_i'
            p = locate(tracer, a, b, ds, key)
            kind = 'fold' if turning and crossing else 'turning_point' if turning \
                else 'branch_point'
            found.append(self._record(kind, p, branch, index,
                                      real_multiplier_through_plus_one=bool(crossing),
                                      parameter_turns=bool(turning)))
        if _changes(a, b, 'period_doubling'):
            found.append(self._record('period_doubling',
                                      locate(tracer, a, b, ds, 'period_doubling'),
                                      branch, index))
        if _changes(a, b, 'neimark_sacker'):
            p = locate(tracer, a, b, ds, 'neimark_sacker')
            if FQ.complex_pair_on_circle(p.orbit.multipliers, 1e-2):
                found.append(self._record('neimark_sacker', p, branch, index))
        for key, (edge, extreme) in _GRAZING.items():
            if _changes(a, b, key):
                found.append(self._record('grazing', locate(tracer, a, b, ds, key), branch,
                                          index, edge=edge, extreme=extreme))
        # a vertical stretch of branch (the linear Mathieu-Hill tongue boundary, where the
        # doubled orbit's amplitude is free while the teeth stay in contact) turns in λ at
        # rounding level again and again: one turning point there, not many
        last = {}
        for rec in reversed(self.records):
            if rec['branch'] == branch:
                last.setdefault(rec['kind'], rec)
        keep = []
        for rec in found:
            prev = last.get(rec['kind'])
            if prev is not None and rec['kind'] in ('fold', 'turning_point') and abs(
                    prev[self.column] - rec[self.column]) <= 10 * self.locate_tol * abs(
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
        self.records.extend(sorted(found, key=lambda r: r['_position']))

    def _zigzag(self, rec: dict, branch: int) -> bool:
        """
        Tell whether rec and the turning point before it are one zigzag; drop that one if so.

        Two turning points in a row closer than ZIGZAG of the parameter: the branch goes on
        as before them, so they are the fixed-step map's roughness near a fold (see
        docs/orbits.md), not two folds. Drop both (the earlier one from the list) and count.
        """
        prev = next((r for r in reversed(self.records) if r['branch'] == branch
                     and r['kind'] in ('fold', 'turning_point')), None)
        if prev is None or abs(prev[self.column] - rec[self.column]) > ZIGZAG * abs(
                rec[self.column]):
            return False
        self.records.remove(prev)
        self.zigzags[branch] = self.zigzags.get(branch, 0) + 1
        return True

    def mark_grazing_before_folds(self) -> None:
        """Say of each grazing whether a fold follows it on the same branch shortly after."""
        column = self.column
        special = self.records
        for i, g in enumerate(special):
            if g['kind'] != 'grazing':
                continue
            nxt = next((s for s in special[i + 1:] if s['branch'] == g['branch']
                        and s['kind'] in ('fold', 'turning_point')), None)
            g['next_fold'] = None if nxt is None else nxt[column]
            g['shortly_before_fold'] = bool(nxt is not None and abs(
                nxt[column] - g[column]) <= SHORTLY_BEFORE * abs(nxt[column]))

    def public(self) -> list[dict]:
        """Return the records without their run-only (``_``) keys, as the result has them."""
        return [{k: v for k, v in s.items() if not k.startswith('_')} for s in self.records]
