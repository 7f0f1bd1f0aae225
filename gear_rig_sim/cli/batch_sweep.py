r"""
``batch_sweep``: offline speed sweeps of the rig from the command line, without ROS.

One sweep (the default), or several independent cases run in parallel::

    batch_sweep --clutch-config CB --excitation driver --out cb.csv
    batch_sweep --f-start 2000 --f-stop 3200 --ratio 1.02 \\
        --case nc:clutch_config=NC --case cb:clutch_config=CB --jobs 2 --out study.csv

Each sweep writes a CSV (one row per point, the columns of ``sweep.CSV_COLUMNS``) and a JSON
summary (``analysis.summarize``: jumps, the multi-valued band and peaks, plus every input). With
``--case NAME:...`` the files are ``<out-stem>_<NAME>.csv`` and ``.json``.

The cases run on the local process pool (``--jobs``) or, with ``--cluster tcp://HOST:PORT`` or
``--cluster local:N``, as Dask tasks (``gear_rig_sim.scale``, docs/scale-out.md); either way
each case's files are written here, as soon as the case is in, and the CSVs are the same bytes.

Exit codes: 0 done; 1 a sweep hit a numerical fault (its rows up to and including the fault row
are written); 2 bad input or an unwritable output (one line naming it; nothing is written);
3 a case raised where it ran (its name and the reason on stderr; the other cases are written);
4 the Dask cluster was lost or not reachable (one line; the cases that finished are written);
130 interrupted by SIGINT (a single sweep writes the points it finished, marked interrupted in
the JSON; several cases write the cases that had finished).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from ..sweep.summary import format_bands, summarize
from ..model.params import MODEL_PARAMETERS, BY_NAME, ParameterError, parse_assignment
from ..common.files import atomic_write, atomic_write_text, check_writable, os_error_text
from ..sweep.grid import DIRECTIONS
from ..response.figures import write_figures
from ..response.point import AnalysisSettings, class_counts
from ..response.sidefile import read_side_file, side_file_path, write_side_file
from ..sweep.results import columns, summary_text, write_csv
from ..sweep.runner import SweepInterrupted, SweepSpec, run_case, run_sweep
from ..scale.backend import (EXIT_CLUSTER_LOST, EXIT_TASK_FAILED, ClusterLost, Interrupted,
                             TaskError, run_tasks)
from ..scale.options import EXIT_TEXT, add_cluster_arguments, cluster_from_args

PROG = 'batch_sweep'
DEFAULT_OUT = 'batch_sweep.csv'

#: sweep settings (not model parameters), with their types, as --case keys and error names
SWEEP_KEYS = {'f_start': float, 'f_stop': float, 'ratio': float, 'direction': str,
              'settle_steps': int, 'average_steps': int}

#: model parameters that a sweep sets itself, so --set cannot
NOT_SETTABLE = {
    'mesh_frequency': 'set by the sweep grid (--f-start, --f-stop, --ratio)',
    'speed_ramp_rate': 'has no effect in batch_sweep: each point steps to its frequency',
}

CASE_NAME = re.compile(r'^[A-Za-z0-9][A-Za-z0-9_.-]*$')


class UsageError(Exception):
    """argparse's own complaint (unknown option, missing value)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _epilog() -> str:
    lines = ['model parameters for --set and --case (name [unit] default):']
    for p in MODEL_PARAMETERS:
        if p.name in NOT_SETTABLE:
            continue
        unit = '' if p.unit in ('-', '') else f' [{p.unit}]'
        lines.append(f'  {p.name}{unit} {p.default!r}')
    lines += ['', 'sweep keys for --case: ' + ', '.join(SWEEP_KEYS),
              '', 'exit status: 0 ok, 1 numerical fault (rows so far written), 2 bad input or an '
              'unwritable output, ' + EXIT_TEXT + ', 130 interrupted (a single sweep writes the '
              'points it finished, several cases the cases that finished)']
    return '\n'.join(lines)


def add_model_arguments(ap) -> None:
    """Add the model options (shorthands for --set, and --set), as batch_sweep reads them."""
    # everything is read as text and checked by the parameter table, so that every bad value
    # is reported the same way: "batch_sweep: error: <param>: <reason>"
    m = ap.add_argument_group('model (shorthands for --set)')
    m.add_argument('--clutch-config', metavar='{NC,CI,CO,CB}',
                   help='one-way clutches (default NC)')
    m.add_argument('--excitation', metavar='{none,driver,load,both}',
                   help='where the periodic excitation enters (default none)')
    m.add_argument('--amplitude', metavar='M', help='excitation amplitude, m (default 3e-6)')
    m.add_argument('--dt', metavar='S', help='integration step, s (default 1e-5)')
    m.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                   help='any model parameter, by the names sim_node declares (repeatable)')


def add_sweep_arguments(ap) -> None:
    """Add the sweep grid and window options."""
    d = SweepSpec()
    s = ap.add_argument_group('sweep')
    s.add_argument('--f-start', metavar='HZ',
                   help=f'first mesh frequency, Hz (default {d.f_start:g})')
    s.add_argument('--f-stop', metavar='HZ',
                   help=f'last mesh frequency, Hz (default {d.f_stop:g})')
    s.add_argument('--ratio', metavar='R',
                   help=f'ratio between neighbouring points (default {d.ratio:g})')
    s.add_argument('--direction', metavar='{' + ','.join(DIRECTIONS) + '}',
                   help=f'sweep direction (default {d.direction})')
    s.add_argument('--settle-steps', metavar='N',
                   help=f'steps discarded after each speed change (default {d.settle_steps})')
    s.add_argument('--average-steps', metavar='N',
                   help=f'steps in each measured window (default {d.average_steps})')


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                 description='Offline up/down speed sweep of the gear rig; writes a CSV of '
                             'window statistics per point and a JSON summary.',
                 epilog=_epilog())
    add_model_arguments(ap)
    add_sweep_arguments(ap)
    o = ap.add_argument_group('output and cases')
    o.add_argument('--out', metavar='FILE.csv', default=DEFAULT_OUT,
                   help=f'CSV to write (default ./{DEFAULT_OUT})')
    o.add_argument('--summary', metavar='FILE.json',
                   help='JSON summary to write (default: the CSV path with .json)')
    o.add_argument('--case', action='append', default=[], metavar='NAME:KEY=VAL,KEY=VAL',
                   help='an independent sweep: the settings above plus these overrides '
                        '(model parameters or sweep keys); repeatable, run in parallel, '
                        'written to <out-stem>_<NAME>.csv')
    o.add_argument('--jobs', metavar='N',
                   help='processes for --case sweeps (default: one per core); a single '
                        'sweep is sequential by nature (each point starts from the last)')
    add_cluster_arguments(o)
    a = ap.add_argument_group('response analysis (docs/analysis.md)')
    a.add_argument('--no-analysis', action='store_true',
                   help='leave out the order spectra and response classes: the classic columns '
                        'only, and no <out-stem>_spectra.npz')
    a.add_argument('--poincare-periods', metavar='N',
                   help=f'forcing periods of the Poincare section per point (default '
                        f'{AnalysisSettings().poincare_periods})')
    a.add_argument('--figures', action='store_true',
                   help='also write <out-stem>_waterfall.png, _bifurcation.png and '
                        '_poincare.png (the section of the point of largest ODTE)')
    return ap


def _number(name: str, text: str, kind: type) -> Any:
    text = text.strip()
    try:
        if kind is int:
            f = float(text)                 # 1e5 steps is a whole number too
            if not f.is_integer():
                raise ValueError
            v = int(text) if text.lstrip('+-').isdigit() else int(f)
        else:
            v = kind(text)
    except (ValueError, OverflowError):
        raise ParameterError(name, f'cannot read {text!r} as {kind.__name__}') from None
    if kind is float and not math.isfinite(v):
        raise ParameterError(name, f'{v} is not a finite number')
    return v


def _model_assignment(text: str) -> tuple[str, Any]:
    name, value = parse_assignment(text)
    if BY_NAME[name].group != 'model':
        raise ParameterError(name, 'is a sim_node setting, not a model parameter')
    if name in NOT_SETTABLE:
        raise ParameterError(name, NOT_SETTABLE[name])
    return name, value


#: the model options that are shorthands for --set: option (attribute) -> parameter
MODEL_SHORTHANDS = (('clutch_config', 'clutch_config'), ('excitation', 'excitation'),
                    ('amplitude', 'excitation_amplitude'), ('dt', 'dt'))


def model_values(args, assignment: Callable[[str], tuple[str, Any]] = _model_assignment
                 ) -> dict:
    """
    Read the model options (``add_model_arguments``) into parameter values, one by one.

    Every ``--set NAME=VALUE`` goes through ``assignment`` (default: a model parameter that
    the sweep does not set itself), then the shorthands (--clutch-config, --excitation,
    --amplitude, --dt); a shorthand that disagrees with a --set of the same parameter is an
    error. ParameterError names the input.
    """
    values: dict[str, Any] = {}
    for text in args.set:
        k, v = assignment(text)
        values[k] = v
    for opt, name in MODEL_SHORTHANDS:
        raw = getattr(args, opt)
        if raw is None:
            continue
        k, v = _model_assignment(f'{name}={raw}')
        if k in values and values[k] != v:
            raise ParameterError(k, f'given twice, as --{opt.replace("_", "-")} and --set')
        values[k] = v
    return values


def parse_case(text: str, keys: dict, assignment=None) -> tuple[str, dict, dict]:
    """
    Read ``NAME:KEY=VAL,KEY=VAL`` into (name, model overrides, overrides of ``keys``).

    ``keys`` maps the run's own keys to their number type; every other key is a model
    parameter, read by ``assignment`` (``_model_assignment`` unless given).
    """
    assignment = assignment or _model_assignment
    name, _, body = text.partition(':')
    name = name.strip()
    if not CASE_NAME.match(name):
        raise ParameterError('case', f'{name!r} is not a case name (letters, digits, _ . -)')
    values, own = {}, {}
    for item in filter(None, (x.strip() for x in body.split(','))):
        key = item.split('=', 1)[0].strip()
        if key in keys:
            if '=' not in item:
                raise ParameterError(key, 'expected KEY=VALUE')
            own[key] = _number(key, item.split('=', 1)[1], keys[key])
        else:
            k, v = assignment(item)
            values[k] = v
    return name, values, own


def parse_command_line(parser, argv: list, err, prog: str, usage: bool = True):
    """
    Parse ``argv``: (args, None), or (None, exit code) once the complaint is written.

    Bad usage gives exit 2 and one line ``PROG: error: ...`` (after the usage when ``usage``);
    ``--help`` gives its own exit code.
    """
    try:
        return parser.parse_args(argv), None
    except UsageError as exc:
        if usage:
            parser.print_usage(err)
        err.write(f'{prog}: error: {exc}\n')
        return None, 2
    except SystemExit as exc:        # --help
        return None, int(exc.code or 0)


def _settings(args) -> tuple[dict, dict]:
    """Model overrides and sweep settings from the options, checked one by one."""
    values = model_values(args)
    sweep: dict[str, Any] = {}
    for key, kind in SWEEP_KEYS.items():
        raw = getattr(args, key)
        if raw is not None:
            sweep[key] = _number(key, raw, kind)
    return values, sweep


def _out_paths(out: str, summary: str | None, case: str | None) -> tuple[Path, Path]:
    csv_path = Path(out)
    json_path = Path(summary) if summary else csv_path.with_suffix('.json')
    if case is not None:
        csv_path = csv_path.with_name(f'{csv_path.stem}_{case}{csv_path.suffix or ".csv"}')
        json_path = json_path.with_name(f'{json_path.stem}_{case}{json_path.suffix or ".json"}')
    for name, p in (('out', csv_path), ('summary', json_path)):
        parent = p.parent if str(p.parent) else Path('.')
        if not parent.is_dir():
            raise ParameterError(name, f'directory {str(parent)!r} does not exist')
        if p.is_dir():
            raise ParameterError(name, f'{str(p)!r} is a directory')
        try:
            check_writable(parent)
        except OSError as exc:
            raise ParameterError(name, f'cannot write in {str(parent)!r}: '
                                 f'{os_error_text(exc)}') from None
    if csv_path.resolve() == json_path.resolve():
        raise ParameterError('summary', 'is the same file as the CSV')
    return csv_path, json_path


class _Job:
    def __init__(self, name, spec, csv_path, json_path):
        self.name, self.spec, self.csv_path, self.json_path = name, spec, csv_path, json_path
        self.model = spec.check()           # every ParameterError surfaces here, before any run
        self.points = len(spec.plan())

    @property
    def side_path(self) -> Path:
        return side_file_path(self.csv_path)

    def figure_path(self, kind: str) -> Path:
        return self.csv_path.with_name(f'{self.csv_path.stem}_{kind}.png')


def _analysis(args) -> AnalysisSettings | None:
    if args.no_analysis:
        if args.poincare_periods is not None or args.figures:
            raise ParameterError('no-analysis', 'goes with neither --poincare-periods nor '
                                 '--figures')
        return None
    if args.poincare_periods is None:
        return AnalysisSettings()
    n = _number('poincare_periods', args.poincare_periods, int)
    if not 2 <= n <= 100_000:
        raise ParameterError('poincare_periods', f'{n} must be in [2, 100000]')
    return AnalysisSettings(poincare_periods=n)


def plan_jobs(args) -> list[_Job]:
    values, sweep = _settings(args)
    cases = [parse_case(c, SWEEP_KEYS) for c in args.case]
    names = [c[0] for c in cases]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ParameterError('case', f'name {sorted(dup)[0]!r} given twice')
    if not cases:
        cases = [(None, {}, {})]
    jobs = []
    seen: dict[Path, str] = {}
    analysis = _analysis(args)
    for name, cv, cs in cases:
        spec = SweepSpec(values={**values, **cv}, label=name or '', analysis=analysis,
                         **{**sweep, **cs})
        csv_path, json_path = _out_paths(args.out, args.summary, name)
        for p in (csv_path, json_path):
            if p.resolve() in seen:
                raise ParameterError('case', f'{name!r} and {seen[p.resolve()]!r} write {p}')
            seen[p.resolve()] = name
        jobs.append(_Job(name, spec, csv_path, json_path))
    return jobs


def _jobs_count(text: str | None) -> int | None:
    if text is None:
        return None
    n = _number('jobs', text, int)
    if n < 1:
        raise ParameterError('jobs', f'{n} must be >= 1')
    return n


class _Progress:
    """One self-overwriting status line on a terminal; nothing otherwise."""

    def __init__(self, stream, label=''):
        self.stream = stream
        self.on = bool(getattr(stream, 'isatty', lambda: False)())
        self.label = f'{label}: ' if label else ''
        self.t0 = time.monotonic()
        self.width = 0

    def __call__(self, i, n, row):
        if not self.on:
            return
        el = time.monotonic() - self.t0
        eta = el / (i + 1) * (n - i - 1)
        text = (f'{self.label}point {i + 1}/{n}  {row["direction"]:>4}  '
                f'{row["mesh_frequency_hz"]:9.1f} Hz  ODTE {row["odte_m"]:.3e} m  '
                f'{el:5.0f} s, ~{eta:.0f} s left')
        self.width = max(self.width, len(text))
        self.stream.write('\r' + text.ljust(self.width))
        self.stream.flush()

    def done(self):
        if self.on and self.width:
            self.stream.write('\r' + ' ' * self.width + '\r')
            self.stream.flush()


def _write(job: _Job, rows: list[dict], side, argv: Sequence[str], wall: float,
           figures: bool = False, interrupted: bool = False) -> dict:
    summary = summarize(rows)
    summary['outcome'] = 'interrupted' if interrupted else 'done'
    if interrupted:
        summary['interrupted_after_points'] = len(rows)
    spec = job.spec
    summary['inputs'] = {
        'case': job.name,
        'command': [PROG, *argv],
        'sweep': {'f_start': spec.f_start, 'f_stop': spec.f_stop, 'ratio': spec.ratio,
                  'direction': spec.direction, 'settle_steps': spec.settle_steps,
                  'average_steps': spec.average_steps, 'planned_points': job.points},
        'overrides': dict(spec.values),
        'model_values': dict(job.model.values),
    }
    summary['csv'] = str(job.csv_path)
    summary['rows'] = len(rows)
    summary['wall_time_s'] = round(wall, 3)
    analysis = job.spec.analysis
    if analysis is not None:
        summary['analysis'] = {'settings': analysis.as_dict(), 'side_file': str(job.side_path),
                               'classes': class_counts(rows)}
    atomic_write(job.csv_path, lambda p: write_csv(rows, p, columns(analysis is not None)))
    atomic_write_text(job.json_path, summary_text(summary))
    if analysis is not None:
        teeth, dt = job.model.values['gear1_teeth'], job.model.values['dt']
        atomic_write(job.side_path, lambda p: write_side_file(p, rows, side, analysis, teeth, dt))
        if figures:
            write_figures(rows, read_side_file(job.side_path), job.figure_path)
    return summary


def _report(job: _Job, rows: list[dict], summary: dict, err) -> None:
    who = f'{PROG}: {job.name}: ' if job.name else f'{PROG}: '
    jumps = ', '.join(f'{d} {len(j)}' for d, j in summary['jumps'].items()) or 'none'
    band = format_bands(summary)
    err.write(f'{who}wrote {summary["rows"]} rows to {job.csv_path} and the summary to '
              f'{job.json_path} ({summary["wall_time_s"]:.1f} s; jumps: {jumps}; '
              f'multi-valued bands: {band})\n')
    for r in rows:
        if r.get('status', 'ok') != 'ok':
            err.write(f'{who}sweep stopped by a numerical fault at '
                      f'{r["mesh_frequency_hz"]:.1f} Hz '
                      f'({r["direction"]}): {r["status"].removeprefix("fault: ")}\n')


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    err = sys.stderr
    args, code = parse_command_line(build_parser(), argv, err, PROG)
    if args is None:
        return code
    try:
        jobs = plan_jobs(args)
        n_proc = _jobs_count(args.jobs)
        cluster = cluster_from_args(args, n_proc)
    except ParameterError as exc:
        err.write(f'{PROG}: error: {exc.name}: {exc.reason}\n')
        return 2
    if len(jobs) > 1 or cluster is not None:
        return run_jobs(jobs, argv, args.figures, err, cluster=cluster, n_proc=n_proc)

    # one sweep, in this process: a progress line per point, and SIGINT keeps the points done
    t0 = time.monotonic()
    bar = _Progress(err)
    side = [] if jobs[0].spec.analysis is not None else None
    try:
        rows, interrupted = run_sweep(jobs[0].spec, progress=bar, side=side), False
    except SweepInterrupted as exc:
        rows, side, interrupted = exc.rows, exc.side, True
    finally:
        bar.done()
    wall = time.monotonic() - t0
    try:
        summary = _write(jobs[0], rows, side, argv, wall, args.figures, interrupted)
    except OSError as exc:
        err.write(f'{PROG}: error: out: cannot write {jobs[0].csv_path} or its companions: '
                  f'{os_error_text(exc)}\n')
        return 2
    _report(jobs[0], rows, summary, err)
    if interrupted:
        return 130
    return 1 if summary['faults'] else 0


class _WriteFailed(Exception):
    def __init__(self, job: _Job, exc: OSError):
        super().__init__(str(exc))
        self.job, self.exc = job, exc


def run_jobs(jobs: list[_Job], argv: Sequence[str], figures: bool, err, cluster=None,
             n_proc: int | None = None) -> int:
    """
    Run the jobs as tasks and write each case as it arrives; return the exit status.

    The tasks run on the process pool, or on Dask with ``cluster``. Each JSON's ``wall_time_s``
    is the time from the start of the run to that case's arrival.
    """
    t0 = time.monotonic()
    faults, failed = [], []

    def on_done(i: int, out) -> None:
        job = jobs[i]
        if isinstance(out, TaskError):
            failed.append(job.name)
            err.write(f'{PROG}: {job.name or "sweep"}: failed where it ran: {out.kind}: '
                      f'{out.reason}\n')
            return
        rows, side = out
        try:
            summary = _write(job, rows, side, argv, time.monotonic() - t0, figures)
        except OSError as exc:
            raise _WriteFailed(job, exc) from None
        _report(job, rows, summary, err)
        if summary['faults']:
            faults.append(job.name)

    if _Progress(err).on:
        where = (cluster.describe() if cluster is not None else
                 f'{min(n_proc or os.cpu_count() or 1, len(jobs))} processes')
        err.write(f'{PROG}: running {len(jobs)} cases on {where}\n')
    try:
        run_tasks(run_case, [j.spec for j in jobs], cluster=cluster, jobs=n_proc,
                  weights=[j.points for j in jobs], on_done=on_done,
                  log=lambda msg: err.write(f'{PROG}: {msg}\n'), progress_stream=err,
                  label=PROG)
    except Interrupted as exc:
        n = sum(r is not None for r in exc.results)
        err.write(f'\n{PROG}: interrupted; ' + (f'{n} of {len(jobs)} cases had finished and are '
                                                'written\n' if n else
                                                'no case had finished, nothing written\n'))
        return 130
    except ClusterLost as exc:
        err.write(f'{PROG}: error: cluster: {exc}\n')
        return EXIT_CLUSTER_LOST
    except _WriteFailed as exc:
        err.write(f'{PROG}: error: out: cannot write {exc.job.csv_path} or its companions: '
                  f'{os_error_text(exc.exc)}\n')
        return 2
    if failed:
        return EXIT_TASK_FAILED
    return 1 if faults else 0


if __name__ == '__main__':
    sys.exit(main())
