"""
The rig's main job in one command: a speed sweep across the NC resonance, recorded.

Starts ``sim_node``, ``recorder_node`` and ``sweep_node`` as three processes, exactly as
``ros2 run gear_rig_sim <exe>`` starts them (the executables are looked up in the ament index),
waits for the sweep to finish, stops the recorder and the sim cleanly, then draws
``odte_vs_fm.png`` and converts the bag into a Rerun recording. Everything lands in
``runs/<timestamp>/``. The ROS domain is ``ROS_DOMAIN_ID`` if it is set, else a private one
that no other run on this machine holds.

Exit codes: 0 done; 1 the run failed (a node exited with an error, an executable is missing, the
Rerun conversion failed; the line says which and the node's log tail follows); 2 bad input (an
option, an --out that cannot be written): nothing is started.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..common.files import os_error_text
from ..common.ros_domain import claim_domain_id, isolated_env
from ..model.params import ParameterError
from ..nodes.operator import start_sweep_once_recorded
from ..sweep.grid import DEMO, PAPER

QUICK = DEMO.as_dict()
FULL = PAPER.as_dict()


class OneLineParser(argparse.ArgumentParser):
    """An argument error is one line, ``demo: error: <what>``, and exit 2 (no usage block)."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def choose_domain(environ=None):
    """
    ``(domain id, lock or None, how)``.

    The user's ROS_DOMAIN_ID if set, else a private one (claimed until the lock is closed).
    """
    environ = os.environ if environ is None else environ
    given = environ.get('ROS_DOMAIN_ID', '').strip()
    if given:
        if not given.isdigit() or not 0 <= int(given) <= 232:
            raise ParameterError('ROS_DOMAIN_ID', f'{given!r} is not a domain id (0..232)')
        return int(given), None, 'from ROS_DOMAIN_ID'
    domain, lock = claim_domain_id()
    return domain, lock, 'private (ROS_DOMAIN_ID unset)'


def check_grid(grid: dict) -> None:
    """
    Run the sweep's own checks (batch_sweep's validator).

    Bad grid options fail before any process starts. Raises ParameterError.
    """
    from ..sweep.runner import SweepSpec
    SweepSpec(f_start=grid['f_start'], f_stop=grid['f_stop'], ratio=grid['ratio'],
              direction='updown', settle_steps=grid['settle_steps'],
              average_steps=grid['average_steps']).check()


def make_run_dir(parent: str) -> Path:
    """Create ``<parent>/<timestamp>``; ParameterError('out', ...) if it cannot be."""
    run_dir = Path(parent).resolve() / time.strftime('%Y%m%d-%H%M%S')
    try:
        run_dir.mkdir(parents=True, exist_ok=False)
    except FileExistsError:
        raise ParameterError('out', f'{run_dir} exists already (another run this second?)') \
            from None
    except OSError as exc:
        raise ParameterError('out', f'cannot create {run_dir}: {os_error_text(exc)}') from None
    return run_dir


def executable(name: str) -> str:
    """Return what ``ros2 run gear_rig_sim <name>`` runs."""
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
    ap = OneLineParser(
        prog='demo', description=__doc__.strip().splitlines()[0] + ' Runs on the ROS domain '
        'ROS_DOMAIN_ID if it is set, else on a private one.',
        epilog='exit codes: 0 done; 1 the run failed (a node exited with an error, an '
        'executable is missing, the Rerun conversion failed); 2 bad input (an option, an --out '
        'that cannot be written, a bad ROS_DOMAIN_ID): nothing is started')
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

    try:
        check_grid(grid)
        domain, lock, how = choose_domain()
    except ParameterError as exc:
        print(f'demo: error: {exc.name}: {exc.reason}', file=sys.stderr)
        return 2
    try:
        run_dir = make_run_dir(args.out)
    except ParameterError as exc:
        if lock is not None:
            lock.close()
        print(f'demo: error: {exc.name}: {exc.reason}', file=sys.stderr)
        return 2
    env = isolated_env(domain)
    env.setdefault('ROS_LOG_DIR', str(run_dir / 'logs' / 'ros'))
    t0 = time.monotonic()
    print(f'demo: {args.clutch_config}, excitation {args.excitation}, '
          f'{grid["f_start"]:g}-{grid["f_stop"]:g} Hz ratio {grid["ratio"]:g}, windows '
          f'{grid["settle_steps"]}/{grid["average_steps"]} steps, ROS domain {domain} ({how})')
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
        if lock is not None:
            lock.close()
    if code != 0:
        return 1
    print(f'demo: sweep done in {time.monotonic() - t0:.1f} s')
    from ..sweep.results import read_csv
    from ..viz.plots import plot_odte
    csv_path = run_dir / 'sweep.csv'
    summary_path = run_dir / 'sweep.json'
    rows = read_csv(csv_path)
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    summary = summary.get('summary', summary)
    plot_odte(rows, summary, run_dir / 'odte_vs_fm.png',
              title=f'{args.clutch_config}, excitation {args.excitation}: ODTE, up and down '
                    'sweeps')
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
