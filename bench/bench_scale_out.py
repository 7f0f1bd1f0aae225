"""
Scale-out: the Dask backend against the local process pool, on this machine's cores.

1. Task overhead: a batch of short sweeps through ``run_tasks`` on the process pool (2
   processes, spawned by the call, as ``batch_sweep --jobs 2`` does) and on a running
   ``LocalCluster`` of 2 workers (1 thread each), side by side. Target: Dask at most 5 % more
   wall time than the pool. Also the scheduler's own cost per task (trivial tasks).
2. Scaling: the same batch on 1 and on 2 Dask workers, alternating, best of the repeats.
   Target: at least 1.8x.
3. Warm-up: per-task time of the first and the later tasks on each worker, with the warm-up
   plugin and without it (fresh clusters).
4. The regime map of docs/scale-out.md (24 clutch stiffnesses x 1000-5000 Hz at ratio 1.01, CB,
   driver excitation, with analysis): per-task cost measured on two of its values at ratio 1.03
   (the same frequency range, a third of the points), scaled to 324 points, and extrapolated to
   64 workers.

Run: python bench/bench_scale_out.py [--repeats N] [--skip-map]
(or: make bench BENCH_ARGS=scale_out)
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ['PYTHONPATH'] = str(REPO) + (os.pathsep + os.environ['PYTHONPATH']
                                        if os.environ.get('PYTHONPATH') else '')

from benchlib import machine  # noqa: E402
from gear_rig_sim.response.point import AnalysisSettings  # noqa: E402
from gear_rig_sim.scale.backend import Cluster, run_tasks  # noqa: E402
from gear_rig_sim.sweep.runner import SweepSpec, run_case  # noqa: E402

OVERHEAD_TARGET = 0.05
SCALING_TARGET = 1.8


def short_sweeps(n: int, settle: int = 600_000) -> list[SweepSpec]:
    """N sweeps of 4 points (2400 and 2520 Hz up and down), ``settle`` + 1000 steps a point."""
    cfgs = ('NC', 'CB', 'CI', 'CO')
    return [SweepSpec({'clutch_config': cfgs[i % 4], 'excitation': 'driver'}, 2400.0, 2600.0,
                      1.05, 'updown', settle, 1000, label=f's{i}') for i in range(n)]


def load() -> str:
    return ', '.join(f'{x:.2f}' for x in os.getloadavg())


def noop(x):
    return x


class Running:
    """
    A LocalCluster kept running across calls, as a long-lived cluster would be.

    Run_tasks connects to its scheduler address like ``--cluster tcp://...``.
    """

    def __init__(self, n: int):
        from distributed import Client, LocalCluster
        self.lc = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address='127.0.0.1:0',
                               silence_logs=logging.ERROR)
        self.cluster = Cluster(address=self.lc.scheduler_address)
        Client(self.lc).close()

    def run(self, fn, items, **kw):
        t0 = time.perf_counter()
        out = run_tasks(fn, items, cluster=self.cluster, **kw)
        return time.perf_counter() - t0, out

    def close(self):
        self.lc.close()


def timed_pool(items, jobs=2):
    t0 = time.perf_counter()
    out = run_tasks(run_case, items, jobs=jobs)
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--repeats', type=int, default=2)
    ap.add_argument('--tasks', type=int, default=16, help='short sweeps in the overhead batch')
    ap.add_argument('--skip-map', action='store_true', help='leave out part 4')
    args = ap.parse_args(argv)
    print(f'machine: {machine()}')
    batch = short_sweeps(args.tasks)

    # --- 1 and 2: overhead and scaling, the clusters started (and warmed) once ---
    t0 = time.perf_counter()
    two = Running(2)
    one = Running(1)
    start_s = time.perf_counter() - t0
    two.run(noop, [0, 1])                      # registers the warm-up plugin on both clusters
    one.run(noop, [0])
    print(f'\nstarting a 2-worker and a 1-worker LocalCluster and warming them up: '
          f'{start_s + 0:.1f} s (load {load()})')
    pool_t, dask_t, t1, t2 = [], [], [], []
    ref = None
    for r in range(args.repeats):
        pt, pres = timed_pool(batch)
        dt, dres = two.run(run_case, batch)
        ref = ref or pres
        assert all(a[0] == b[0] for a, b in zip(pres, dres)), 'dask and pool rows differ'
        pool_t.append(pt)
        dask_t.append(dt)
        a, _ = one.run(run_case, batch[:8])
        b, _ = two.run(run_case, batch[:8])
        t1.append(a)
        t2.append(b)
        print(f'repeat {r + 1}: pool {pt:.2f} s, dask(2) {dt:.2f} s; 8 tasks on 1 worker '
              f'{a:.2f} s, on 2 workers {b:.2f} s (load {load()})')
    trivial = 200
    tt, _ = two.run(noop, list(range(trivial)))
    one.close()
    two.close()

    bp, bd = min(pool_t), min(dask_t)
    over = bd / bp - 1
    speed = min(t1) / min(t2)
    work = len(batch) * len(batch[0].plan()) * (batch[0].settle_steps + batch[0].average_steps)
    print(f'\n1. task overhead: {len(batch)} sweeps ({work:.3g} steps): pool (2 processes, '
          f'spawned per call) best {bp:.2f} s, Dask on a running 2-worker cluster best '
          f'{bd:.2f} s: {over * 100:+.1f} % -> target <= +{OVERHEAD_TARGET * 100:.0f} %: '
          f'{"met" if over <= OVERHEAD_TARGET else "NOT met"}')
    print(f'   scheduler round trip of trivial tasks: {tt / trivial * 1e3:.1f} ms a task '
          f'({trivial} tasks in {tt:.2f} s)')
    print(f'2. scaling: 8 sweeps on 1 worker best {min(t1):.2f} s, on 2 workers best '
          f'{min(t2):.2f} s: {speed:.2f}x -> target >= {SCALING_TARGET}x: '
          f'{"met" if speed >= SCALING_TARGET else "NOT met"} (load {load()})')

    # --- 3: first task on a worker, with and without the warm-up plugin ---
    print('\n3. per-task time on each worker (a fresh LocalCluster(2) each, 8 short sweeps):')
    small = short_sweeps(8, settle=200_000)
    for warm in (False, True):
        fresh = Running(2)
        stats: list = []
        t0 = time.perf_counter()
        run_tasks(run_case, small, cluster=fresh.cluster, warm_up=warm, stats=stats)
        wall = time.perf_counter() - t0
        from distributed import Client
        with Client(fresh.lc) as c:
            warm_s = [v for v in c.run(lambda dask_worker: getattr(
                dask_worker, 'gear_rig_sim_warm_up_s', None)).values() if v is not None]
        fresh.close()
        first = [s.seconds for s in stats if s.order == 1]
        later = [s.seconds for s in stats if s.order > 1]
        print(f'   warm-up plugin {"on " if warm else "off"}: first task on a worker '
              f'{statistics.mean(first):.3f} s (mean of {len(first)}), later tasks '
              f'{statistics.median(later):.3f} s (median of {len(later)}); call {wall:.1f} s'
              + (f'; the plugin took {", ".join(f"{w:.2f}" for w in warm_s)} s per worker, '
                 'before its first task' if warm_s else '') + f' (load {load()})')

    if args.skip_map:
        return 0
    # --- 4: the docs' regime map, extrapolated ---
    vals = {'clutch_config': 'CB', 'excitation': 'driver'}
    probe = [SweepSpec({**vals, 'clutch_stiffness': k}, 1000.0, 5000.0, 1.03, 'updown',
                       100_000, 10_000, analysis=AnalysisSettings()) for k in (1e3, 1e8)]
    stats = []
    t0 = time.perf_counter()
    run_tasks(run_case, probe, cluster=Cluster(local_workers=2), stats=stats)
    wall = time.perf_counter() - t0
    pts = len(probe[0].plan())
    per_point = statistics.mean(s.seconds for s in stats) / pts
    full_pts = len(SweepSpec(f_start=1000.0, f_stop=5000.0, ratio=1.01).plan())
    task = per_point * full_pts
    per_task_overhead = tt / trivial
    n_tasks = 24
    for workers in (2, 64):
        rounds = math.ceil(n_tasks / workers)
        est = rounds * task + n_tasks * per_task_overhead
        print(f'4. regime map 24 x {full_pts} points on {workers} workers: {rounds} round(s) of '
              f'{task:.1f} s + {n_tasks} x {per_task_overhead * 1e3:.1f} ms scheduling '
              f'= ~{est:.0f} s (+ cluster start-up)')
    print(f'   from 2 probe sweeps of {pts} points (Kc 1e3 and 1e8, ratio 1.03, with analysis): '
          f'{", ".join(f"{s.seconds:.1f} s" for s in stats)} on 2 workers ({wall:.1f} s wall, '
          f'load {load()}), {per_point * 1e3:.1f} ms a point')
    return 0


if __name__ == '__main__':
    sys.exit(main())
