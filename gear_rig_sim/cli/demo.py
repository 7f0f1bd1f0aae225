"""The rig's main job in one command: a speed sweep across the NC resonance, recorded.

Starts ``sim_node``, ``recorder_node`` and ``sweep_node`` as three processes on a private ROS
domain, exactly as ``ros2 run gear_rig_sim <exe>`` starts them (the executables are looked up in
the ament index), waits for the sweep to finish, stops the recorder and the sim cleanly, then
draws ``odte_vs_fm.png`` and converts the bag into a Rerun recording. Everything lands in
``runs/<timestamp>/``.
"""
from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..common.ros_domain import claim_domain_id, isolated_env
from ..nodes.operator import start_sweep_once_recorded

QUICK = dict(f_start=1200.0, f_stop=3400.0, ratio=1.02, settle_steps=50_000,
             average_steps=10_000)
FULL = dict(f_start=1000.0, f_stop=5000.0, ratio=1.01, settle_steps=100_000,
            average_steps=10_000)


def executable(name: str) -> str:
    """What ``ros2 run gear_rig_sim <name>`` runs."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        path = Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / name
    except PackageNotFoundError:
        path = Path(sys.prefix) / 'bin' / name            # the venv's console script
    if not path.exists():
        raise SystemExit(f'demo: error: {path} not found (run `make build`)')
    return str(path)


def ros_args(params: dict) -> list[str]:
    out = ['--ros-args']
    for k, v in params.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, (list, tuple)):
            v = '[' + ','.join(f"'{x}'" for x in v) + ']'
        out += ['-p', f'{k}:={v}']
    return out


class Proc:
    def __init__(self, name, params, env, run_dir):
        self.name = name
        self.log_path = run_dir / 'logs' / f'{name}.log'
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, 'w')
        self.p = subprocess.Popen([executable(name)] + ros_args(params), env=env,
                                  stdout=self._log, stderr=subprocess.STDOUT)

    def stop(self, timeout=20.0) -> int:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self._log.close()
        return self.p.returncode

    def tail(self, n=15) -> str:
        return ''.join(self.log_path.read_text().splitlines(True)[-n:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='demo', description=__doc__.splitlines()[0])
    ap.add_argument('--full', action='store_true',
                    help='the paper grid: 1000-5000 Hz, ratio 1.01, windows 1e5/1e4 steps')
    ap.add_argument('--out', default='runs', help='parent folder of the run folder')
    ap.add_argument('--clutch-config', default='NC', choices=('NC', 'CI', 'CO', 'CB'))
    ap.add_argument('--excitation', default='none', choices=('none', 'driver', 'load', 'both'))
    for k, v in QUICK.items():
        ap.add_argument('--' + k.replace('_', '-'), type=type(v), default=None,
                        help=f'default {v} ({FULL[k]} with --full)')
    ap.add_argument('--no-rrd', action='store_true', help='skip the Rerun conversion')
    args = ap.parse_args(argv)
    grid = dict(FULL if args.full else QUICK)
    for k in grid:
        if getattr(args, k) is not None:
            grid[k] = getattr(args, k)

    run_dir = Path(args.out).resolve() / time.strftime('%Y%m%d-%H%M%S')
    run_dir.mkdir(parents=True, exist_ok=False)
    domain, lock = claim_domain_id()
    env = isolated_env(domain)
    env.setdefault('ROS_LOG_DIR', str(run_dir / 'logs' / 'ros'))
    t0 = time.monotonic()
    print(f'demo: {args.clutch_config}, excitation {args.excitation}, '
          f'{grid["f_start"]:g}-{grid["f_stop"]:g} Hz ratio {grid["ratio"]:g}, windows '
          f'{grid["settle_steps"]}/{grid["average_steps"]} steps, ROS domain {domain}')
    print(f'demo: run folder {run_dir}')
    bag = run_dir / 'bag'
    procs = []
    code = 1
    try:
        sim = Proc('sim_node', dict(real_time_factor=0.0, paused=True,
                                    clutch_config=args.clutch_config,
                                    excitation=args.excitation), env, run_dir)
        procs.append(sim)
        rec = Proc('recorder_node', dict(output=str(bag)), env, run_dir)
        procs.append(rec)
        sweep = Proc('sweep_node', dict(grid, direction='updown', output_dir=str(run_dir),
                                        output_name='sweep', autostart=False,
                                        clutch_config=args.clutch_config,
                                        excitation=args.excitation, exit_when_done=True),
                     env, run_dir)
        procs.append(sweep)
        # start measuring only once the recorder has every topic, so the log misses nothing
        err = start_sweep_once_recorded(domain, ['/dte_batch', '/joint_states', '/sweep/odte',
                                                 '/sweep/point'])
        if err:
            print(f'demo: error: could not start the sweep: {err}\n' + rec.tail() + sweep.tail(),
                  file=sys.stderr)
            return 1
        last = ''
        while sweep.p.poll() is None:
            time.sleep(0.5)
            lines = sweep.log_path.read_text().splitlines()
            point_lines = [ln for ln in lines if 'point' in ln]
            if point_lines and point_lines[-1] != last:
                last = point_lines[-1]
                print('  ' + last.split(']: ')[-1][:110], flush=True)
        code = sweep.p.returncode
        if code != 0:
            print(f'demo: error: the sweep exited with {code}:\n' + sweep.tail(),
                  file=sys.stderr)
    finally:
        for p in reversed(procs):
            p.stop()
        lock.close()
    if code != 0:
        return code
    print(f'demo: sweep done in {time.monotonic() - t0:.1f} s')
    from ..sweep.results import read_csv
    from ..viz.plots import plot_odte
    csv_path = run_dir / 'sweep.csv'
    summary_path = run_dir / 'sweep.json'
    rows = read_csv(csv_path)
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    summary = summary.get('summary', summary)
    plot_odte(rows, summary, run_dir / 'odte_vs_fm.png',
              title=f'{args.clutch_config}, excitation {args.excitation}: ODTE, up and down sweeps')
    rrd = run_dir / 'rig.rrd'
    if not args.no_rrd and Path(executable('replay')).exists():
        r = subprocess.run([executable('replay'), str(bag), '-o', str(rrd),
                            '--sweep-csv', str(csv_path)], env=env)
        if r.returncode != 0:
            print('demo: error: replay failed', file=sys.stderr)
            return 1
    for d in ('up', 'down'):
        for j in summary.get('jumps', {}).get(d, []):
            print(f'demo: jump on the {d} sweep between {j["from_hz"]:.0f} and '
                  f'{j["to_hz"]:.0f} Hz (ODTE x{j["ratio"]:.2f})')
    print(f'\ndemo: done in {time.monotonic() - t0:.1f} s. In {run_dir}:')
    for name in ('bag', 'sweep.csv', 'sweep.json', 'odte_vs_fm.png', 'rig.rrd'):
        if (run_dir / name).exists():
            print(f'  {name}')
    print(f'\nOpen the recording:  rerun {rrd}\n'
          f'Or the raw log:       rerun {next(iter(sorted(bag.glob("*.mcap"))), bag)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
