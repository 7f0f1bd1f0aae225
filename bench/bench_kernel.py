"""
Kernel throughput: the compiled DP5/RK4 kernel vs scipy's solve_ivp (and plain C), one point.

The point: clutches at both shafts (CB), excitation at the driver, fm = 2500 Hz, dt = 1e-5 s,
every other parameter at its default. The kernel runs the paper's 1.1 s point (1e5 settle +
1e4 average steps = 110000 steps). solve_ivp(RK45, max_step=dt) on the plain reference RHS of
test/reference_model.py is too slow for 1.1 s, so it runs a shorter span (--ivp-span, default
0.05 s) and its steps/s is compared; both take steps of dt. The C reference (bench/c_reference.c,
the kernel's algorithm in C, cc -O2 or $BENCH_CFLAGS) runs if a C compiler is found.

Run: python bench/bench_kernel.py   (or: make bench BENCH_ARGS=kernel)
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))          # the plain reference RHS lives with the tests

from gear_rig_sim.model import GearPair                       # noqa: E402
from gear_rig_sim.model import kernel as K                    # noqa: E402
from gear_rig_sim.model.metrics import new_accumulator        # noqa: E402
from reference_model import Reference                         # noqa: E402
import benchlib                                               # noqa: E402

VALUES = dict(clutch_config='CB', excitation='driver')
FM = 2500.0
STEPS = 110_000
TARGET_RATIO = 150.0
CFLAGS = os.environ.get('BENCH_CFLAGS', '-O2')      # e.g. BENCH_CFLAGS='-O3 -march=native'


def machine() -> str:
    import numba
    import scipy
    return benchlib.machine(f'Python {platform.python_version()}, numba {numba.__version__}, '
                            f'scipy {scipy.__version__}')


def time_kernel(integrator: str, repeat: int) -> tuple[float, np.ndarray]:
    g = GearPair.from_values(dict(VALUES, integrator=integrator))
    warm = g.static_equilibrium()
    K.advance(warm, g.new_clock(FM), g.p, 100, np.empty(0), new_accumulator())   # load/compile
    best = float('inf')
    for _ in range(repeat):
        y = g.static_equilibrium()
        clock = g.new_clock(FM)
        acc = new_accumulator()
        K.init_accumulator(y, clock, g.p, acc)
        t0 = time.perf_counter()
        status, done = K.advance(y, clock, g.p, STEPS, np.empty(0), acc)
        best = min(best, time.perf_counter() - t0)
        assert status == K.STATUS_OK and done == STEPS
    return best, y


def time_solve_ivp(span: float) -> tuple[float, int, int, np.ndarray]:
    from scipy.integrate import solve_ivp
    g = GearPair.from_values(VALUES)
    ref = Reference(g.values, FM)
    t0 = time.perf_counter()
    sol = solve_ivp(ref.f, (0.0, span), g.static_equilibrium(), method='RK45', max_step=g.dt)
    wall = time.perf_counter() - t0
    assert sol.success, sol.message
    return wall, len(sol.t) - 1, sol.nfev, sol.y[:, -1]


def kernel_state_at(t: float, integrator: str = 'dp5') -> np.ndarray:
    g = GearPair.from_values(dict(VALUES, integrator=integrator))
    y = g.static_equilibrium()
    K.advance(y, g.new_clock(FM), g.p, int(round(t / g.dt)), np.empty(0), new_accumulator())
    return y


def time_c(repeat: int):
    """(wall s, final state) of the C reference, or (None, reason)."""
    cc = shutil.which(os.environ.get('CC', 'cc')) or shutil.which('gcc')
    if not cc:
        return None, 'no C compiler found'
    g = GearPair.from_values(VALUES)
    defines = [f'-D{name}={getattr(K, name)}' for name in dir(K)
               if name.startswith('P_') and isinstance(getattr(K, name), int)]
    defines.append(f'-DMAX_HARMONICS={K.MAX_HARMONICS}')
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / 'c_reference'
        build = subprocess.run([cc, *CFLAGS.split(), '-std=c99', '-D_POSIX_C_SOURCE=199309L',
                                *defines, '-o', str(exe), str(REPO / 'bench' / 'c_reference.c'),
                                '-lm'],
                               capture_output=True, text=True)
        if build.returncode:
            return None, f'{cc} failed: {build.stderr.strip()[:200]}'
        y0 = g.static_equilibrium()
        text = ' '.join(map(repr, [STEPS, *g.p.tolist(), *y0.tolist(), 0.0, FM]))
        best, y = float('inf'), None
        for _ in range(repeat):
            out = subprocess.run([str(exe)], input=text, capture_output=True, text=True,
                                 check=True)
            vals = out.stdout.split()
            y = np.array([float(v) for v in vals[:6]])
            best = min(best, float(vals[-1]))
    return best, y


def rel_dte_diff(a: np.ndarray, b: np.ndarray) -> float:
    r = GearPair.from_values(VALUES).values['gear1_base_radius']
    da, db = r * (a[0] - a[1]), r * (b[0] - b[1])
    return abs(da - db) / abs(db)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--repeat', type=int, default=10,
                    help='timed runs of the kernel and of C; the best is shown '
                    '(solve_ivp runs once)')
    ap.add_argument('--ivp-span', type=float, default=0.05, help='solve_ivp span, s')
    args = ap.parse_args(argv)

    print('Physics core: kernel throughput on one point '
          f'(CB, driver excitation, fm {FM:g} Hz, dt 1e-05 s)')
    print(f'machine: {machine()}')
    rows = []
    for integrator in ('dp5', 'rk4'):
        wall, y = time_kernel(integrator, args.repeat)
        rows.append((f'kernel {integrator.upper()} (numba)', STEPS * 1e-5, STEPS, wall, ''))
        if integrator == 'dp5':
            y_kernel_dp5 = y
    c_wall, c_y = time_c(args.repeat)
    if c_wall is None:
        c_note = f'C reference skipped: {c_y}'
    else:
        diff = rel_dte_diff(c_y, y_kernel_dp5)
        rows.append((f'C reference DP5 (cc {CFLAGS})', STEPS * 1e-5, STEPS, c_wall,
                     f'final DTE differs from the kernel by {diff:.1e} (relative)'))
        c_note = ''
    ivp_wall, ivp_steps, nfev, y_ivp = time_solve_ivp(args.ivp_span)
    diff = rel_dte_diff(y_ivp, kernel_state_at(args.ivp_span))
    rows.append(('solve_ivp RK45 max_step=dt', args.ivp_span, ivp_steps, ivp_wall,
                 f'{nfev / ivp_steps:.1f} RHS calls/step; DTE at {args.ivp_span:g} s differs '
                 f'from the kernel by {diff:.1e}'))
    ivp_rate = ivp_steps / ivp_wall

    print()
    print(f'{"solver":<28} {"span s":>7} {"steps":>8} {"wall s":>9} {"steps/s":>10} '
          f'{"x solve_ivp":>11}  note')
    for name, span, steps, wall, note in rows:
        rate = steps / wall
        print(f'{name:<28} {span:>7.3g} {steps:>8d} {wall:>9.4f} {rate:>10.3g} '
              f'{rate / ivp_rate:>11.0f}  {note}')
    if c_note:
        print(c_note)
    dp5_ratio = rows[0][2] / rows[0][3] / ivp_rate
    verdict = 'met' if dp5_ratio >= TARGET_RATIO else 'MISSED'
    print(f'\ntarget: kernel DP5 >= {TARGET_RATIO:.0f}x solve_ivp steps/s: {dp5_ratio:.0f}x, '
          f'{verdict}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
