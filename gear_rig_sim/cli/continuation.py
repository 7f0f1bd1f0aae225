r"""
``continuation``: branches of periodic orbits of the gear rig, with their stability.

    continuation --out nc.csv --sweep-csv batch_sweep.csv
    continuation --parameter clutch_stiffness --start 5e3 --stop 5e5 --clutch-config CB \
        --set mesh_frequency=2500 --out cb_kc.csv
    continuation --f-start 2000 --f-stop 3000 --case nc:clutch_config=NC \
        --case cb:clutch_config=CB,excitation=driver --cluster local:2 --out br.csv

Writes a CSV (one row per orbit), a JSON of special points beside it (same stem) and a PNG
diagram (``--png``, default the CSV stem). ``docs/orbits.md`` describes method and columns.

Several branches (``--case NAME:KEY=VAL,...``, the syntax of batch_sweep: model parameters and
``start``/``stop``) run in parallel, one task each, on the local process pool or with
``--cluster`` on Dask (docs/scale-out.md), and write ``<out-stem>_<NAME>.csv``, ``.json`` and
``.png`` as each arrives. A single branch runs in this process, or as one task with --cluster.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from .batch_sweep import (_model_assignment, _number, _Parser, model_values, parse_case,
                          parse_command_line)
from ..scale.backend import (EXIT_CLUSTER_LOST, EXIT_TASK_FAILED, ClusterLost, Interrupted,
                             TaskError, run_tasks)
from ..scale.options import EXIT_TEXT as CLUSTER_EXIT_TEXT, add_cluster_arguments, \
    cluster_from_args
from ..model.params import MODEL_PARAMETERS, ParameterError, parse_assignment
from ..sweep.results import read_csv
from ..orbits import output
from ..orbits.branch import ContinuationSettings
from ..orbits.continuation import continue_branch, prepare, run_branch
from ..orbits.flow import NOT_CONTINUABLE

PROG = 'continuation'
DEFAULT_OUT = 'continuation.csv'

EXIT_TEXT = ('exit status: 0 done (also when the branch stopped early: the reason is in the '
             'JSON\'s stop_reason and on stderr); 1 a numerical fault of the kernel (the rows '
             'so far are written); 2 bad input (nothing is written); ' + CLUSTER_EXIT_TEXT +
             '; 130 interrupted (several cases: the finished ones are written)')


def _epilog() -> str:
    names = [p.name for p in MODEL_PARAMETERS if p.type is float and p.name not in NOT_CONTINUABLE]
    return ('parameters for --parameter: ' + ', '.join(names) + '\n\n' + EXIT_TEXT)


def build_parser() -> argparse.ArgumentParser:
    d = ContinuationSettings()
    ap = _Parser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                 description='Pseudo-arclength continuation of the rig\'s periodic orbits with '
                             'Floquet stability; writes a CSV per orbit, a JSON of special points '
                             'and a PNG diagram.', epilog=_epilog())
    m = ap.add_argument_group('model (as batch_sweep)')
    m.add_argument('--clutch-config', metavar='{NC,CI,CO,CB}',
                   help='one-way clutches (default NC)')
    m.add_argument('--excitation', metavar='{none,driver,load,both}',
                   help='where the periodic excitation enters (default none)')
    m.add_argument('--amplitude', metavar='M', help='excitation amplitude, m (default 3e-6)')
    m.add_argument('--dt', metavar='S', help='the sweep step at which ODTE is evaluated, s '
                                             '(default 1e-5)')
    m.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                   help='any model parameter (repeatable); mesh_frequency too when continuing '
                        'in another parameter')
    c = ap.add_argument_group('continuation')
    c.add_argument('--parameter', metavar='NAME', default='mesh_frequency',
                   help='the float model parameter to continue in (default mesh_frequency)')
    c.add_argument('--start', metavar='X', help='the branch starts here (mesh frequency: '
                                                'default 1000 Hz)')
    c.add_argument('--stop', metavar='X', help='upper bound, > start (mesh frequency: default '
                                               '5000 Hz)')
    c.add_argument('--f-start', metavar='HZ', help='--start for mesh_frequency')
    c.add_argument('--f-stop', metavar='HZ', help='--stop for mesh_frequency')
    c.add_argument('--max-points', metavar='N', help=f'points per branch (default {d.max_points})')
    c.add_argument('--steps-per-period', metavar='N',
                   help=f'integration steps per mesh period (default {d.steps_per_mesh_period}; '
                        'never coarser than --dt at the lowest frequency)')
    c.add_argument('--period-multiple', metavar='N', help='continue period-N orbits (default 1)')
    c.add_argument('--settle-periods', metavar='N',
                   help='periods integrated from static equilibrium before the first Newton '
                        '(default 0)')
    c.add_argument('--log-parameter', metavar='{auto,yes,no}', default='auto',
                   help='continue in log(parameter) (auto: when both bounds are > 0)')
    c.add_argument('--no-branch-switching', action='store_true',
                   help='do not follow period-doubled branches from period doublings')
    o = ap.add_argument_group('output')
    o.add_argument('--out', metavar='FILE.csv', default=DEFAULT_OUT,
                   help=f'CSV to write (default ./{DEFAULT_OUT}); the JSON goes beside it')
    o.add_argument('--png', metavar='FILE.png', help='diagram (default: the CSV stem .png)')
    o.add_argument('--sweep-csv', metavar='FILE', help='a batch_sweep CSV to overlay')
    o.add_argument('--case', action='append', default=[], metavar='NAME:KEY=VAL,KEY=VAL',
                   help='an independent branch: the settings above plus these overrides (model '
                        'parameters, start, stop); repeatable, run in parallel, written to '
                        '<out-stem>_<NAME>.csv/.json/.png')
    o.add_argument('--jobs', metavar='N',
                   help='processes for --case branches (default: one per core)')
    add_cluster_arguments(o)
    o.add_argument('--rrd', metavar='FILE.rrd',
                   help='also write a Rerun recording of the branch (ODTE against the '
                        'parameter, stable and unstable parts, special points, the sweep); '
                        'with --case, <rrd-stem>_<NAME>.rrd')
    return ap


def _assignment(text: str, parameter: str) -> tuple[str, Any]:
    name = text.split('=', 1)[0].strip()
    if name == 'mesh_frequency' and parameter != 'mesh_frequency':
        return parse_assignment(text)        # the fixed speed of a continuation in another one
    return _model_assignment(text)


def _values(args, parameter: str) -> dict:
    values = model_values(args, lambda text: _assignment(text, parameter))
    if parameter in values:
        raise ParameterError(parameter, 'is the continuation parameter; give its range with '
                                        '--start/--stop, not a value')
    return values


def _settings(args) -> ContinuationSettings:
    par = args.parameter.strip()
    kw: dict[str, Any] = {'parameter': par}
    for generic, alias in (('start', 'f_start'), ('stop', 'f_stop')):
        raw, raw_f = getattr(args, generic), getattr(args, alias)
        if raw_f is not None and par != 'mesh_frequency':
            raise ParameterError(alias.replace('_', '-'), f'applies to mesh_frequency, not {par}')
        if raw is not None and raw_f is not None:
            raise ParameterError(generic, f'given twice, as --{generic} and '
                                          f'--{alias.replace("_", "-")}')
        raw = raw if raw is not None else raw_f
        if raw is not None:
            kw[generic] = _number(generic, raw, float)
        elif par != 'mesh_frequency':
            raise ParameterError(generic, f'required for --parameter {par}')
    for opt, key in (('max_points', 'max_points'), ('steps_per_period', 'steps_per_mesh_period'),
                     ('period_multiple', 'period_multiple'),
                     ('settle_periods', 'settle_periods')):
        raw = getattr(args, opt)
        if raw is not None:
            kw[key] = _number(opt, raw, int)
    log = args.log_parameter.strip().lower()
    if log not in ('auto', 'yes', 'no'):
        raise ParameterError('log-parameter', f'{args.log_parameter!r} is not auto, yes or no')
    kw['log_parameter'] = None if log == 'auto' else log == 'yes'
    kw['branch_switching'] = not args.no_branch_switching
    return ContinuationSettings(**kw)


def _writable(name: str, path: Path) -> None:
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise ParameterError(name, f'directory {str(parent)!r} does not exist')
    if path.is_dir():
        raise ParameterError(name, f'{str(path)!r} is a directory')
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ParameterError(name, f'{str(path)!r} is not writable')


def _paths(out: str, png: str | None, case: str | None = None) -> tuple[Path, Path, Path]:
    csv_path = Path(out)
    if csv_path.suffix.lower() != '.csv':
        raise ParameterError('out', f'{out!r} must end in .csv')
    png_path = Path(png) if png else csv_path.with_suffix('.png')
    if case is not None:
        csv_path = csv_path.with_name(f'{csv_path.stem}_{case}.csv')
        png_path = png_path.with_name(f'{png_path.stem}_{case}{png_path.suffix or ".png"}')
    json_path = csv_path.with_suffix('.json')
    for name, p in (('out', csv_path), ('out', json_path), ('png', png_path)):
        _writable(name, p)
    if png_path.resolve() in (csv_path.resolve(), json_path.resolve()):
        raise ParameterError('png', 'is the same file as the CSV or the JSON')
    return csv_path, json_path, png_path


#: continuation settings a --case may set, besides model parameters
CASE_KEYS = {'start': float, 'stop': float}


class _Branch:
    def __init__(self, name, values, settings, paths):
        self.name, self.values, self.settings = name, values, settings
        self.csv_path, self.json_path, self.png_path = paths


def _parse_case(text: str, parameter: str) -> tuple[str, dict, dict]:
    """Read ``NAME:KEY=VAL,...`` into (name, model overrides, continuation overrides)."""
    def assignment(item):
        k, v = _assignment(item, parameter)
        if k == parameter:
            raise ParameterError(k, 'is the continuation parameter; give its range with '
                                    'start=/stop=, not a value')
        return k, v
    return parse_case(text, CASE_KEYS, assignment)


def _plan(args, values: dict, settings: ContinuationSettings) -> list[_Branch]:
    if not args.case:
        prepare(values, settings)
        return [_Branch(None, values, settings, _paths(args.out, args.png))]
    out, seen = [], {}
    for text in args.case:
        name, cv, cs = _parse_case(text, settings.parameter)
        if name in seen:
            raise ParameterError('case', f'name {name!r} given twice')
        seen[name] = True
        v = {**values, **cv}
        st = replace(settings, **cs)
        prepare(v, st)
        out.append(_Branch(name, v, st, _paths(args.out, args.png, name)))
    return out


def _sweep_rows(path: str | None) -> list[dict] | None:
    if path is None:
        return None
    try:
        rows = read_csv(path)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ParameterError('sweep-csv', f'cannot read {path!r}: {exc}') from None
    if not rows or 'mesh_frequency_hz' not in rows[0] or 'odte_m' not in rows[0]:
        raise ParameterError('sweep-csv', f'{path!r} is not a batch_sweep CSV')
    return rows


def _report(b: _Branch, result, wall: float, err) -> None:
    who = f'{PROG}: {b.name}: ' if b.name else f'{PROG}: '
    kinds: dict[str, int] = {}
    for sp in result.special_points:
        kinds[sp['kind']] = kinds.get(sp['kind'], 0) + 1
    found = ', '.join(f'{k} {n}' for k, n in sorted(kinds.items())) or 'none'
    err.write(f'{who}wrote {len(result.rows)} orbits to {b.csv_path}, special points to '
              f'{b.json_path} and the diagram to {b.png_path} ({wall:.1f} s; special points: '
              f'{found}; stop: {result.stop_reason})\n')
    for br in result.branches[1:]:
        err.write(f'{who}branch {br["branch"]} (period {br["period_multiple"]}T, from '
                  f'{br["source"]}): {br["points"]} orbits; stop: {br["stop_reason"]}\n')


def _write(b: _Branch, result, sweep, sweep_csv, argv, wall: float) -> None:
    output.write_all(result, b.csv_path, b.json_path, b.png_path, sweep,
                     {'command': [PROG, *argv], 'case': b.name, 'overrides': b.values,
                      'sweep_csv': sweep_csv, 'wall_time_s': round(wall, 3)}
                     if b.name else
                     {'command': [PROG, *argv], 'overrides': b.values,
                      'sweep_csv': sweep_csv, 'wall_time_s': round(wall, 3)})


def _rrd_path(text: str | None, case: str | None = None) -> Path | None:
    """--rrd: a writable FILE.rrd (a case's beside it, named after it), or None."""
    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() != '.rrd':
        raise ParameterError('rrd', f'{text!r} must end in .rrd')
    if case is not None:
        path = path.with_name(f'{path.stem}_{case}.rrd')
    _writable('rrd', path)
    return path


def _write_rrd(b: _Branch, result, sweep, err) -> None:
    """Write the branch's Rerun recording, when --rrd asked for one (``b.rrd_path``)."""
    path = getattr(b, 'rrd_path', None)
    if path is None:
        return
    from ..viz.branch_rrd import write_rrd
    write_rrd(path, result.rows, result.special_points, result.column,
              b.settings.use_log, sweep)
    err.write(f'{PROG}: {b.name + ": " if b.name else ""}wrote the Rerun recording {path}\n')


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    err = sys.stderr
    args, code = parse_command_line(build_parser(), argv, err, PROG, usage=False)
    if args is None:
        return code
    try:
        settings = _settings(args)
        values = _values(args, settings.parameter)
        n_proc = None
        if args.jobs is not None:
            n_proc = _number('jobs', args.jobs, int)
            if n_proc < 1:
                raise ParameterError('jobs', f'{n_proc} must be >= 1')
        cluster = cluster_from_args(args, n_proc)
        branches = _plan(args, values, settings)
        sweep = _sweep_rows(args.sweep_csv)
        for b in branches:
            b.rrd_path = _rrd_path(args.rrd, b.name)
    except ParameterError as exc:
        err.write(f'{PROG}: error: {exc.name}: {exc.reason}\n')
        return 2
    if len(branches) > 1 or cluster is not None:
        return _run_tasks(branches, sweep, args.sweep_csv, argv, err, cluster, n_proc)
    b = branches[0]
    t0 = time.monotonic()
    try:
        result = continue_branch(b.values, b.settings)
    except KeyboardInterrupt:
        err.write(f'\n{PROG}: interrupted; nothing written\n')
        return 130
    wall = time.monotonic() - t0
    _write(b, result, sweep, args.sweep_csv, argv, wall)
    _write_rrd(b, result, sweep, err)
    _report(b, result, wall, err)
    return 1 if result.fault else 0


def _run_tasks(branches, sweep, sweep_csv, argv, err, cluster, n_proc) -> int:
    """Every branch as one task; each written as it arrives. The exit status."""
    t0 = time.monotonic()
    faults, failed = [], []

    def on_done(i: int, result) -> None:
        b = branches[i]
        if isinstance(result, TaskError):
            failed.append(b.name)
            err.write(f'{PROG}: {b.name or "branch"}: failed where it ran: {result.kind}: '
                      f'{result.reason}\n')
            return
        wall = time.monotonic() - t0
        _write(b, result, sweep, sweep_csv, argv, wall)
        _write_rrd(b, result, sweep, err)
        _report(b, result, wall, err)
        if result.fault:
            faults.append(b.name)

    try:
        run_tasks(run_branch, [(b.values, b.settings) for b in branches], cluster=cluster,
                  jobs=n_proc, weights=[b.settings.max_points for b in branches],
                  on_done=on_done, log=lambda msg: err.write(f'{PROG}: {msg}\n'),
                  progress_stream=err, label=PROG)
    except Interrupted as exc:
        n = sum(r is not None for r in exc.results)
        err.write(f'\n{PROG}: interrupted; {n} of {len(branches)} branches had finished and are '
                  'written\n')
        return 130
    except ClusterLost as exc:
        err.write(f'{PROG}: error: cluster: {exc}\n')
        return EXIT_CLUSTER_LOST
    if failed:
        return EXIT_TASK_FAILED
    return 1 if faults else 0


if __name__ == '__main__':
    sys.exit(main())
