"""
Run the benchmark scripts, bench/bench_*.py, one after another (``make bench`` runs this).

    python bench/run_all.py           # every bench/bench_*.py, in name order
    python bench/run_all.py kernel    # only bench_kernel.py (also: bench_kernel, bench_kernel.py)
    python bench/run_all.py --list    # what would run

Each script runs in its own process with this interpreter and environment, its output shown as
it comes; a table of exit codes and wall times follows. The exit code is 1 if any script failed.
New benchmarks need no registration: name them bench/bench_<area>.py.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def discover() -> list[Path]:
    return sorted(HERE.glob('bench_*.py'))


def select(scripts: list[Path], names: list[str]) -> list[Path]:
    if not names:
        return scripts
    by_key = {}
    for s in scripts:
        for key in (s.name, s.stem, s.stem.removeprefix('bench_')):
            by_key[key] = s
    chosen, unknown = [], []
    for n in names:
        s = by_key.get(Path(n).name)
        (chosen if s else unknown).append(s or n)
    if unknown:
        raise SystemExit(f'run_all: no benchmark {", ".join(unknown)}; have: '
                         f'{", ".join(s.stem.removeprefix("bench_") for s in scripts)}')
    return list(dict.fromkeys(chosen))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description='Run bench/bench_*.py in turn.')
    ap.add_argument('names', nargs='*',
                    help='run only these (kernel, bench_kernel or bench_kernel.py)')
    ap.add_argument('--list', action='store_true', help='list the benchmarks and exit')
    args = ap.parse_args(argv)
    scripts = select(discover(), args.names)
    if args.list:
        print('\n'.join(str(s.relative_to(HERE.parent)) for s in scripts))
        return 0
    results = []
    for s in scripts:
        print(f'=== {s.relative_to(HERE.parent)} ===', flush=True)
        t0 = time.monotonic()
        rc = subprocess.call([sys.executable, str(s)])
        results.append((s, rc, time.monotonic() - t0))
        print(flush=True)
    print(f'{"benchmark":<28} {"exit":>4} {"wall s":>7}')
    for s, rc, wall in results:
        print(f'{s.name:<28} {rc:>4d} {wall:>7.1f}')
    return 1 if any(rc for _, rc, _ in results) else 0


if __name__ == '__main__':
    sys.exit(main())
