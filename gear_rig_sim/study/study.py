"""
The study: which cases to run, running them, and the Study that reads their results back.

The cases run in parallel, one CSV each; the :class:`Study` reads the CSVs back, measures every
case and evaluates the claims.

The analysis always reads the CSVs back rather than the rows in memory, so every number the page
quotes comes from the files written (and ``--report-only`` gives the same page).
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

from ..common.files import atomic_write
from ..model.params import ParameterError, model_defaults
from ..response.point import AnalysisSettings
from ..response.sidefile import side_file_path, write_side_file
from ..sweep.grid import sweep_plan
from ..sweep.results import CSV_COLUMNS_WITH_ANALYSIS, read_csv, write_csv
from ..scale.backend import Cluster, TaskError, run_tasks
from ..sweep.runner import SweepSpec, run_case
from .cases import READINGS, Case, build_cases
from .claims import CLAIMS
from .claims_base import NA, Ctx
from .figures import FIGURES, figure_key
from .measures import analyse_case
from .orbit_cases import read_orbits


def select_cases(only: list[str]) -> tuple[list[Case], list[str]]:
    """
    Return the cases the figures named in ``only`` need, and those figures' keys.

    The cases in run order (all cases when ``only`` is empty), the figure keys in the order given.
    """
    cases = build_cases()
    if not only:
        return cases, list(FIGURES)
    figs = []
    for item in only:
        for part in filter(None, (p.strip() for p in item.split(','))):
            k = figure_key(part)
            if k not in figs:
                figs.append(k)
    need = {n for f in figs for n in FIGURES[f][1]}
    return [c for c in cases if c.name in need], figs


def _write_side(path: Path, rows: list[dict], side: list[dict], spec: SweepSpec) -> str:
    """Write the case's analysis side file (spectra and Poincare sections); return its name."""
    model = spec.check()
    atomic_write(path, lambda p: write_side_file(p, rows, side, spec.analysis,
                                                 model.values['gear1_teeth'], model.dt))
    return path.name


def run_cases(cases: list[Case], settings: dict, out: Path, jobs: int | None,
              log: Callable[[str], None], cluster: Cluster | None = None,
              progress_stream=None) -> tuple[dict, dict]:
    """
    Sweep every case up and down, and write its CSV and side file as each case arrives.

    On ``jobs`` processes, or as Dask tasks on ``cluster``, with the response analysis
    (``AnalysisSettings()``) in the sweep loop; the files are ``out/<case>.csv`` (with the
    analysis columns) and its side file ``out/<case>_spectra.npz``.

    A case the parameter check refuses (a clutch stiffness beyond the dt limit) is a result, not
    an error: it is recorded as refused with the reason; a case that raised where it ran is
    recorded as failed with the reason. Returns (status by case, timing). SIGINT and a lost
    cluster raise ``scale.backend.Interrupted`` / ``ClusterLost`` with the finished CSVs on disk.
    """
    status: dict[str, dict] = {}
    specs, runnable = [], []
    for c in cases:
        spec = SweepSpec(values=dict(c.values), label=c.name, analysis=AnalysisSettings(),
                         **settings)
        try:
            spec.check()
        except ParameterError as exc:
            status[c.name] = {'status': 'refused', 'reason': f'{exc.name}: {exc.reason}'}
            continue
        specs.append(spec)
        runnable.append(c)
    n_proc = min(jobs or os.cpu_count() or 1, max(len(specs), 1))
    load = os.getloadavg()[0]
    n_pts = len(sweep_plan(settings['f_start'], settings['f_stop'], settings['ratio'], 'updown'))
    where = cluster.describe() if cluster is not None else f'{n_proc} processes'
    log(f'{len(specs)} up/down sweeps of {n_pts} points on {where}'
        f'{f" ({len(cases) - len(specs)} refused)" if len(specs) < len(cases) else ""}')

    def on_done(i: int, res) -> None:
        c = runnable[i]
        if isinstance(res, TaskError):
            status[c.name] = {'status': 'failed', 'reason': f'{res.kind}: {res.reason}'}
            log(f'{c.name}: failed where it ran: {res.kind}: {res.reason}')
            return
        rows, side = res
        path = out / f'{c.name}.csv'
        atomic_write(path, lambda p: write_csv(rows, p, CSV_COLUMNS_WITH_ANALYSIS))
        faults = [r['status'] for r in rows if r.get('status', 'ok') != 'ok']
        status[c.name] = {'status': 'fault' if faults else 'ok', 'csv': path.name,
                          'reason': faults[0] if faults else ''}
        if side is not None:
            status[c.name]['side'] = _write_side(side_file_path(path), rows, side,
                                                 specs[i])

    t0 = time.monotonic()
    if specs:
        run_tasks(run_case, specs, cluster=cluster, jobs=n_proc, weights=[n_pts] * len(specs),
                  on_done=on_done, log=log, progress_stream=progress_stream, label='sweeps')
    sweeps_wall = time.monotonic() - t0
    timing = {'sweeps_wall_s': sweeps_wall, 'cases_run': len(specs), 'jobs': n_proc,
              'cpu_count': os.cpu_count(), 'loadavg_before': load}
    if cluster is not None:
        timing['cluster'] = cluster.describe()
    return status, timing


class Study:
    """The cases' rows (read back from their CSVs) and metrics."""

    def __init__(self, cases: list[Case], settings: dict, out: Path):
        self.cases = {c.name: c for c in cases}
        self.settings = settings
        self.out = out
        self.results: dict[str, dict] = {}
        self.orbits: dict = {}                  # case -> ContinuationResult (read back)
        self.orbit_status: dict[str, dict] = {}

    def values(self, name: str) -> dict:
        """Return the full model values of a case: Table 1 with the case's overrides."""
        v = model_defaults()
        v.update(self.cases[name].values)
        return v

    def load(self, status: dict) -> None:
        """Read back and measure the CSV of every case that ran; the others keep their status."""
        for name, case in self.cases.items():
            st = status.get(name, {'status': 'not run'})
            entry = {'status': st['status'], 'reason': st.get('reason', ''), 'rows': [],
                     'metrics': None, 'csv': st.get('csv'), 'side': st.get('side')}
            if st['status'] in ('ok', 'fault'):
                rows = read_csv(self.out / st['csv'])
                entry['rows'] = rows
                entry['metrics'] = analyse_case(rows, self.values(name), self.settings)
            self.results[name] = entry

    def load_orbits(self, status: dict) -> None:
        """Read back the continuation branch of every case that has one."""
        self.orbit_status = dict(status)
        for name, st in status.items():
            if st.get('status') in ('ok', 'fault') and name in self.cases:
                self.orbits[name] = read_orbits(self.out, st)

    def evaluate(self) -> list[dict]:
        """
        Evaluate every claim under the default reading, and under each reading that applies.

        A reading applies to a claim where it substitutes one of the claim's cases and all the
        claim's cases are available under it.
        """
        out = []
        for cl in CLAIMS:
            ctx = Ctx(self)
            rec = {'id': cl.cid, 'where': cl.where, 'claim': cl.text, 'short': cl.short,
                   'core': list(cl.core), 'alternatives': []}
            if not all(ctx.has(n) for n in cl.core):
                missing = [n for n in cl.core if not ctx.has(n)]
                rec.update(verdict='not run', evidence=f'needs {", ".join(missing)}', numbers={})
                out.append(rec)
                continue
            v, ev, nums = cl.fn(ctx)
            rec.update(verdict=v, evidence=ev, numbers=nums)
            if v != NA:
                for rd in READINGS:
                    avail = set(rd.subs) | {n for n in self.cases
                                            if rd.unaffected(self.cases[n].values)}
                    if not any(n in rd.subs for n in cl.core) or not set(cl.core) <= avail:
                        continue
                    actx = Ctx(self, rd.subs, avail)
                    if not all(actx.has(n) for n in cl.core):
                        continue
                    av, aev, anums = cl.fn(actx)
                    rec['alternatives'].append({'reading': rd.key, 'title': rd.title,
                                                'verdict': av, 'evidence': aev, 'numbers': anums})
            out.append(rec)
        return out
