"""
Continuation wall time on one core: NC through both folds, and a driver-excited branch.

NC 1000-5000 Hz through both folds, stability at every point, beside the 324-point up/down
run_sweep at default windows; and a driver-excited branch (period 50 mesh periods, multiple
shooting over its 50 mesh periods). Numba compile is excluded by a short warm-up continuation
first (the kernel is cached on disk anyway).
"""
from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.benchlib import machine  # noqa: E402
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep  # noqa: E402
from gear_rig_sim.orbits import ContinuationSettings, continue_branch  # noqa: E402


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def main() -> int:
    print(machine())
    continue_branch({}, ContinuationSettings(start=2000.0, stop=2050.0))        # warm-up
    continue_branch({'excitation': 'driver'}, ContinuationSettings(start=2000.0, stop=2010.0,
                                                                   max_points=3))
    nc, w1, c1 = timed(lambda: continue_branch({}, ContinuationSettings()))
    sw, w2, c2 = timed(lambda: run_sweep(SweepSpec()))
    ex, w3, c3 = timed(lambda: continue_branch({'excitation': 'driver'}, ContinuationSettings()))
    print('| run | points | wall | CPU | target |')
    print('|---|---|---|---|---|')
    folds = sum(s['kind'] == 'fold' for s in nc.special_points)
    print(f'| NC continuation 1000-5000 Hz ({folds} folds) | {len(nc.rows)} | {w1:.2f} s | '
          f'{c1:.2f} s | <= 5 s |')
    print(f'| run_sweep up/down, default windows | {len(sw)} | {w2:.2f} s | {c2:.2f} s | - |')
    folds = sum(s['kind'] == 'fold' for s in ex.special_points)
    print(f'| NC + driver excitation (T = 50/fm) ({folds} folds) | {len(ex.rows)} | {w3:.2f} s '
          f'| {c3:.2f} s | <= 60 s |')
    print(f'stop reasons: {nc.stop_reason}; {ex.stop_reason}')
    f = [r['mesh_frequency_hz'] for r in ex.rows]
    print(f'excited branch: {min(f):.1f}-{max(f):.1f} Hz, '
          f'{ex.branches[0].get("shooting_segments")} shooting pieces, folds at '
          + ', '.join(f'{s["mesh_frequency_hz"]:.2f}' for s in ex.special_points
                      if s['kind'] == 'fold') + ' Hz')
    return 0 if w1 <= 5 and w3 <= 60 else 1


if __name__ == '__main__':
    sys.exit(main())
