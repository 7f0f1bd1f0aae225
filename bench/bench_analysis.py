"""
Cost of the response analysis: the paper's full NC sweep with and without it, in one run.

1. The full sweep of section 3 (1000..5000 Hz at ratio 1.01, up then down: 324 points of 1e5
   settle + 1e4 average steps at dt 1e-5 s, NC without excitation) through ``run_sweep``, then
   through ``run_sweep`` with ``SweepSpec.analysis`` set to the default AnalysisSettings.
   Target: with/without <= 1.3.
2. The analysis alone, per point, split into the order spectrum and the Poincare window, on
   states saved from a short sweep, for several ``poincare_periods``; and with driver
   excitation (T = 50 mesh periods), where ``max_section_steps`` caps the window.

Run: python bench/bench_analysis.py [--quick] [--repeat N] [--out DIR]
(--quick: 1000..5000 Hz at ratio 1.05, 66 points; --out writes the side file and the three
figures of the full run there)
"""
from __future__ import annotations

import argparse
import os
from dataclasses import replace
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gear_rig_sim.model.gear_pair import GearPair  # noqa: E402
from gear_rig_sim.model.rig import Rig  # noqa: E402
from gear_rig_sim.sweep.grid import sweep_plan  # noqa: E402
from gear_rig_sim.sweep.results import CSV_COLUMNS  # noqa: E402
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep  # noqa: E402
from gear_rig_sim.response.point import AnalysisSettings, analyse_point  # noqa: E402
from gear_rig_sim.response.poincare import poincare_section  # noqa: E402
from gear_rig_sim.response.spectra import order_spectrum  # noqa: E402

TARGET_RATIO = 1.3


def load() -> str:
    return ', '.join(f'{x:.2f}' for x in os.getloadavg())


def timed(fn):
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def saved_points(values, fm_list, settle=100_000, average=10_000):
    """(model, [(y, clock, window)]) at each fm, from one continuing run as a sweep does it."""
    model = GearPair.from_values(values)
    rig = Rig(model, fm_list[0])
    out = []
    for f in fm_list:
        rig.set_mesh_frequency(f)
        rig.run(settle)
        w = np.empty(average)
        rig.measure(average, dte_out=w)
        out.append((rig.y.copy(), rig.clock.copy(), w))
    return model, out


def per_point_ms(fn, points, repeat=3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for p in points:
            fn(*p)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / len(points)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='ratio 1.05 (66 points) instead of 1.01')
    ap.add_argument('--out', type=Path, help='write the side file and figures here')
    ap.add_argument('--repeat', type=int, default=2, help='alternating runs of each (best kept)')
    args = ap.parse_args(argv)
    ratio = 1.05 if args.quick else 1.01
    spec = SweepSpec({}, 1000.0, 5000.0, ratio, 'updown', 100_000, 10_000)
    n_points = len(sweep_plan(spec.f_start, spec.f_stop, spec.ratio, spec.direction))
    settings = AnalysisSettings()
    print(f'load average before: {load()}')

    # warm up the compiled kernels (cache load) outside the timed runs
    run_sweep(SweepSpec({}, 2000.0, 2000.0, 1.01, 'up', 100, 10_000, analysis=settings))

    # 1. the full sweep, plain and analysed alternately (--repeat times), best of each
    best0 = best1 = (np.inf, np.inf)
    for _ in range(args.repeat):
        w0, c0, plain = timed(lambda: run_sweep(spec))
        side = []
        w1, c1, rows = timed(lambda: run_sweep(replace(spec, analysis=settings), side=side))
        print(f'  run: plain {w0:.2f} s wall / {c0:.2f} s CPU, analysed {w1:.2f} s / {c1:.2f} s',
              flush=True)
        best0, best1 = min(best0, (w0, c0)), min(best1, (w1, c1))
    (w0, c0), (w1, c1) = best0, best1
    same = all(repr(a[k]) == repr(b[k]) for a, b in zip(plain, rows) for k in CSV_COLUMNS)
    ratio_wall, ratio_cpu = w1 / w0, c1 / c0
    print(f'\n{n_points}-point NC sweep (1e5 + 1e4 steps a point), default AnalysisSettings:')
    print(f'best of {args.repeat} alternating runs each:')
    print('| run | wall | CPU | per point |')
    print('|---|---|---|---|')
    print(f'| run_sweep | {w0:.2f} s | {c0:.2f} s | {1e3 * w0 / n_points:.1f} ms |')
    print(f'| run_sweep with analysis | {w1:.2f} s | {c1:.2f} s | {1e3 * w1 / n_points:.1f} ms |')
    print(f'ratio with/without: wall {ratio_wall:.3f}, CPU {ratio_cpu:.3f} '
          f'(target <= {TARGET_RATIO}: {"met" if ratio_cpu <= TARGET_RATIO else "NOT met"})')
    print(f'sweep columns identical: {same}')
    classes = {}
    for r in rows:
        classes[r['response_class']] = classes.get(r['response_class'], 0) + 1
    print(f'classes: {classes}; Lyapunov computed at '
          f'{sum(1 for s in side if s["lyapunov_periods"] > 0)} points')

    # 2. the analysis alone per point
    fms = list(np.geomspace(1000.0, 5000.0, 12))
    model, pts = saved_points({}, fms)
    point_ms = 1e3 * w0 / n_points
    spec_ms = per_point_ms(lambda y, c, w: order_spectrum(w, model.dt, c[1], 50), pts)
    print(f'\nper point, NC, no excitation, 12 points 1000..5000 Hz (one default sweep point = '
          f'{point_ms:.1f} ms):')
    print('| part | poincare_periods | steps a point (mean) | ms a point | x one sweep point |')
    print('|---|---|---|---|---|')
    print(f'| order spectrum | - | - | {spec_ms:.2f} | {spec_ms / point_ms:.3f} |')
    for periods in (32, 64, 128, 256, 512):
        steps = np.mean([periods * np.ceil(1 / (c[1] * model.dt) - 1e-9) for _, c, _ in pts])
        ms = per_point_ms(lambda y, c, w: poincare_section(model, y, c, periods), pts)
        print(f'| Poincare window | {periods} | {steps:.0f} | {ms:.2f} | {ms / point_ms:.3f} |')
    full_ms = per_point_ms(lambda y, c, w: analyse_point(model, y, c, w, settings), pts)
    print(f'| analyse_point (default) | {settings.poincare_periods} | - | {full_ms:.2f} | '
          f'{full_ms / point_ms:.3f} |')

    # with driver excitation at order 1: T = 50 / fm, capped by max_section_steps
    exc_f = [1000.0, 2500.0, 5000.0]
    model_e, pts_e = saved_points(dict(excitation='driver'), exc_f)
    print(f'\nwith driver excitation (order 1: T = 50 mesh periods), default cap '
          f'max_section_steps = {settings.max_section_steps}:')
    print('| fm | steps a period | periods run | Poincare ms | analyse_point ms | x one point '
          '| class |')
    print('|---|---|---|---|---|---|---|')
    for f, p in zip(exc_f, pts_e):
        out = analyse_point(model_e, *p, settings)
        per = int(np.ceil(50 / (f * model_e.dt) - 1e-9))
        run = out['poincare_periods_run']
        ms_s = per_point_ms(lambda y, c, w: poincare_section(model_e, y, c, run), [p], 2)
        ms = per_point_ms(lambda y, c, w: analyse_point(model_e, y, c, w, settings), [p], 2)
        print(f'| {f:.0f} Hz | {per} | {run} | {ms_s:.1f} | {ms:.1f} | {ms / point_ms:.2f} | '
              f'{out["response_class"]} |')
    print(f'\nload average after: {load()}')

    if args.out:
        from gear_rig_sim.response.figures import bifurcation_png, poincare_png, waterfall_png
        from gear_rig_sim.response.sidefile import read_side_file, write_side_file
        args.out.mkdir(parents=True, exist_ok=True)
        path = write_side_file(args.out / 'nc_sweep_analysis.npz', rows, side, settings, 50, 1e-5)
        sf = read_side_file(path)
        waterfall_png(rows, sf, args.out / 'nc_waterfall.png')
        bifurcation_png(rows, sf, args.out / 'nc_bifurcation.png')
        i = int(np.argmax([r['odte_m'] for r in rows]))
        poincare_png(rows, sf, i, args.out / 'nc_poincare.png')
        print(f'wrote {path} ({path.stat().st_size / 1e6:.2f} MB) and figures in {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
