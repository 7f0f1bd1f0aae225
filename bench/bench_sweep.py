"""Sweep wall time: the paper's full up/down sweep on one core, and run_many on two cores.

1. The full sweep of section 3: 1000..5000 Hz at ratio 1.01, up then down (324 points), 1e5
   settle + 1e4 average steps a point at dt 1e-5 s (3.56e7 steps), NC without excitation
   (Fig. 3), on one core. Target: <= 15 s.
2. Two independent full sweeps (NC and CB, both with driver excitation: Fig. 7), serially and
   with run_many on two processes; the speed-up includes starting the two spawned workers.

Run: python bench/bench_sweep.py   (or: make bench BENCH_ARGS=sweep)
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gear_rig_sim.model.sweep import SweepSpec, run_many, run_sweep, sweep_plan  # noqa: E402

TARGET_S = 15.0


def full(values: dict) -> SweepSpec:
    return SweepSpec(dict(values), 1000.0, 5000.0, 1.01, 'updown', 100_000, 10_000)


def steps(spec: SweepSpec) -> int:
    n = len(sweep_plan(spec.f_start, spec.f_stop, spec.ratio, spec.direction))
    return n * (spec.settle_steps + spec.average_steps)


def load() -> str:
    return ', '.join(f'{x:.2f}' for x in os.getloadavg())


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--skip-parallel', action='store_true', help='only the one-core sweep')
    args = ap.parse_args(argv)

    print('Physics core: sweep wall time (1000..5000 Hz, ratio 1.01, up+down, '
          'settle 1e5 + average 1e4 steps, dt 1e-5 s)')
    print(f'machine: {os.cpu_count()} cores, load average {load()} at start')
    run_sweep(SweepSpec({}, 2000, 2000, 1.01, 'up', 10, 10))       # load the compiled kernel

    nc = full({})
    wall, rows = timed(lambda: run_sweep(nc))
    assert all(r['status'] == 'ok' for r in rows)
    n = steps(nc)
    print()
    print(f'{"run":<44} {"points":>6} {"steps":>9} {"wall s":>7} {"steps/s":>9}')
    print(f'{"full sweep, NC, no excitation, 1 core":<44} {len(rows):>6d} {n:>9.3g} '
          f'{wall:>7.2f} {n / wall:>9.3g}')
    verdict = 'met' if wall <= TARGET_S else 'MISSED'

    if not args.skip_parallel:
        specs = [full(dict(clutch_config='NC', excitation='driver')),
                 full(dict(clutch_config='CB', excitation='driver'))]
        n2 = sum(steps(s) for s in specs)
        serial_wall, serial = timed(lambda: [run_sweep(s) for s in specs])
        load_before = load()
        par_wall, parallel = timed(lambda: run_many(specs, jobs=2))
        same = all(a == b for a, b in zip(serial, parallel))
        tiny = [SweepSpec(dict(s.values), 2000, 2000, 1.01, 'up', 10, 10) for s in specs]
        start_wall, _ = timed(lambda: run_many(tiny, jobs=2))
        print(f'{"2 sweeps (NC, CB; driver exc.), serial":<44} {648:>6d} {n2:>9.3g} '
              f'{serial_wall:>7.2f} {n2 / serial_wall:>9.3g}')
        print(f'{"2 sweeps, run_many on 2 processes":<44} {648:>6d} {n2:>9.3g} '
              f'{par_wall:>7.2f} {n2 / par_wall:>9.3g}')
        print(f'{"run_many of 2 one-point sweeps (start-up)":<44} {2:>6d} {40:>9d} '
              f'{start_wall:>7.2f}')
        print(f'\nrun_many speed-up {serial_wall / par_wall:.2f}x on 2 cores (load average '
              f'{load_before} before it); parallel rows identical to serial: {same}')
    print(f'target: full sweep on one core <= {TARGET_S:g} s: {wall:.1f} s, {verdict}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
