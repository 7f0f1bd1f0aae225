"""``continuation``: branches of periodic orbits of the gear rig, with their stability.

    continuation --out nc.csv --sweep-csv batch_sweep.csv
    continuation --parameter clutch_stiffness --start 5e3 --stop 5e5 --clutch-config CB \\
        --set mesh_frequency=2500 --out cb_kc.csv

Writes a CSV (one row per orbit), a JSON of special points beside it (same stem) and a PNG
diagram (``--png``, default the CSV stem). ``docs/orbits.md`` describes method and columns.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from .batch_sweep import UsageError, _model_assignment, _number, _Parser
from ..model.params import MODEL_PARAMETERS, ParameterError, parse_assignment
from ..sweep.results import read_csv
from ..orbits import output
from ..orbits.continuation import ContinuationSettings, continue_branch, prepare
from ..orbits.flow import NOT_CONTINUABLE

PROG = 'continuation'
DEFAULT_OUT = 'continuation.csv'

EXIT_TEXT = ('exit status: 0 done (also when the branch stopped early: the reason is in the '
             'JSON\'s stop_reason and on stderr); 1 a numerical fault of the kernel (the rows '
             'so far are written); 2 bad input (nothing is written)')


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
    m.add_argument('--clutch-config', metavar='{NC,CI,CO,CB}', help='one-way clutches (default NC)')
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
    return ap


def _assignment(text: str, parameter: str) -> tuple[str, Any]:
    name = text.split('=', 1)[0].strip()
    if name == 'mesh_frequency' and parameter != 'mesh_frequency':
        return parse_assignment(text)        # the fixed speed of a continuation in another one
    return _model_assignment(text)


def _values(args, parameter: str) -> dict:
    values: dict[str, Any] = {}
    for text in args.set:
        k, v = _assignment(text, parameter)
        values[k] = v
    for opt, name in (('clutch_config', 'clutch_config'), ('excitation', 'excitation'),
                      ('amplitude', 'excitation_amplitude'), ('dt', 'dt')):
        raw = getattr(args, opt)
        if raw is None:
            continue
        k, v = _model_assignment(f'{name}={raw}')
        if k in values and values[k] != v:
            raise ParameterError(k, f'given twice, as --{opt.replace("_", "-")} and --set')
        values[k] = v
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


def _paths(args) -> tuple[Path, Path, Path]:
    csv_path = Path(args.out)
    if csv_path.suffix.lower() != '.csv':
        raise ParameterError('out', f'{args.out!r} must end in .csv')
    json_path = csv_path.with_suffix('.json')
    png_path = Path(args.png) if args.png else csv_path.with_suffix('.png')
    for name, p in (('out', csv_path), ('out', json_path), ('png', png_path)):
        _writable(name, p)
    if png_path.resolve() in (csv_path.resolve(), json_path.resolve()):
        raise ParameterError('png', 'is the same file as the CSV or the JSON')
    return csv_path, json_path, png_path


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


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    err = sys.stderr
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        err.write(f'{PROG}: error: {exc}\n')
        return 2
    except SystemExit as exc:        # --help
        return int(exc.code or 0)
    try:
        settings = _settings(args)
        values = _values(args, settings.parameter)
        prepare(values, settings)
        paths = _paths(args)
        sweep = _sweep_rows(args.sweep_csv)
    except ParameterError as exc:
        err.write(f'{PROG}: error: {exc.name}: {exc.reason}\n')
        return 2
    t0 = time.monotonic()
    try:
        result = continue_branch(values, settings)
    except KeyboardInterrupt:
        err.write(f'\n{PROG}: interrupted; nothing written\n')
        return 130
    wall = time.monotonic() - t0
    csv_path, json_path, png_path = paths
    output.write_all(result, csv_path, json_path, png_path, sweep,
                     {'command': [PROG, *argv], 'overrides': values,
                      'sweep_csv': args.sweep_csv, 'wall_time_s': round(wall, 3)})
    kinds: dict[str, int] = {}
    for sp in result.special_points:
        kinds[sp['kind']] = kinds.get(sp['kind'], 0) + 1
    found = ', '.join(f'{k} {n}' for k, n in sorted(kinds.items())) or 'none'
    err.write(f'{PROG}: wrote {len(result.rows)} orbits to {csv_path}, special points to '
              f'{json_path} and the diagram to {png_path} ({wall:.1f} s; special points: '
              f'{found}; stop: {result.stop_reason})\n')
    for b in result.branches[1:]:
        err.write(f'{PROG}: branch {b["branch"]} (period {b["period_multiple"]}T, from '
                  f'{b["source"]}): {b["points"]} orbits; stop: {b["stop_reason"]}\n')
    return 1 if result.fault else 0


if __name__ == '__main__':
    sys.exit(main())
