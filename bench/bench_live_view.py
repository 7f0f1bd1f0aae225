"""
Does live_view slow the rig? The sim's achieved real-time factor with and without it.

    python bench/bench_live_view.py                  # 3 pairs of 12 s runs, fast mode
    python bench/bench_live_view.py --pairs 2 --seconds 8

The installed ``sim_node`` in fast mode (``real_time_factor:=0``, CB, driver excitation, 2500 Hz,
defaults otherwise) runs alone, then with the installed ``live_view --save FILE.rrd``, the two
alternating (without/with, then with/without, ...) so that a drift in the machine's load hits
both. The measure is the sim's own: sim time over wall time from its ``/diagnostics``
(``sim_time_s`` of the simulation status against the wall time each arrives), over ``--seconds``
after a 2 s warm-up; ``real_time_factor_achieved`` of the timing status is reported too. This
process subscribes to ``/diagnostics`` only. Target: with live_view the factor is at least 90 %
of without (the mean of the pairs). Needs the Makefile's environment (AMENT_PREFIX_PATH).
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import machine  # noqa: E402


def executable(name):
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / name)


def cpu_seconds(pid: int) -> float:
    try:
        f = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def one_run(with_view: bool, seconds: float, domain: int, tmp: Path, index: int,
            view_argv=None) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    sim = subprocess.Popen([executable('sim_node'), '--ros-args', '-p', 'real_time_factor:=0.0',
                            '-p', 'paused:=true', '-p', 'diagnostics_period:=0.5',
                            '-p', 'clutch_config:=CB', '-p', 'excitation:=driver',
                            '-p', 'mesh_frequency:=2500.0'], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    view = None
    view_log = tmp / f'live_view_{index}.log'
    rrd = tmp / f'live_{index}.rrd'
    if with_view:
        view = subprocess.Popen(view_argv or [executable('live_view'), '--save', str(rrd)],
                                env=env,
                                stdout=open(view_log, 'w'), stderr=subprocess.STDOUT)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_live_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    samples = []                     # (wall, sim_time_s, real_time_factor_achieved)

    def on_diag(msg):
        now = time.monotonic()
        sim_t = rtf = None
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            if st.name.endswith(': simulation'):
                sim_t = float(vals['sim_time_s'])
            elif st.name.endswith(': timing'):
                rtf = float(vals['real_time_factor_achieved'])
        if sim_t is not None:
            samples.append((now, sim_t, rtf))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    params = AsyncParameterClient(node, 'sim_node')

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while not pred() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        return pred()
    try:
        assert spin_until(params.services_are_ready, 30), 'sim parameter services'
        if with_view:
            assert spin_until(lambda: node.count_subscribers('/dte_batch') >= 1, 30), \
                'live_view never subscribed'
            spin_until(lambda: False, 1.0)          # let the match settle
        fut = params.set_parameters([Parameter('paused', value=False)])
        assert spin_until(fut.done, 10)
        if with_view and not view_argv:
            assert spin_until(lambda: 'receiving /' in view_log.read_text(), 30), \
                view_log.read_text()
        t_start = time.monotonic() + 2.0
        spin_until(lambda: time.monotonic() >= t_start + seconds, seconds + 10)
        view_cpu = cpu_seconds(view.pid) if view else None
        sim_cpu = cpu_seconds(sim.pid)
    finally:
        if view is not None:
            view.send_signal(signal.SIGINT)
            view.wait(timeout=60)
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=30)
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    window = [s for s in samples if t_start <= s[0] <= t_start + seconds]
    rtf = (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])
    reported = [s[2] for s in window[1:] if s[2] is not None]
    out = {'with_view': with_view, 'rtf': rtf,
           'rtf_reported': sum(reported) / len(reported) if reported else float('nan'),
           'load': os.getloadavg()[0], 'sim_cpu': sim_cpu, 'view_cpu': view_cpu}
    if with_view and not view_argv:
        text = view_log.read_text()
        k = re.findall(r'every (\d+) steps', text)
        stop = re.search(r'(\d+) DTE samples in, (\d+) points logged, (\d+) batches lost', text)
        out.update(decimation=int(k[-1]) if k else 1,
                   samples_in=int(stop.group(1)) if stop else None,
                   points=int(stop.group(2)) if stop else None,
                   lost=int(stop.group(3)) if stop else None,
                   rrd_mb=rrd.stat().st_size / 1e6 if rrd.exists() else None)
        rrd.unlink(missing_ok=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--pairs', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=12.0)
    args = ap.parse_args(argv)
    from gear_rig_sim.common.ros_domain import claim_domain_id
    domain, _lock = claim_domain_id()
    print(f'bench_live_view: {machine()}; ROS domain {domain}')
    runs = []
    with tempfile.TemporaryDirectory(prefix='bench_live_view_') as tmp:
        for i in range(args.pairs):
            order = (False, True) if i % 2 == 0 else (True, False)
            for w in order:
                r = one_run(w, args.seconds, domain, Path(tmp), len(runs))
                runs.append(r)
                extra = ''
                if w:
                    extra = (f'  live_view: k {r["decimation"]}, {r["samples_in"]} samples in, '
                             f'{r["points"]} points, {r["lost"]} lost, {r["rrd_mb"]:.1f} MB, '
                             f'CPU {r["view_cpu"]:.1f} s')
                print(f'  {"with   " if w else "without"} live_view: sim {r["rtf"]:6.2f}x real '
                      f'time (diagnostics say {r["rtf_reported"]:.2f}x), load '
                      f'{r["load"]:.2f}, sim CPU {r["sim_cpu"]:.1f} s{extra}', flush=True)
    without = [r['rtf'] for r in runs if not r['with_view']]
    with_ = [r['rtf'] for r in runs if r['with_view']]
    ratio = (sum(with_) / len(with_)) / (sum(without) / len(without))
    print(f'\nsim real-time factor without live_view {sum(without) / len(without):.2f}x, with '
          f'live_view --save {sum(with_) / len(with_):.2f}x: ratio {ratio:.3f} '
          f'(target >= 0.90: {"met" if ratio >= 0.9 else "NOT met"}); {machine()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
