"""
``paper_study``: the paper's parametric study (sections 3 and 4) regenerated from offline sweeps.

The study ends in a claim-by-claim verdict.

    paper_study                                  # the paper's settings, every case, all cores
    paper_study --doc docs/paper_reproduction.md # ... and write the verdict page there too
    paper_study --quick                          # coarse grid, short windows: a look in seconds
    paper_study --only fig11,fig12 --jobs 2      # just the cases those figures need
    paper_study --report-only                    # re-analyse the CSVs already in --out

Every case is an up-and-down sweep (``sweep.SweepSpec``), one task each through
``scale.run_tasks``: on the local process pool (``--jobs``) or on Dask (``--cluster ADDRESS`` or
``--cluster local:N``, docs/scale-out.md); each case's CSV is written as it arrives.
Into ``--out`` (default ``runs/paper_study/``) go one CSV per case (``sweep.write_csv``), one PNG
per figure, ``results.json`` (every number a verdict uses) and ``paper_reproduction.md`` (the
verdicts). The analysis reads the CSVs back, so every quoted number comes from the files written.

The study itself is :mod:`gear_rig_sim.study`: the cases (``cases``), the measures
(``measures``), the claims (``claims*``), the figures (``figures``), the page and results.json
(``report``) and the running of the cases (``study``). This module only reads the command line.

Exit codes: 0 done (refused or faulted cases are results, reported in the page); 1 a result file
could not be written after the sweeps ran (the line names it); 2 bad input: an option, an --out or
--doc that cannot be written, a --report-only without a readable results.json (nothing is run or
written); 3 a case raised where it ran (named on stderr and in the page; the other cases are
written and judged); 4 the Dask cluster was lost or not reachable (one line; the CSVs of the cases
that finished are in DIR, no page); 130 interrupted (the same).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Sequence

from ..common.files import check_writable, os_error_text
from ..model.params import ParameterError
from ..study.cases import build_cases
from ..study.figures import FIGURES, make_figures, make_orbit_figures
from ..study.linear import excitation_transfer
from ..study.orbit_cases import run_orbits
from ..study.report import DOC_NAME, write_report
from ..study.study import Study, run_cases, select_cases
from ..sweep.grid import PAPER, STUDY_QUICK, sweep_plan
from ..sweep.runner import SweepSpec
from ..scale.backend import EXIT_CLUSTER_LOST, EXIT_TASK_FAILED, ClusterLost, Interrupted
from ..scale.options import EXIT_TEXT, add_cluster_arguments, cluster_from_args
from .batch_sweep import _number

PROG = 'paper_study'
DEFAULT_OUT = os.path.join('runs', 'paper_study')


class OneLineParser(argparse.ArgumentParser):
    """An argument error is one line, ``<prog>: error: <what>``, and exit 2 (no usage block)."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def writable_dir(name: str, path: Path) -> None:
    """
    Raise ParameterError unless ``path`` is, or can be made, a directory we can write in.

    Nothing is left on disk: the nearest existing ancestor is tried with a temporary file.
    """
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ParameterError(name, f'{str(path)!r} cannot be a directory: {str(probe)!r} is a '
                             'file')
    try:
        check_writable(probe)
    except OSError as exc:
        raise ParameterError(name, f'cannot write in {str(probe)!r}: {os_error_text(exc)}') \
            from None


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Regenerate the paper\'s parametric study (Figs 3-13) from offline up/down '
                    'sweeps and write a claim-by-claim verdict page.',
        epilog='figures for --only: ' + ', '.join(f'{k} ({v[0]})' for k, v in FIGURES.items())
        + '\n\nexit codes: 0 done (refused or faulted cases are results, in the page); 1 a '
        'result file could not be written after the sweeps ran; 2 bad input (an option, an '
        '--out or --doc that cannot be written, --report-only without a readable '
        'results.json): nothing is run or written; ' + EXIT_TEXT + '; 130 interrupted')
    ap.add_argument('--quick', action='store_true',
                    help=f'reduced settings: {STUDY_QUICK.f_start:g}-{STUDY_QUICK.f_stop:g} Hz, '
                         f'ratio {STUDY_QUICK.ratio:g}, settle {STUDY_QUICK.settle_steps}, '
                         f'average {STUDY_QUICK.average_steps} (the options below override it)')
    ap.add_argument('--ratio', metavar='R', help=f'grid ratio (default {PAPER.ratio:g})')
    ap.add_argument('--f-start', metavar='HZ',
                    help=f'first mesh frequency (default {PAPER.f_start:g})')
    ap.add_argument('--f-stop', metavar='HZ',
                    help=f'last mesh frequency (default {PAPER.f_stop:g})')
    ap.add_argument('--settle-steps', metavar='N', help=f'default {PAPER.settle_steps}')
    ap.add_argument('--average-steps', metavar='N', help=f'default {PAPER.average_steps}')
    ap.add_argument('--jobs', metavar='N', help='processes (default: one per core)')
    add_cluster_arguments(ap)
    ap.add_argument('--out', metavar='DIR', default=DEFAULT_OUT, help=f'default {DEFAULT_OUT}/')
    ap.add_argument('--only', metavar='FIG', action='append', default=[],
                    help='only the cases of these figures (fig03..fig13, 3..13, alt; comma '
                         'separated or repeated)')
    ap.add_argument('--doc', metavar='FILE.md',
                    help=f'also write the verdict page here (it always goes to DIR/{DOC_NAME})')
    ap.add_argument('--report-only', action='store_true',
                    help='run nothing: re-analyse the CSVs listed in DIR/results.json and rewrite '
                         'the figures, results.json and the page')
    return ap


def _settings(args) -> dict:
    s = (STUDY_QUICK if args.quick else PAPER).as_dict()
    for opt, key, kind in (('ratio', 'ratio', float), ('f_start', 'f_start', float),
                           ('f_stop', 'f_stop', float), ('settle_steps', 'settle_steps', int),
                           ('average_steps', 'average_steps', int)):
        raw = getattr(args, opt)
        if raw is not None:
            s[key] = _number(key, raw, kind)
    return s


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    err = sys.stderr
    t_all = time.monotonic()
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if exc.code in (0, None) else 2
    # every check before anything is run or written: bad input exits 2 with nothing on disk
    try:
        out = Path(args.out)
        jobs = None
        if args.jobs is not None:
            jobs = _number('jobs', args.jobs, int)
            if jobs < 1:
                raise ParameterError('jobs', f'{jobs} must be >= 1')
        writable_dir('out', out)
        if args.doc:
            doc = Path(args.doc)
            if doc.is_dir():
                raise ParameterError('doc', f'{args.doc!r} is a directory')
            if not doc.resolve().parent.is_dir():
                raise ParameterError('doc', f'directory of {args.doc!r} does not exist')
            try:
                check_writable(doc.resolve().parent)
            except OSError as exc:
                raise ParameterError('doc', f'cannot write {args.doc!r}: '
                                     f'{os_error_text(exc)}') from None
        cluster = cluster_from_args(args, jobs)
        if args.report_only:
            # the settings, figures and case statuses of the run that wrote the CSVs
            try:
                prev = json.loads((out / 'results.json').read_text())
            except ValueError as exc:
                raise ParameterError('report-only', f'{out / "results.json"} is not JSON '
                                     f'({exc})') from None
            settings = prev['settings']
            figs = prev['figures_requested']
            names = set(prev['cases'])
            cases = [c for c in build_cases() if c.name in names]
            status = {n: prev['cases'][n] for n in names}
            status['__orbits__'] = prev.get('orbits', {})    # the branches' files, popped in _run
            timing = prev.get('timing', {})
            command = prev.get('command', [PROG])
        else:
            settings = _settings(args)
            cases, figs = select_cases(args.only)
            sweep_plan(settings['f_start'], settings['f_stop'], settings['ratio'], 'updown')
            SweepSpec(**settings).check()
            command = [PROG, *argv]
            status, timing = {}, {}
    except ParameterError as exc:
        err.write(f'{PROG}: error: {exc.name}: {exc.reason}\n')
        return 2
    except FileNotFoundError as exc:
        err.write(f'{PROG}: error: report-only: {exc.filename} not found (run the study first)\n')
        return 2
    except (KeyError, TypeError) as exc:
        err.write(f'{PROG}: error: report-only: {out / "results.json"} lacks {exc} (not one '
                  'this tool wrote)\n')
        return 2
    try:
        return _run(args, out, jobs, cluster, settings, cases, figs, status, timing, command,
                    t_all)
    except OSError as exc:
        err.write(f'{PROG}: error: cannot write {exc.filename or out}: {os_error_text(exc)}\n')
        return 1


def _run(args, out, jobs, cluster, settings, cases, figs, status, timing, command,
         t_all) -> int:
    err = sys.stderr

    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        try:
            status, timing = run_cases(cases, settings, out, jobs,
                                       lambda msg: err.write(f'{PROG}: {msg}\n'),
                                       cluster=cluster, progress_stream=err)
            t_orb = time.monotonic()
            status['__orbits__'] = run_orbits(cases, settings, out,
                                              lambda msg: err.write(f'{PROG}: {msg}\n'),
                                              jobs=jobs, cluster=cluster, progress_stream=err)
            timing['orbits_wall_s'] = time.monotonic() - t_orb
        except Interrupted as exc:
            n = sum(r is not None for r in exc.results)
            err.write(f'\n{PROG}: interrupted; the files of the {n} tasks that finished are in '
                      f'{out}, no page written\n')
            return 130
        except ClusterLost as exc:
            err.write(f'{PROG}: error: cluster: {exc}; the files of the tasks that finished are '
                      f'in {out}, no page written\n')
            return EXIT_CLUSTER_LOST

    orbit_status = status.pop('__orbits__', {})
    study = Study(cases, settings, out)
    try:
        study.load(status)
        study.load_orbits(orbit_status)
    except (OSError, ValueError, KeyError) as exc:
        # a folder whose files another version wrote, or that lost one: name it, write nothing
        err.write(f"{PROG}: error: {'report-only: ' if args.report_only else ''}"
                  f'cannot read the run in {out}: '
                  f'{" ".join(str(exc).split())}\n')
        return 2 if args.report_only else 1
    claims = study.evaluate()
    pngs = make_figures(study, figs)
    orbit_pngs = make_orbit_figures(study)
    # the excitation runs at the shaft frequency, fm/50
    f_lo, f_hi = settings['f_start'] / 50, settings['f_stop'] / 50
    transfer = {f'{cfg}_{side}': excitation_transfer(cfg, side, f_lo, f_hi)
                for cfg, side in (('NC', 'driver'), ('NC', 'load'), ('CB', 'driver'),
                                  ('CB', 'load'))}
    if not args.report_only:
        timing['total_wall_s'] = time.monotonic() - t_all
    write_report(study, claims, command=command, figs=figs, pngs=pngs, timing=timing,
                 transfer=transfer, doc_copy=Path(args.doc) if args.doc else None,
                 orbit_pngs=orbit_pngs)

    v: dict[str, int] = {}
    for c in claims:
        v[c['verdict']] = v.get(c['verdict'], 0) + 1
    n_csv = sum(1 for r in study.results.values() if r['csv'])
    err.write(f'{PROG}: wrote {len(pngs)} figures, {n_csv}'
              f' CSVs, results.json and {DOC_NAME} to {out}'
              f'{f" and {args.doc}" if args.doc else ""}; verdicts: '
              + ', '.join(f'{k} {n}' for k, n in v.items())
              + (f'; sweeps {timing["sweeps_wall_s"]:.1f} s, total {timing["total_wall_s"]:.1f} s'
                 if timing else '') + '\n')
    for n, r in study.results.items():
        if r['status'] in ('refused', 'fault', 'failed'):
            err.write(f'{PROG}: {n}: {r["status"]}: {r["reason"]}\n')
    return EXIT_TASK_FAILED if any(r['status'] == 'failed' for r in study.results.values()) else 0


if __name__ == '__main__':
    sys.exit(main())
