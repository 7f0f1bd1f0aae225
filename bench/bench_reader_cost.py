"""
What one reader in another process costs the sim, timed inside the sim.

    python bench/bench_reader_cost.py                 # 6 rounds of 6 s, three arms
    python bench/bench_reader_cost.py --rounds 10 --seconds 6

The sim's real-time factor varies by 15-25 % from one run to the next on a shared virtual
machine, mostly because its kernel's own speed does (the time per integration step), so a ratio
of real-time factors needs many rounds to resolve a few per cent (bench_live_view.py). This
benchmark measures the cost where it is paid instead. It runs ``SimNode`` in this process, in
fast mode (CB, driver excitation, 2500 Hz, defaults otherwise), and times its ``publish`` calls
and its kernel calls (``Rig.advance``) over ``--seconds`` after a 2 s warm-up, with a reader
process of ``dte_batch``, one of ``dte_bundle``, or none, in a rotated order each round. The
reader is this script with ``--reader TOPIC``, bench_live_view.py's passive reader: best effort,
depth 1000, ``nice 10``, it takes what DDS holds every 20 ms and keeps nothing.

Printed per arm, as means over the rounds: the time per ``publish`` call [us] and the share of
wall time spent in them, the time the sim's thread was off the CPU (1 - thread CPU time / wall
time), the kernel's time per step (the machine's speed, which a reader should not change) and
the real-time factor. Needs the Makefile's environment (AMENT_PREFIX_PATH).
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_live_view import passive_reader  # noqa: E402
from benchlib import machine  # noqa: E402

from gear_rig_sim.common import interface as ifc  # noqa: E402

ARMS = ('none', ifc.DTE_BATCH, ifc.DTE_BUNDLE)


class Timed:
    """Wrap a callable and add up the wall time spent in it."""

    def __init__(self, fn):
        self.fn, self.seconds, self.calls = fn, 0.0, 0

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t
            self.calls += 1


def one_run(arm: str, seconds: float, domain: int) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from gear_rig_sim.nodes.sim_node import SimNode
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    overrides = [Parameter('real_time_factor', value=0.0), Parameter('paused', value=True),
                 Parameter('clutch_config', value='CB'), Parameter('excitation', value='driver'),
                 Parameter('mesh_frequency', value=2500.0)]
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = SimNode(context=ctx, parameter_overrides=overrides)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_for(s, until=lambda: False):
        end = time.monotonic() + s
        while time.monotonic() < end and not until():
            ex.spin_once(timeout_sec=0.05)
    rd = None
    try:
        # started inside the try, so that the finally stops it whatever fails
        if arm != 'none':
            rd = subprocess.Popen([sys.executable, __file__, '--reader', arm], env=env,
                                  stdout=subprocess.DEVNULL)
        if rd is not None:
            spin_for(30, lambda: node.count_subscribers('/' + arm) >= 1)
            assert node.count_subscribers('/' + arm) >= 1, f'the {arm} reader never matched'
            spin_for(1.0)
        kernel = node._rig.advance = Timed(node._rig.advance)
        pubs = [getattr(node, a) for a in vars(node) if a.startswith('_pub_')]
        timed = []
        for pub in pubs:
            pub.publish = Timed(pub.publish)
            timed.append(pub.publish)
        node.set_parameters([Parameter('paused', value=False)])
        spin_for(2.0)
        for t in [kernel, *timed]:
            t.seconds, t.calls = 0.0, 0
        steps0, wall0, cpu0 = node._steps, time.monotonic(), time.thread_time()
        spin_for(seconds)
        wall = time.monotonic() - wall0
        cpu = time.thread_time() - cpu0
        steps = node._steps - steps0
        dt = node._values['dt']
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        if rd is not None:
            rd.send_signal(signal.SIGINT)
            rd.wait(timeout=30)
    pub_s = sum(t.seconds for t in timed)
    pub_n = sum(t.calls for t in timed)
    return {'publish_us': 1e6 * pub_s / max(1, pub_n), 'publish_share': pub_s / wall,
            'off_cpu': 1.0 - cpu / wall, 'step_us': 1e6 * kernel.seconds / max(1, steps),
            'rtf': steps * dt / wall, 'messages_per_s': pub_n / wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--rounds', type=int, default=6)
    ap.add_argument('--seconds', type=float, default=6.0)
    ap.add_argument('--reader', choices=ARMS[1:], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.reader:
        return passive_reader(((args.reader, 'std_msgs.msg', 'Float64MultiArray'),))
    from gear_rig_sim.common.ros_domain import claim_domain_id
    domain, _lock = claim_domain_id()
    print(f'bench_reader_cost: {machine()}; ROS domain {domain}')
    runs = {a: [] for a in ARMS}
    for i in range(args.rounds):
        for arm in ARMS[i % 3:] + ARMS[:i % 3]:
            r = one_run(arm, args.seconds, domain)
            runs[arm].append(r)
            print(f'  {i} reader {arm:10s}: publish {r["publish_us"]:6.1f} us a message '
                  f'({100 * r["publish_share"]:4.1f} % of wall time, {r["messages_per_s"]:.0f}/s),'
                  f' off CPU {100 * r["off_cpu"]:4.1f} %, kernel {r["step_us"]:.3f} us a step, '
                  f'sim {r["rtf"]:.2f}x real time', flush=True)
    print()
    for arm in ARMS:
        m = {k: statistics.mean(r[k] for r in runs[arm]) for k in runs[arm][0]}
        print(f'reader {arm:10s}: publish {m["publish_us"]:6.1f} us a message '
              f'({100 * m["publish_share"]:4.1f} % of wall time), off CPU '
              f'{100 * m["off_cpu"]:4.1f} %, kernel {m["step_us"]:.3f} us a step, sim '
              f'{m["rtf"]:.2f}x real time')
    print(f'{args.rounds} rounds of {args.seconds:g} s; {machine()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
