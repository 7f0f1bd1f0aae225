"""
Recorder throughput: the MCAP write path alone, and recorder_node keeping up with the sim.

1. Write path (no ROS): serialized JointState-sized messages (the sim's joint_states, 4 joints)
   into zstd-chunked MCAP through gear_rig_sim.bag.BagWriter, and through the recorder's own
   per-message path (stamp peek + reorder buffer + write) with the DDS part left out.
   Target: >= 50 k msg/s for the write path.
2. End to end: sim_node (real_time_factor 0, fast mode) and recorder_node as two processes on a
   private ROS domain, for --seconds of wall time. The sim starts paused, is unpaused once the
   recorder is subscribed, and is paused again at the end; the recorder is then stopped with
   SIGINT and its summary.json read. Zero drops means: dte_batch sequence numbers 1..N with no
   gap, N = the sim's tick count, and no DDS loss. Reports msg/s and MB/s written.

Run standalone: python bench/bench_recorder.py [--seconds 15] [--skip-ros]
(make bench runs it through bench/run_all.py; the environment is the Makefile's RIG_ENV.)
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))

from benchlib import machine                     # noqa: E402
from gear_rig_sim import bag as bagmod           # noqa: E402
from gear_rig_sim.bag.msgdefs import message_definition  # noqa: E402
from gear_rig_sim.bag.qos import qos_dict        # noqa: E402
from gear_rig_sim.common import interface as ifc        # noqa: E402


def joint_state_payloads(n_distinct=1000):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    out = []
    for i in range(n_distinct):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 10_000_000, 1_000_000_000)
        m.name = list(ifc.JOINT_NAMES)
        m.position = [1e-5 * i, -0.0099 + 1e-7 * i, -0.0129, -0.0229]
        m.velocity = [0.01 * i, 0.02, 0.03, 0.04]
        m.effort = [150.4, 235.7, 235.7, 150.4]
        out.append(serialize_message(m))
    return out


def bench_write_path(n: int, compression: str = 'zstd') -> dict:
    payloads = joint_state_payloads()
    size = len(payloads[0])
    tmp = Path(tempfile.mkdtemp(prefix='bench_bag_'))
    try:
        w = bagmod.BagWriter(tmp / 'b', compression=compression, chunk_size=1 << 20)
        t = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState',
                        message_definition('sensor_msgs/msg/JointState'),
                        [qos_dict()])
        k = len(payloads)
        t0 = time.perf_counter()
        for i in range(n):
            w.write(t, i * 10_000, payloads[i % k])
        w.close()
        wall = time.perf_counter() - t0
        file_bytes = sum(p.stat().st_size for p in bagmod.mcap_files(tmp / 'b'))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {'messages': n, 'message_bytes': size, 'wall_s': wall, 'msg_per_s': n / wall,
            'payload_MB_per_s': n * size / wall / 1e6, 'file_bytes': file_bytes,
            'compression_ratio': n * size / file_bytes}


def bench_callback_path(n: int) -> dict:
    """
    Time the recorder's per-message work after rclpy hands over the bytes.

    No DDS, no executor.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from gear_rig_sim.nodes.recorder_node import RecorderNode
    payloads = joint_state_payloads()
    tmp = Path(tempfile.mkdtemp(prefix='bench_rec_'))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    try:
        node = RecorderNode(context=ctx, parameter_overrides=[
            Parameter('output', value=str(tmp / 'b')), Parameter('topics', value=['/none']),
            Parameter('topic_prefixes', value=['']), Parameter('diagnostics_period', value=0.0)])
        index = node.bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState',
                                   message_definition('sensor_msgs/msg/JointState'))
        from gear_rig_sim.nodes.recorder_node import MODE_TRUSTED_STAMP, TopicState
        st = TopicState('/joint_states', 'sensor_msgs/msg/JointState', index, MODE_TRUSTED_STAMP)
        node._timeline.add_stream(index)
        cb = node._make_callback(st)
        k = len(payloads)
        t0 = time.perf_counter()
        for i in range(n):
            cb(payloads[i % k], {'publication_sequence_number': i + 1})
        node.close()
        wall = time.perf_counter() - t0
        node.destroy_node()
    finally:
        ctx.try_shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    return {'messages': n, 'wall_s': wall, 'msg_per_s': n / wall}


def rss_mb(pid: int, field: str = 'VmRSS') -> float | None:
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith(field):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def bench_end_to_end(seconds: float, env: dict, keep: str | None = None,
                     real_time_factor: float = 0.0, rss_every: float = 5.0) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from diagnostic_msgs.msg import DiagnosticArray
    from helpers import spin_until
    from helpers import installed_executable

    domain = int(env.get('ROS_DOMAIN_ID', '98'))
    tmp = Path(tempfile.mkdtemp(prefix='bench_e2e_'))
    out = tmp / 'bag'
    rec_log = open(tmp / 'recorder.log', 'w')
    sim_log = open(tmp / 'sim.log', 'w')
    recorder = subprocess.Popen(
        [str(installed_executable('recorder_node')), '--ros-args', '-p', f'output:={out}',
         '-p', 'diagnostics_period:=0.5'], env=env, stdout=rec_log, stderr=subprocess.STDOUT)
    sim = subprocess.Popen(
        [str(installed_executable('sim_node')), '--ros-args',
         '-p', f'real_time_factor:={real_time_factor}',
         '-p', 'paused:=true', '-p', 'clutch_config:=CB', '-p', 'excitation:=driver',
         '-p', 'diagnostics_period:=0.5'], env=env, stdout=sim_log, stderr=subprocess.STDOUT)
    from rclpy.signals import SignalHandlerOptions
    ctx = Context()
    # Python's own SIGINT handling, so Ctrl-C reaches the finally below and stops the children
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    status = {}

    def on_diag(msg):
        for s in msg.status:
            if s.name.startswith('recorder_node'):
                status.clear()
                status.update({kv.key: kv.value for kv in s.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    params = AsyncParameterClient(node, 'sim_node')
    result = {}
    try:
        topics = [f'/{t}' for t in (ifc.JOINT_STATES, ifc.MESH_STATE, ifc.CLUTCH_STATES,
                                    ifc.CLUTCH_ENGAGED, ifc.DTE_BATCH)] + ['/clock']
        ok = spin_until(ex, lambda: params.services_are_ready()
                        and all(f'messages {t}' in status for t in topics), 30.0)
        if not ok:
            raise RuntimeError(f'recorder never subscribed everything: {status}\n'
                               + (tmp / 'recorder.log').read_text())
        fut = params.set_parameters([Parameter('paused', value=False)])
        if not spin_until(ex, fut.done, 30.0) or not fut.result().results[0].successful:
            raise RuntimeError('could not unpause the sim')
        print('  recorder subscribed; sim running', flush=True)
        t0 = time.monotonic()
        rss_samples = []              # (wall s, recorder RSS MB, messages recorded)
        next_rss = t0
        while time.monotonic() - t0 < seconds:
            ex.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if now >= next_rss:
                rss_samples.append((round(now - t0, 1), rss_mb(recorder.pid),
                                    int(status.get('messages', 0))))
                next_rss += rss_every
        fut = params.set_parameters([Parameter('paused', value=True)])
        if not spin_until(ex, fut.done, 30.0) or not fut.result().results[0].successful:
            raise RuntimeError('could not pause the sim')
        sim_wall = time.monotonic() - t0
        print(f'  sim paused after {sim_wall:.1f} s; waiting for the recorder to catch up',
              flush=True)
        # wait until the recorder has taken everything (its count stops moving)
        last, still = -1, 0
        catch_up = time.monotonic()
        while still < 3 and time.monotonic() - catch_up < 120:
            spin_until(ex, lambda: False, 0.5)
            # (the total keeps moving: /diagnostics itself is recorded)
            n = sum(int(v) for k, v in status.items()
                    if k.startswith('messages /') and k != 'messages /diagnostics')
            still = still + 1 if n == last else 0
            last = n
        peak = rss_mb(recorder.pid, 'VmHWM')
        print(f'  recorder caught up {time.monotonic() - catch_up:.1f} s after the pause',
              flush=True)
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=30)
        summary = json.loads((out / 'summary.json').read_text())
        dte = summary['topics'][f'/{ifc.DTE_BATCH}']
        ticks = dte['sequence']['last']
        result = {
            'sim_wall_s': sim_wall,
            'ticks': ticks,
            'sim_seconds': summary['end_time_s'],
            'real_time_factor_achieved': summary['end_time_s'] / sim_wall,
            'messages': summary['message_count'],
            'payload_MB': summary['payload_bytes'] / 1e6,
            'file_MB': summary['file_bytes'] / 1e6,
            'msg_per_s': summary['message_count'] / sim_wall,
            'MB_per_s': summary['payload_bytes'] / sim_wall / 1e6,
            'dropped': summary['dropped'],
            'sequence': dte['sequence'],
            'per_topic': {k: v['messages'] for k, v in summary['topics'].items()},
            'drops_per_topic': {k: {'dropped': v['dropped'], 'dds_lost': v['dds_lost'],
                                    'dds_sequence_gaps': v['dds_sequence_gaps']}
                                for k, v in summary['topics'].items() if v['dropped']},
            'recorder_peak_rss_MB': peak,
            'rss_samples': rss_samples,
            'log_time_clamped': summary['log_time_clamped'],
            'real_time_factor_set': real_time_factor,
        }
    finally:
        for p in (sim, recorder):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        if keep:
            shutil.rmtree(keep, ignore_errors=True)
            shutil.copytree(tmp, keep)
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--messages', type=int, default=300_000, help='write-path messages')
    ap.add_argument('--seconds', type=float, default=15.0, help='end-to-end wall seconds')
    ap.add_argument('--skip-ros', action='store_true', help='only the write path')
    ap.add_argument('--json', help='also write the results here')
    ap.add_argument('--keep', help='copy the end-to-end bag and logs to this directory')
    args = ap.parse_args(argv)
    print(f'machine: {machine()}', flush=True)
    if 'ROS_DOMAIN_ID' not in os.environ:
        # the same exclusive per-machine claim the pytest sessions use (held until exit)
        from gear_rig_sim.common.ros_domain import claim_domain_id
        domain, _lock = claim_domain_id()
        globals()['_domain_lock'] = _lock
        os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    results = {}
    for comp in ('zstd', 'lz4', 'none'):
        r = bench_write_path(args.messages, comp)
        results[f'write_path_{comp}'] = r
        print(f'write path ({comp}, 1 MiB chunks): {r["msg_per_s"] / 1e3:.1f} k msg/s of '
              f'{r["message_bytes"]} B JointState, {r["payload_MB_per_s"]:.1f} MB/s, '
              f'file {r["file_bytes"] / 1e6:.2f} MB (x{r["compression_ratio"]:.1f})', flush=True)
    r = bench_callback_path(args.messages // 2)
    results['callback_path'] = r
    print(f'recorder callback path (peek + reorder + write, no DDS): '
          f'{r["msg_per_s"] / 1e3:.1f} k msg/s')
    ok = results['write_path_zstd']['msg_per_s'] >= 50_000
    print(f'target >= 50 k msg/s (zstd write path): {"met" if ok else "MISSED"}')
    if not args.skip_ros:
        env = dict(os.environ)
        r = bench_end_to_end(args.seconds, env, args.keep)
        results['end_to_end'] = r
        print(f'end to end ({args.seconds:g} s wall, sim fast mode CB + driver excitation): '
              f'{r["ticks"]} ticks = {r["sim_seconds"]:.2f} s sim '
              f'(x{r["real_time_factor_achieved"]:.1f} real time); recorder wrote '
              f'{r["messages"]} messages, {r["msg_per_s"]:.0f} msg/s, {r["MB_per_s"]:.2f} MB/s '
              f'payload ({r["file_MB"]:.1f} MB on disk); dropped {r["dropped"]}; dte_batch '
              f'sequence {r["sequence"]}; recorder peak RSS {r["recorder_peak_rss_MB"]} MB')
        print(f'  per topic: {r["per_topic"]}')
        if r['drops_per_topic']:
            print(f'  drops: {r["drops_per_topic"]}')
        ok = ok and r['dropped'] == 0 and r['sequence']['gaps'] == 0 and \
            r['sequence']['first'] == 1
        print(f'zero drops: {"yes" if r["dropped"] == 0 and r["sequence"]["gaps"] == 0 else "NO"}')
    print(f'bench peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB')
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
