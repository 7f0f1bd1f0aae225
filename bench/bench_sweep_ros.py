"""
The paper's full sweep through ROS (sim_node and sweep_node as two processes) vs offline.

    python bench/bench_sweep_ros.py                # the full sweep, 324 points
    python bench/bench_sweep_ros.py --ratio 1.05   # a shorter grid

Grid: 1000..5000 Hz at ratio 1.01, up then down (324 points), settle 1e5 + average 1e4 steps a
point at dt 1e-5 s (3.56e7 steps), NC without excitation. Measured in the same run:

1. offline: ``run_sweep`` in this process (the kernel compiled beforehand), and the
   ``batch_sweep`` command end to end (its process start and imports included);
2. ROS: the installed ``sim_node`` started paused on a private domain, then the installed
   ``sweep_node`` on the same grid. Its own sweep time (from the JSON summary: reset to last
   point) and its process wall time (start to exit, discovery included).

Target: ROS at most 2x offline, for the sweep time against ``run_sweep`` and end to end
against ``batch_sweep``. The ROS CSV must equal the offline one byte for byte. CPU seconds of
the sim and sweep processes and the load average are printed, so that a run disturbed by
other work on the machine can be recognised; ``--repeat N`` runs the ROS half N times.
Needs the Makefile's environment (AMENT_PREFIX_PATH): `make bench` or run_all.py under it.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gear_rig_sim.sweep.grid import sweep_plan  # noqa: E402
from gear_rig_sim.sweep.results import write_csv  # noqa: E402
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep  # noqa: E402
from gear_rig_sim.common.ros_domain import claim_domain_id, isolated_env  # noqa: E402

TARGET_RATIO = 2.0


def executable(name: str) -> str:
    from ament_index_python.packages import get_package_prefix
    path = Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / name
    if not path.is_file():
        raise SystemExit(f'{path} missing: run `make build`')
    return str(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--f-start', type=float, default=1000.0)
    ap.add_argument('--f-stop', type=float, default=5000.0)
    ap.add_argument('--ratio', type=float, default=1.01)
    ap.add_argument('--settle-steps', type=int, default=100_000)
    ap.add_argument('--average-steps', type=int, default=10_000)
    ap.add_argument('--repeat', type=int, default=1, help='ROS runs (each against the offline)')
    args = ap.parse_args(argv)
    spec = SweepSpec({}, args.f_start, args.f_stop, args.ratio, 'updown', args.settle_steps,
                     args.average_steps)
    n = len(sweep_plan(spec.f_start, spec.f_stop, spec.ratio, spec.direction))
    steps = n * (spec.settle_steps + spec.average_steps)
    print(f'Sweep through ROS vs offline: {spec.f_start:g}..{spec.f_stop:g} Hz, ratio '
          f'{spec.ratio:g}, up+down, {n} points, windows {spec.settle_steps}/'
          f'{spec.average_steps} steps ({steps:.3g} steps), NC')
    print(f'machine: {os.cpu_count()} cores, load average '
          f'{", ".join(f"{x:.2f}" for x in os.getloadavg())} at start')
    domain, lock = claim_domain_id()
    env = isolated_env(domain)
    work = Path(tempfile.mkdtemp(prefix='bench_sweep_ros_'))
    env.setdefault('ROS_LOG_DIR', str(work / 'ros_log'))

    # 1. offline
    run_sweep(SweepSpec({}, 2000, 2000, 1.01, 'up', 10, 10))       # load the compiled kernel
    t0 = time.perf_counter()
    rows = run_sweep(spec)
    offline = time.perf_counter() - t0
    write_csv(rows, work / 'offline.csv')
    t0 = time.perf_counter()
    subprocess.run([executable('batch_sweep'), '--f-start', str(spec.f_start), '--f-stop',
                    str(spec.f_stop), '--ratio', str(spec.ratio), '--settle-steps',
                    str(spec.settle_steps), '--average-steps', str(spec.average_steps),
                    '--no-analysis', '--out', str(work / 'batch.csv')], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    batch = time.perf_counter() - t0

    print(f'{"":<34} {"wall s":>8} {"x offline":>10} {"CPU s":>7}')
    print(f'{"offline run_sweep (in process)":<34} {offline:8.2f} {1.0:10.2f}')
    print(f'{"offline batch_sweep (command)":<34} {batch:8.2f} {batch / offline:10.2f}')
    ok = True
    try:
        for r in range(args.repeat):
            ok &= ros_run(spec, n, offline, batch, work, env, r)
    finally:
        lock.close()
    print(f'load average {", ".join(f"{x:.2f}" for x in os.getloadavg())} at the end')
    return 0 if ok else 1


def wait_cpu(proc, timeout=None) -> float:
    """Reap ``proc`` (SIGKILL after ``timeout`` s) and return its CPU seconds (user + system)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        pid, status, ru = os.wait4(proc.pid, 0 if deadline is None else os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return ru.ru_utime + ru.ru_stime
        if time.monotonic() > deadline:
            proc.kill()
            deadline = None
        time.sleep(0.02)


def ros_run(spec, n, offline, batch, work, env, r) -> bool:
    sim_log = open(work / f'sim_node_{r}.log', 'w')
    sim = subprocess.Popen([executable('sim_node'), '--ros-args', '-p', 'paused:=true',
                            '-p', 'diagnostics_period:=1.0'], env=env, stdout=sim_log,
                           stderr=subprocess.STDOUT)
    sweep_log = open(work / f'sweep_node_{r}.log', 'w')
    try:
        time.sleep(1.0)                      # let the sim come up (its start is not measured)
        t0 = time.perf_counter()
        sweep = subprocess.Popen(
            [executable('sweep_node'), '--ros-args',
             '-p', f'f_start:={spec.f_start}', '-p', f'f_stop:={spec.f_stop}',
             '-p', f'ratio:={spec.ratio}', '-p', f'settle_steps:={spec.settle_steps}',
             '-p', f'average_steps:={spec.average_steps}', '-p', f'output_dir:={work}',
             '-p', f'output_name:=ros{r}', '-p', 'analysis:=false'],
            env=env, stdout=sweep_log, stderr=subprocess.STDOUT)
        sweep_cpu = wait_cpu(sweep)
        ros_process = time.perf_counter() - t0
    finally:
        sim.send_signal(signal.SIGINT)
        sim_cpu = wait_cpu(sim, timeout=10)
        sim_log.close()
        sweep_log.close()
    if sweep.returncode != 0:
        print((work / f'sweep_node_{r}.log').read_text()[-3000:])
        print(f'FAIL: sweep_node exited {sweep.returncode}')
        return False
    summary = json.loads((work / f'ros{r}.json').read_text())
    ros_sweep = summary['timing']['sweep_wall_s']
    equal = (work / f'ros{r}.csv').read_bytes() == (work / 'offline.csv').read_bytes()
    tag = f' #{r + 1}' if r else ''
    print(f'{"ROS sweep (reset to last point)" + tag:<34} {ros_sweep:8.2f} '
          f'{ros_sweep / offline:10.2f} {sim_cpu:7.2f}  (sim_node CPU, its start included)')
    print(f'{"ROS sweep_node process" + tag:<34} {ros_process:8.2f} '
          f'{ros_process / offline:10.2f} {sweep_cpu:7.2f}  ({ros_process / batch:.2f} x '
          'batch_sweep)')
    print(f'  per point {1e3 * summary["timing"]["point_wall_mean_s"]:.2f} ms (offline '
          f'{1e3 * offline / n:.2f} ms); ROS CSV {"==" if equal else "!="} offline CSV '
          '(byte for byte)')
    ok = equal and ros_sweep <= TARGET_RATIO * offline and ros_process <= TARGET_RATIO * batch
    print(f'  target ROS <= {TARGET_RATIO:g}x offline: {"met" if ok else "NOT MET"} '
          f'(sweep {ros_sweep / offline:.2f}x run_sweep, process {ros_process / batch:.2f}x '
          'batch_sweep)')
    return ok


if __name__ == '__main__':
    sys.exit(main())
