"""
Sweep wall time: the paper's full up/down sweep on one core, and run_many on two cores.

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
import resource
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gear_rig_sim.sweep.grid import sweep_plan  # noqa: E402
from gear_rig_sim.scale.backend import run_tasks  # noqa: E402
from gear_rig_sim.sweep.runner import SweepSpec, run_case, run_sweep  # noqa: E402


def run_many(specs, jobs):
    """Return the sweeps' rows from the local process pool, as batch_sweep --case runs them."""
    return [rows for rows, _side in run_tasks(run_case, list(specs), jobs=jobs)]


TARGET_S = 15.0


def full(values: dict) -> SweepSpec:
    return SweepSpec(dict(values), 1000.0, 5000.0, 1.01, 'updown', 100_000, 10_000)


def steps(spec: SweepSpec) -> int:
    n = len(sweep_plan(spec.f_start, spec.f_stop, spec.ratio, spec.direction))
    return n * (spec.settle_steps + spec.average_steps)


def load() -> str:
    return ', '.join(f'{x:.2f}' for x in os.getloadavg())


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the run_many workers), s."""
    t = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        t += r.ru_utime + r.ru_stime
    return t


def timed(fn):
    """(wall s, CPU s, result). CPU well below wall on one core means another process had it."""
    c0, t0 = cpu_seconds(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, cpu_seconds() - c0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--skip-parallel', action='store_true', help='only the one-core sweep')
    args = ap.parse_args(argv)

    print('Physics core: sweep wall time (1000..5000 Hz, ratio 1.01, up+down, '
          'settle 1e5 + average 1e4 steps, dt 1e-5 s)')
    print(f'machine: {os.cpu_count()} cores, load average {load()} at start')
    run_sweep(SweepSpec({}, 2000, 2000, 1.01, 'up', 10, 10))       # load the compiled kernel

    nc = full({})
    wall, cpu, rows = timed(lambda: run_sweep(nc))
    assert all(r['status'] == 'ok' for r in rows)
    n = steps(nc)
    print()
    print(f'{"run":<44} {"points":>6} {"steps":>9} {"wall s":>7} {"CPU s":>6} {"steps/s":>9}')

    def line(name, points, nsteps, w, c):
        rate = f'{nsteps / w:>9.3g}' if nsteps > 1000 else ''
        print(f'{name:<44} {points:>6d} {nsteps:>9.3g} {w:>7.2f} {c:>6.1f} {rate}')
    line('full sweep, NC, no excitation, 1 core', len(rows), n, wall, cpu)
    verdict = 'met' if wall <= TARGET_S else 'MISSED'

    if not args.skip_parallel:
        specs = [full(dict(clutch_config='NC', excitation='driver')),
                 full(dict(clutch_config='CB', excitation='driver'))]
        n2 = sum(steps(s) for s in specs)
        serial_wall, serial_cpu, serial = timed(lambda: [run_sweep(s) for s in specs])
        load_before = load()
        par_wall, par_cpu, parallel = timed(lambda: run_many(specs, jobs=2))
        same = all(a == b for a, b in zip(serial, parallel))
        tiny = [SweepSpec(dict(s.values), 2000, 2000, 1.01, 'up', 10, 10) for s in specs]
        start_wall, start_cpu, _ = timed(lambda: run_many(tiny, jobs=2))
        pts = sum(len(r) for r in serial)
        line('2 sweeps (NC, CB; driver exc.), serial', pts, n2, serial_wall, serial_cpu)
        line('2 sweeps, run_many on 2 processes', pts, n2, par_wall, par_cpu)
        line('run_many of 2 one-point sweeps (start-up)', 2, 40, start_wall, start_cpu)
        print(f'\nrun_many speed-up {serial_wall / par_wall:.2f}x on 2 cores '
              f'({par_cpu / par_wall:.2f} cores busy during it; the serial run had '
              f'{serial_cpu / serial_wall:.2f} of its core)')
        print(f'load average before run_many {load_before} (other users of the machine count '
              f'too); parallel rows identical to serial: {same}')
    print(f'target: full sweep on one core <= {TARGET_S:g} s: {wall:.1f} s, {verdict}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
