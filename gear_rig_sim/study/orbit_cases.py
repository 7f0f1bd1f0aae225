"""
The periodic-orbit side of the study: continuation branches and the measures taken from them.

The continuation branches of a few cases are written beside the sweep CSVs and read back; the
orbit verdicts take their measures from a branch.

A branch is ``orbits.continue_branch`` over the sweep's frequency range, from the case's
static equilibrium at the first frequency. It is written as ``<case>_orbits.csv`` (one row per
orbit) and ``<case>_orbits.json`` (special points, stop reason) by ``orbits.output``, which
reads them back for ``--report-only``, as the sweep CSVs are read. The branches run as tasks
of ``scale.run_tasks`` after the sweeps, on the same processes or Dask cluster.

With excitation the forcing period is 50 mesh periods; the branch is traced by multiple
shooting (one piece per mesh period, docs/orbits.md) through the folds of the secondary
resonance, with the same point budget as without. A branch that stops before the end of the
range (its stop reason says why) is judged only over the frequencies it covers.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

from ..common.files import atomic_write
from ..orbits import ContinuationSettings
from ..orbits import output as orbit_output
from ..orbits.branch import ContinuationResult
from ..orbits.continuation import run_branch
from ..scale.backend import Cluster, TaskError, run_tasks
from .cases import Case

#: the cases whose branch the study traces: the Fig 3 and Fig 6 response diagrams (NC without,
#: CB with driver excitation) and the cases of the unsteady / repeated-jump claims C7, C8, C12
ORBIT_CASES = ('NC_none', 'CB_driver', 'NC_driver', 'NC_load', 'CB_none')
#: the response diagrams drawn from the branches: figure key -> (case, title)
ORBIT_FIGURES = {'fig03_orbits': ('NC_none', 'Fig. 3 response diagram: NC, no excitation'),
                 'fig06_orbits': ('CB_driver', 'Fig. 6 response diagram: CB, driver excitation')}
#: special points that can end a stable stretch of a branch
ENDING_KINDS = ('fold', 'turning_point', 'branch_point', 'period_doubling', 'neimark_sacker')


def orbit_settings(settings: dict) -> ContinuationSettings:
    """Return the continuation settings of a branch over the study's sweep range."""
    return ContinuationSettings(start=float(settings['f_start']), stop=float(settings['f_stop']))


def run_orbits(cases: list[Case], settings: dict, out: Path, log: Callable[[str], None],
               jobs: int | None = None, cluster: Cluster | None = None,
               progress_stream=None) -> dict:
    """
    Trace the branch of every case of ORBIT_CASES among ``cases`` and write its CSV and JSON.

    The branches are tasks of ``scale.run_tasks``, as the sweeps are: on ``jobs`` processes or
    on ``cluster``. Return the status by case (``ok`` with the file names, or the error: a
    branch that cannot start is a result, not a crash).
    """
    todo = [c for c in cases if c.name in ORBIT_CASES]
    if not todo:
        return {}
    log(f'{len(todo)} continuation branches ({", ".join(c.name for c in todo)})')
    cont = orbit_settings(settings)
    status: dict[str, dict] = {}

    def on_done(i: int, res) -> None:
        name = todo[i].name
        if isinstance(res, TaskError):
            status[name] = {'status': 'error', 'reason': f'{res.kind}: {res.reason}'}
            return
        csv_path, json_path = out / f'{name}_orbits.csv', out / f'{name}_orbits.json'
        atomic_write(csv_path, lambda p: orbit_output.write_csv(res, p))
        atomic_write(json_path, lambda p: orbit_output.write_json(res, p))
        status[name] = {'status': 'fault' if res.fault else 'ok', 'csv': csv_path.name,
                        'json': json_path.name, 'rows': len(res.rows),
                        'stop_reason': res.stop_reason}

    stats: list = []
    run_tasks(run_branch, [(dict(c.values), cont) for c in todo], cluster=cluster, jobs=jobs,
              weights=[cont.max_points] * len(todo), on_done=on_done, log=log,
              progress_stream=progress_stream, label='orbits', stats=stats)
    for s in stats:
        if 'csv' in status.get(todo[s.index].name, {}):
            status[todo[s.index].name]['wall_s'] = round(s.seconds, 2)
    return status


def read_orbits(out: Path, st: dict) -> ContinuationResult:
    """Read a case's branch back from the files its status names."""
    return orbit_output.read_result(out / st['csv'], out / st['json'])


# ------------------------------------------------------------------------ measures of a branch

def _f(r: dict, col: str) -> float:
    return float(r[col])


def stable_runs(res: ContinuationResult, period_multiple: int = 1) -> list[dict]:
    """
    Return the stretches of consecutive stable orbits (of period ``period_multiple`` T).

    Along each branch, as frequency intervals [lo, hi] with the branch and the ODTE range.
    """
    col = res.column
    out = []
    for b in sorted({r['branch'] for r in res.rows}):
        rows = [r for r in res.rows if r['branch'] == b
                and r['period_multiple'] == period_multiple]
        run: list[dict] = []
        for r in rows + [None]:
            if r is not None and r['stable']:
                run.append(r)
                continue
            if len(run) >= 2:
                fs = [_f(x, col) for x in run]
                out.append({'branch': b, 'lo_hz': min(fs), 'hi_hz': max(fs),
                            'odte_lo_m': min(x['odte_m'] for x in run),
                            'odte_hi_m': max(x['odte_m'] for x in run)})
            run = []
    return out


def _union(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1] * (1 + 1e-9):
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(a, b) for a, b in out]


def covered_range(res: ContinuationResult) -> tuple[float, float] | None:
    """Return the frequencies the period-1 branches reach (lowest, highest)."""
    fs = [_f(r, res.column) for r in res.rows if r['period_multiple'] == 1]
    return (min(fs), max(fs)) if fs else None


def ending_points(res: ContinuationResult, lo: float, hi: float, rel: float = 2e-3) -> list:
    """
    Return the special points that end the stable stretches at the edges of the gap [lo, hi].

    Special points of ENDING_KINDS, on a period-1 branch: for each edge the one nearest it within
    the gap (widened by ``rel``); between the last stable orbit and the first unstable one lies
    the bifurcation.
    """
    cand = [sp for sp in res.special_points if sp['kind'] in ENDING_KINDS
            and sp.get('period_multiple', 1) == 1
            and lo * (1 - rel) <= float(sp[res.column]) <= hi * (1 + rel)]
    out = []
    for f in (lo, hi):
        if cand:
            sp = min(cand, key=lambda x: abs(math.log(float(x[res.column]) / f)))
            if not any(sp is o for o in out):
                out.append(sp)
    return out


def stable_orbit_verdict(res: ContinuationResult, lo: float, hi: float) -> dict:
    """
    Judge whether a stable period-1 orbit exists at every frequency of [lo, hi].

    Over the part of [lo, hi] the branch covers.

    Returns the covered part, the stable stretches that overlap the band, the largest number of
    stable orbits that coexist there, and the gaps (sub-intervals with no stable period-1 orbit),
    each with the special points that end the stable stretches at its edges; plus the part of
    the band the branch does not reach.
    """
    cov = covered_range(res)
    runs = stable_runs(res)
    out: dict[str, Any] = {'band_hz': [lo, hi], 'branch_range_hz': list(cov) if cov else None,
                           'stop_reason': res.stop_reason}
    if cov is None or cov[1] < lo or cov[0] > hi:
        out.update(covered_hz=None, stable_runs=[], coexisting_max=0, gaps=[],
                   not_covered_hz=[[lo, hi]], stable_everywhere=None)
        return out
    c_lo, c_hi = max(lo, cov[0]), min(hi, cov[1])
    inside = [r for r in runs if r['hi_hz'] >= c_lo and r['lo_hz'] <= c_hi]
    union = _union([(max(r['lo_hz'], c_lo), min(r['hi_hz'], c_hi)) for r in inside])
    gaps, x = [], c_lo
    for a, b in union:
        if a > x * (1 + 1e-9):
            gaps.append((x, a))
        x = max(x, b)
    if x < c_hi * (1 - 1e-9):
        gaps.append((x, c_hi))
    gap_recs = []
    for a, b in gaps:
        gap_recs.append({'lo_hz': a, 'hi_hz': b,
                         'ended_by': [{'kind': e['kind'], 'hz': float(e[res.column])}
                                      for e in ending_points(res, a, b)]})
    # how many stable stretches overlap at the most crowded frequency of the band
    edges = sorted({c_lo, c_hi} | {r['lo_hz'] for r in inside} | {r['hi_hz'] for r in inside})
    mids = [math.sqrt(p * q) for p, q in zip(edges, edges[1:]) if c_lo <= p and q <= c_hi] \
        or [c_lo]
    co = max([sum(1 for r in inside if r['lo_hz'] <= m <= r['hi_hz']) for m in mids] or [0])
    not_cov = []
    if cov[0] > lo:
        not_cov.append([lo, cov[0]])
    if cov[1] < hi:
        not_cov.append([cov[1], hi])
    out.update(covered_hz=[c_lo, c_hi], stable_runs=inside, coexisting_max=co, gaps=gap_recs,
               not_covered_hz=not_cov, stable_everywhere=not gap_recs)
    return out


def folds(res: ContinuationResult) -> list[float]:
    """Return the frequencies of the folds of the period-1 branches, in increasing order."""
    return sorted(float(sp[res.column]) for sp in res.special_points
                  if sp['kind'] == 'fold' and sp.get('period_multiple', 1) == 1)


def resonance_peak(res: ContinuationResult) -> dict | None:
    """
    Return the largest ODTE along the period-1 branches: where, how large, stable or not.

    With the nearest fold (the upper branch of a softening resonance peaks at its fold).
    """
    rows = [r for r in res.rows if r['period_multiple'] == 1]
    if not rows:
        return None
    r = max(rows, key=lambda x: x['odte_m'])
    f = _f(r, res.column)
    fl = folds(res)
    near = min(fl, key=lambda x: abs(math.log(x / f))) if fl else None
    return {'hz': f, 'odte_m': float(r['odte_m']), 'stable': bool(r['stable']),
            'nearest_fold_hz': near}
