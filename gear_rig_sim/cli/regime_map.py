r"""
``regime_map``: a 2-D map over mesh frequency and one model parameter.

One up/down sweep per parameter value, one task each, on the local pool or on Dask.

    regime_map --parameter clutch_stiffness --log-range 1e3:1e8:24 --clutch-config CB \\
        --excitation driver --out kc_map.csv --cluster local:2
    regime_map --parameter backlash --values 1e-4,2e-4,4e-4 --f-start 2000 --f-stop 3000 \\
        --ratio 1.03 --out b_map.csv

The grid options are batch_sweep's (sweeps are always up and down, with the response analysis).
Writes, beside ``--out`` (the tidy map, one row per value and frequency, columns of
``study.regime.MAP_COLUMNS``): ``<stem>_<NN>.csv`` the sweep of value NN (batch_sweep's columns
with the analysis), each as soon as it arrives; ``<stem>.json`` the inputs, each value's summary
(jumps, multi-valued bands, peaks, classes) and status; ``<stem>.png`` the heat maps (ODTE up,
down, the multi-valued band, contact regime, clutch disengagement, response class).

Exit codes: 0 done; 1 a sweep hit a numerical fault (its points after the fault are blank in
the map); 2 bad input or an unwritable output (nothing written); 3 a value's sweep raised where
it ran (named on stderr; the map is written without it); 4 the Dask cluster was lost or not
reachable (one line; the sweeps that finished and a map of them are written); 130 interrupted
(the same).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

from ..common.files import atomic_write, atomic_write_text, check_writable, os_error_text
from ..model.params import ParameterError
from ..response.point import AnalysisSettings, class_counts
from ..scale.backend import (EXIT_CLUSTER_LOST, EXIT_TASK_FAILED, ClusterLost, Interrupted,
                             TaskError, run_tasks)
from ..scale.options import EXIT_TEXT, add_cluster_arguments, cluster_from_args
from ..study import regime
from ..sweep.grid import frequency_grid
from ..sweep.results import columns, summary_text, write_csv
from ..sweep.runner import run_case
from ..sweep.summary import summarize
from .batch_sweep import (_jobs_count, _number, _Parser, _settings, add_model_arguments,
                          add_sweep_arguments, parse_command_line)

PROG = 'regime_map'
DEFAULT_OUT = 'regime_map.csv'


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
                 description='A regime map: one up/down sweep per value of one model parameter, '
                             'as heat maps over mesh frequency and that parameter.',
                 epilog='exit status: 0 ok, 1 numerical fault, 2 bad input or an unwritable '
                        'output, ' + EXIT_TEXT + ', 130 interrupted (the finished sweeps and a '
                        'map of them are written)')
    p = ap.add_argument_group('the map\'s parameter')
    p.add_argument('--parameter', metavar='{' + ','.join(regime.PARAMETERS) + '}', required=True,
                   help='the model parameter along the map\'s second axis')
    p.add_argument('--values', metavar='V1,V2,...', help='its values')
    p.add_argument('--log-range', metavar='LO:HI:N', help='N log-spaced values from LO to HI')
    add_model_arguments(ap)
    add_sweep_arguments(ap)
    o = ap.add_argument_group('output and running')
    o.add_argument('--out', metavar='FILE.csv', default=DEFAULT_OUT,
                   help=f'the tidy map (default ./{DEFAULT_OUT}); the sweeps, JSON and PNG go '
                        'beside it')
    o.add_argument('--poincare-periods', metavar='N',
                   help=f'forcing periods of the Poincare section per point (default '
                        f'{AnalysisSettings().poincare_periods})')
    o.add_argument('--jobs', metavar='N', help='processes (default: one per core)')
    add_cluster_arguments(o)
    return ap


def _paths(out: str, n: int) -> tuple[Path, Path, Path, list[Path]]:
    csv_path = Path(out)
    if csv_path.suffix.lower() != '.csv':
        raise ParameterError('out', f'{out!r} must end in .csv')
    parent = csv_path.parent if str(csv_path.parent) else Path('.')
    if not parent.is_dir():
        raise ParameterError('out', f'directory {str(parent)!r} does not exist')
    try:
        check_writable(parent)
    except OSError as exc:
        raise ParameterError('out', f'cannot write in {str(parent)!r}: {os_error_text(exc)}') \
            from None
    width = max(2, len(str(n - 1)))
    sweeps = [csv_path.with_name(f'{csv_path.stem}_{j:0{width}d}.csv') for j in range(n)]
    return csv_path, csv_path.with_suffix('.json'), csv_path.with_suffix('.png'), sweeps


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    err = sys.stderr
    args, code = parse_command_line(build_parser(), argv, err, PROG)
    if args is None:
        return code
    try:
        parameter = regime.check_parameter(args.parameter)
        values = regime.parse_values(parameter, args.values, args.log_range)
        base, sweep = _settings(args)
        analysis = AnalysisSettings()
        if args.poincare_periods is not None:
            n = _number('poincare_periods', args.poincare_periods, int)
            if not 2 <= n <= 100_000:
                raise ParameterError('poincare_periods', f'{n} must be in [2, 100000]')
            analysis = AnalysisSettings(poincare_periods=n)
        specs = regime.specs(parameter, values, base, sweep, analysis)
        n_proc = _jobs_count(args.jobs)
        cluster = cluster_from_args(args, n_proc)
        map_csv, map_json, map_png, sweep_csvs = _paths(args.out, len(values))
    except ParameterError as exc:
        err.write(f'{PROG}: error: {exc.name}: {exc.reason}\n')
        return 2

    s0 = specs[0]
    grid = [float(f) for f in frequency_grid(s0.f_start, s0.f_stop, s0.ratio, s0.max_points)]
    points = len(s0.plan())
    results: list = [None] * len(specs)
    status: list[dict] = [{'status': 'not run'} for _ in specs]
    t0 = time.monotonic()

    def on_done(j: int, out) -> None:
        if isinstance(out, TaskError):
            status[j] = {'status': 'failed', 'reason': f'{out.kind}: {out.reason}'}
            err.write(f'{PROG}: {specs[j].label}: failed where it ran: {out.kind}: '
                      f'{out.reason}\n')
            return
        rows = out[0]
        atomic_write(sweep_csvs[j], lambda p: write_csv(rows, p, columns(True)))
        results[j] = rows
        s = summarize(rows)
        status[j] = {'status': 'fault' if s['faults'] else 'ok',
                     'reason': s['faults'][0] if s['faults'] else '', 'csv': str(sweep_csvs[j]),
                     'jumps': s['jumps'], 'multivalued_bands_hz': s['multivalued_bands_hz'],
                     'peaks': s['peaks'], 'classes': class_counts(rows),
                     'arrived_after_s': round(time.monotonic() - t0, 3)}

    outcome, code = 'done', 0
    try:
        run_tasks(run_case, specs, cluster=cluster, jobs=n_proc, weights=[points] * len(specs),
                  on_done=on_done, log=lambda msg: err.write(f'{PROG}: {msg}\n'),
                  progress_stream=err, label=PROG)
    except Interrupted:
        outcome, code = 'interrupted', 130
        err.write(f'\n{PROG}: interrupted; writing the map of the sweeps that finished\n')
    except ClusterLost as exc:
        outcome, code = 'cluster lost', EXIT_CLUSTER_LOST
        err.write(f'{PROG}: error: cluster: {exc}\n')
    except OSError as exc:
        err.write(f'{PROG}: error: out: cannot write a sweep CSV beside {map_csv}: '
                  f'{os_error_text(exc)}\n')
        return 2
    wall = time.monotonic() - t0

    rows = regime.map_rows(values, grid, results)
    try:
        atomic_write(map_csv, lambda p: regime.write_map_csv(rows, p))
        atomic_write(map_png, lambda p: regime.plot_map(
            rows, values, grid, parameter, p,
            f'{parameter} x mesh frequency: {base.get("clutch_config", "NC")}, excitation '
            f'{base.get("excitation", "none")}; {len(values)} sweeps of {points} points'))
        doc = {'outcome': outcome, 'parameter': parameter, 'values': values,
               'grid_hz': grid, 'band_tolerance': regime.BAND_TOLERANCE,
               'contact_codes': dict(enumerate(regime.CONTACT_LABELS)),
               'response_classes': regime.class_order(rows),
               'map_csv': str(map_csv), 'png': str(map_png),
               'sweeps': [{'index': j, 'value': v, **st} for j, (v, st)
                          in enumerate(zip(values, status))],
               'inputs': {'command': [PROG, *argv], 'overrides': base,
                          'sweep': {'f_start': s0.f_start, 'f_stop': s0.f_stop,
                                    'ratio': s0.ratio, 'direction': 'updown',
                                    'settle_steps': s0.settle_steps,
                                    'average_steps': s0.average_steps, 'points': points},
                          'analysis': analysis.as_dict(),
                          'cluster': cluster.describe() if cluster else None},
               'wall_time_s': round(wall, 3)}
        atomic_write_text(map_json, summary_text(doc))
    except OSError as exc:
        err.write(f'{PROG}: error: out: cannot write {map_csv} or its companions: '
                  f'{os_error_text(exc)}\n')
        return 2
    done = sum(r is not None for r in results)
    err.write(f'{PROG}: wrote the map of {done}/{len(values)} sweeps ({len(grid)} frequencies '
              f'each) to {map_csv}, {map_png} and {map_json} ({wall:.1f} s)\n')
    if code:
        return code
    if any(st['status'] == 'failed' for st in status):
        return EXIT_TASK_FAILED
    return 1 if any(st['status'] == 'fault' for st in status) else 0


if __name__ == '__main__':
    sys.exit(main())
