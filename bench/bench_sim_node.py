"""
sim_node throughput and timing, with the sim in its own process and this one subscribing.

    python bench/bench_sim_node.py               # fast mode 15 s, real time 60 s
    python bench/bench_sim_node.py --fast-seconds 5 --realtime-seconds 10

1. Fast mode (real_time_factor 0): every topic published, this process subscribed to all of
   them. Reports the achieved real-time factor and steps/s (sim time over wall time, from the
   dte_batch headers), the kernel alone on the same configuration in this process for the
   ratio, and whether any dte_batch sequence number was missed. Target: >= 20x real time at
   dt = 1e-5 (2.0e6 steps/s).
2. Real time (real_time_factor 1): tick overruns over the run, read from /diagnostics.
   Target: < 1 % of ticks.
Needs the Makefile's environment (AMENT_PREFIX_PATH): `make bench` or run_all.py under it.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def kernel_steps_per_s(values, seconds=2.0):
    from gear_rig_sim.model import GearPair
    from gear_rig_sim.model.rig import Rig
    g = GearPair.from_values(values)
    rig = Rig(g)
    buf = np.empty(1000)
    rig.run(1000, dte_out=buf)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        rig.run(1000, dte_out=buf)
        n += 1000
    return n / (time.perf_counter() - t0)


def sim_executable():
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / 'sim_node')


def run(seconds, rtf, extra, domain):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from gear_rig_sim.common import interface as ifc
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    args = [sim_executable(), '--ros-args', '-p', f'real_time_factor:={rtf}',
            '-p', 'diagnostics_period:=1.0'] + sum((['-p', e] for e in extra), [])
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    counts = {}
    heads = []
    diags = []

    def counter(topic):
        def cb(msg):
            counts[topic] = counts.get(topic, 0) + 1
        return cb

    def on_batch(msg):
        counts[ifc.DTE_BATCH] = counts.get(ifc.DTE_BATCH, 0) + 1
        heads.append((time.monotonic(), msg.data[ifc.H_SEQUENCE], msg.data[ifc.H_FIRST_TIME]))

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Float64MultiArray, ifc.DTE_BATCH, on_batch, qos)
    for t in (ifc.JOINT_STATES, ifc.MESH_STATE, ifc.CLUTCH_STATES, ifc.CLUTCH_ENGAGED):
        node.create_subscription(JointState, t, counter(t), qos)
    node.create_subscription(Clock, ifc.CLOCK, counter(ifc.CLOCK), qos)
    node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, diags.append, qos)
    try:
        t_end = time.monotonic() + 20
        while not heads and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        t_start = time.monotonic()
        while time.monotonic() - t_start < seconds:
            ex.spin_once(timeout_sec=0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    arr = np.array(heads)
    seq = arr[:, 1]
    missed = int((seq[-1] - seq[0] + 1) - len(seq))
    sel = arr[:, 0] >= arr[0, 0] + 1.0           # skip the first second (discovery, warm-up)
    a = arr[sel]
    rtf_achieved = (a[-1, 2] - a[0, 2]) / (a[-1, 0] - a[0, 0])
    overruns = ticks = None
    for d in reversed(diags):
        for s in d.status:
            if s.name.endswith('timing'):
                vals = {kv.key: kv.value for kv in s.values}
                overruns = int(vals['tick_overruns_total'])
        for s in d.status:
            if s.name.endswith('simulation'):
                ticks = int({kv.key: kv.value for kv in s.values}['tick'])
        if overruns is not None and ticks is not None:
            break
    return {'rtf': rtf_achieved, 'missed': missed, 'batches': len(seq), 'counts': counts,
            'overruns': overruns, 'ticks': ticks, 'wall': seconds}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--fast-seconds', type=float, default=15.0)
    ap.add_argument('--realtime-seconds', type=float, default=60.0)
    ap.add_argument('--domain', type=int, default=77)
    ap.add_argument('--config', default='CB', help='clutch_config for the run')
    args = ap.parse_args(argv)
    extra = [f'clutch_config:={args.config}', 'excitation:=driver', 'mesh_frequency:=2500.0']
    values = dict(clutch_config=args.config, excitation='driver', mesh_frequency=2500.0)
    k = kernel_steps_per_s(values)
    fast = run(args.fast_seconds, 0.0, extra, args.domain)
    print(f'\nsim_node fast mode ({args.config}, driver excitation, 2500 Hz, dt 1e-5, '
          f'ticks of 1000 steps), subscriber in another process, {args.fast_seconds:g} s:')
    print(f'  achieved real-time factor   {fast["rtf"]:8.1f} x   (target >= 20 x)')
    print(f'  steps/s through ROS         {fast["rtf"] * 1e5:10.3g}')
    print(f'  kernel alone, this process  {k:10.3g} steps/s  (ROS/kernel = '
          f'{fast["rtf"] * 1e5 / k:.2f})')
    print(f'  dte_batch received {fast["batches"]}, missed {fast["missed"]}')
    for t, n in sorted(fast['counts'].items()):
        print(f'    {t:16s} {n:8d} msgs  {n / args.fast_seconds:8.0f} msg/s')
    if args.realtime_seconds > 0:
        rt = run(args.realtime_seconds, 1.0, extra, args.domain)
        frac = rt['overruns'] / max(rt['ticks'] or 1, 1)
        print(f'\nsim_node at real time, {args.realtime_seconds:g} s: achieved '
              f'{rt["rtf"]:.4f} x, tick overruns {rt["overruns"]} of {rt["ticks"]} ticks '
              f'= {100 * frac:.3f} %  (target < 1 %), dte_batch missed {rt["missed"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
