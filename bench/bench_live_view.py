"""
Does live_view slow the rig? The sim's achieved real-time factor with and without it.

    python bench/bench_live_view.py                  # 12 rounds of 6 s runs, fast mode
    python bench/bench_live_view.py --rounds 20 --seconds 6

The installed ``sim_node`` in fast mode (``real_time_factor:=0``, CB, driver excitation, 2500 Hz,
defaults otherwise) runs alone, with a passive reader, and with the installed ``live_view
--save FILE.rrd``, in a rotated order each round so that a drift in the machine's load hits all
three. The passive reader (this script with ``--passive-reader``) subscribes to what live_view
reads, with the same QoS and priority, and only takes the messages: what any subscriber costs
the sim's DDS writers, the floor under live_view's own cost. The measure is the sim's own: sim
time over wall time from its ``/diagnostics`` (``sim_time_s`` of the simulation status against
the wall time each arrives), over ``--seconds`` after a 2 s warm-up; ``real_time_factor_achieved``
of the timing status is reported too, and so is the steal time over the window (CPU time the
hypervisor gave to other machines: a run with seconds of it was disturbed). This process
subscribes to ``/diagnostics`` only. Target: with live_view the factor is at least 90 %
of without (the means over the rounds). The sim alone varies by 10-15 % from one run to the
next on a shared virtual machine, so the ratios come with a 90 % bootstrap interval over the
rounds (fixed seed): a few rounds cannot resolve 10 %. Needs the Makefile's environment
(AMENT_PREFIX_PATH).
"""
from __future__ import annotations

import argparse
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import machine  # noqa: E402

from gear_rig_sim.common import interface as ifc  # noqa: E402


def executable(name):
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / name)


def cpu_seconds(pid: int) -> float:
    try:
        f = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


#: the topics live_view reads from the sim, which the passive reader reads too
READ_TOPICS = ((ifc.DTE_BUNDLE, 'std_msgs.msg', 'Float64MultiArray'),
               (ifc.JOINT_STATES, 'sensor_msgs.msg', 'JointState'),
               (ifc.MESH_STATE, 'sensor_msgs.msg', 'JointState'),
               (ifc.CLUTCH_ENGAGED, 'sensor_msgs.msg', 'JointState'))


def passive_reader(topics=READ_TOPICS) -> int:
    """Read ``topics`` as live_view reads its own (best effort, depth 1000, niced, 20 ms)."""
    import importlib
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    os.nice(10)
    rclpy.init()
    node = rclpy.create_node('_bench_passive_reader')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = []
    for topic, module, name in topics:
        mtype = getattr(importlib.import_module(module), name)
        subs.append((node.create_subscription(mtype, '/' + topic, lambda raw: None, qos,
                                              raw=True), mtype))
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    taken = 0
    while not stop:
        time.sleep(0.02)
        for sub, mtype in subs:
            with sub.handle:
                while sub.handle.take_message(mtype, True) is not None:
                    taken += 1
    print(f'taken {taken}')
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def steal_seconds() -> float:
    """CPU time the hypervisor gave to other machines, summed over this machine's CPUs [s]."""
    try:
        fields = Path('/proc/stat').read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def one_run(arm: str, seconds: float, domain: int, tmp: Path, index: int,
            view_argv=None, steps_per_tick: int = 1000) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    sim = subprocess.Popen([executable('sim_node'), '--ros-args', '-p', 'real_time_factor:=0.0',
                            '-p', 'paused:=true', '-p', 'diagnostics_period:=0.5',
                            '-p', 'clutch_config:=CB', '-p', 'excitation:=driver',
                            '-p', 'mesh_frequency:=2500.0',
                            '-p', f'steps_per_tick:={steps_per_tick}'], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    view = None
    view_log = tmp / f'live_view_{index}.log'
    rrd = tmp / f'live_{index}.rrd'
    with_view = arm != 'alone'
    if arm == 'reader':
        view_argv = [sys.executable, __file__, '--passive-reader']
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
            assert spin_until(lambda: node.count_subscribers(f'/{ifc.DTE_BUNDLE}') >= 1, 30), \
                'live_view never subscribed'
            spin_until(lambda: False, 1.0)          # let the match settle
        fut = params.set_parameters([Parameter('paused', value=False)])
        assert spin_until(fut.done, 10)
        if with_view and not view_argv:
            assert spin_until(lambda: 'receiving /' in view_log.read_text(), 30), \
                view_log.read_text()
        t_start = time.monotonic() + 2.0
        spin_until(lambda: time.monotonic() >= t_start, 10)
        steal0 = steal_seconds()
        spin_until(lambda: time.monotonic() >= t_start + seconds, seconds + 10)
        steal = steal_seconds() - steal0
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
    out = {'arm': arm, 'rtf': rtf,
           'rtf_reported': sum(reported) / len(reported) if reported else float('nan'),
           'load': os.getloadavg()[0], 'sim_cpu': sim_cpu, 'view_cpu': view_cpu,
           'steal': steal}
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


def bootstrap(by_round, num: str, den: str, draws: int = 10000, seed: int = 0):
    """Return the 5 % and 95 % points of mean(num) / mean(den), rounds drawn with replacement."""
    rng = random.Random(seed)
    ratios = []
    for _ in range(draws):
        pick = [rng.choice(by_round) for _ in by_round]
        ratios.append(sum(r[num] for r in pick) / sum(r[den] for r in pick))
    ratios.sort()
    return ratios[int(0.05 * draws)], ratios[int(0.95 * draws) - 1]


ARMS = ('alone', 'reader', 'view')
LABEL = {'alone': 'alone          ', 'reader': 'passive reader ', 'view': 'live_view --save'}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--rounds', type=int, default=12)
    ap.add_argument('--seconds', type=float, default=6.0)
    ap.add_argument('--steps-per-tick', type=int, default=1000,
                    help="the sim's steps_per_tick: dte_batch messages are that many steps each")
    ap.add_argument('--passive-reader', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.passive_reader:
        return passive_reader()
    from gear_rig_sim.common.ros_domain import claim_domain_id
    domain, _lock = claim_domain_id()
    print(f'bench_live_view: {machine()}; ROS domain {domain}; steps_per_tick '
          f'{args.steps_per_tick}')
    runs = []
    with tempfile.TemporaryDirectory(prefix='bench_live_view_') as tmp:
        for i in range(args.rounds):
            for arm in ARMS[i % 3:] + ARMS[:i % 3]:
                r = one_run(arm, args.seconds, domain, Path(tmp), len(runs),
                            steps_per_tick=args.steps_per_tick)
                runs.append(r)
                extra = ''
                if arm == 'view':
                    extra = (f'  live_view: k {r["decimation"]}, {r["samples_in"]} samples in, '
                             f'{r["points"]} points, {r["lost"]} lost, {r["rrd_mb"]:.1f} MB, '
                             f'CPU {r["view_cpu"]:.1f} s')
                elif arm == 'reader':
                    extra = f'  reader CPU {r["view_cpu"]:.1f} s'
                print(f'  {LABEL[arm]}: sim {r["rtf"]:6.2f}x real time (diagnostics say '
                      f'{r["rtf_reported"]:.2f}x), load {r["load"]:.2f}, steal '
                      f'{r["steal"]:.1f} s, sim CPU {r["sim_cpu"]:.1f} s{extra}', flush=True)
    mean = {a: sum(r['rtf'] for r in runs if r['arm'] == a) / args.rounds for a in ARMS}
    ratio = mean['view'] / mean['alone']
    # each round's three runs are minutes apart at most: their ratio is the paired estimate,
    # and its median is not moved by one run that another tenant of the machine slowed down
    by_round = [{r['arm']: r['rtf'] for r in runs[3 * i:3 * i + 3]} for i in range(args.rounds)]
    paired = sorted(r['view'] / r['alone'] for r in by_round)
    print('\nper round, live_view / alone: ' + ', '.join(f'{x:.3f}' for x in paired)
          + f'; median {statistics.median(paired):.3f}')
    spread = {a: (min(r[a] for r in by_round), max(r[a] for r in by_round)) for a in ARMS}
    print('sim alone from {0[0]:.2f}x to {0[1]:.2f}x, with a passive reader {1[0]:.2f}x to '
          '{1[1]:.2f}x, with live_view {2[0]:.2f}x to {2[1]:.2f}x'.format(
              *(spread[a] for a in ARMS)))
    lo, hi = bootstrap(by_round, 'view', 'alone')
    rlo, rhi = bootstrap(by_round, 'reader', 'alone')
    verdict = ('met' if lo >= 0.9 else 'NOT met' if hi < 0.9 else
               'met by the estimate, not resolved by the interval' if ratio >= 0.9 else
               'NOT met by the estimate, not resolved by the interval')
    print(f'sim real-time factor alone {mean["alone"]:.2f}x, with a passive reader '
          f'{mean["reader"]:.2f}x, with live_view --save {mean["view"]:.2f}x: ratio '
          f'{ratio:.3f}, 90 % interval {lo:.3f}-{hi:.3f} (target >= 0.90: {verdict}); passive '
          f'reader / alone {mean["reader"] / mean["alone"]:.3f} ({rlo:.3f}-{rhi:.3f}), '
          f'live_view / passive reader {mean["view"] / mean["reader"]:.3f}; {machine()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
