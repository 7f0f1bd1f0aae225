"""
recorder_node: records the rig's topics into a rosbag2-compatible MCAP bag, losing nothing.

Every subscription is ``raw=True``: the serialized CDR bytes go straight into the MCAP writer
(:mod:`gear_rig_sim.bag.writer`); nothing is deserialized on the hot path. Each topic's schema
and type hash come from rosbags' Jazzy typestore (:mod:`gear_rig_sim.bag.msgdefs`).

This module is the ROS side: parameters (the table in :mod:`gear_rig_sim.bag.settings`), timers,
the hot path and ``/diagnostics``; topic discovery and the subscriptions are
:mod:`.recorder_topics`. What is not ROS lives in the bag
layer and is tested there: how a topic's log time is read from its bytes and its drops counted
(:mod:`gear_rig_sim.bag.topics`), the reorder buffer and the bag's time origin
(:mod:`gear_rig_sim.bag.timeline`), and what happens on a full disk or another storage fault
(:class:`gear_rig_sim.bag.writer.StorageFault`). docs/recording.md has the rules.

Exit codes: 0 closed cleanly (SIGINT/SIGTERM), 2 bad input (a parameter, a params file, an
output that cannot be created), 4 a storage fault stopped the recording (summary.json says why).
"""
from __future__ import annotations

import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from .. import bag as bagmod
from ..bag.settings import PARAMETERS, make_config
from ..bag.summary import LOG_TIME_RULE, write_summary
from ..bag.timeline import LogTimeline
from ..bag.topics import (MODE_CHECKED_STAMP, MODE_DTE_BATCH, MODE_SIM_NOW, MODE_TRUSTED_STAMP,
                          TopicState)
from ..bag.writer import StorageFault
from ..common.cdr import stamp_ns
from ..common.files import os_error_text
from ..common.interface import DIAGNOSTICS
from ..model.params import ParameterError
from .recorder_topics import TopicSubscriptions, import_message_type, qos_to_dict
from .ros_params import declare_table
from .startup import run_node

__all__ = ['MODE_CHECKED_STAMP', 'MODE_DTE_BATCH', 'MODE_SIM_NOW', 'MODE_TRUSTED_STAMP',
           'RecorderNode', 'TopicState', 'import_message_type', 'main', 'qos_to_dict']

NODE_NAME = 'recorder_node'
DRAIN_MAX = 256               # queued messages taken per callback, see _drain_subscription
EXIT_STORAGE_FAULT = 4


class RecorderNode(Node):
    """Records the configured topics into a bag; :meth:`close` finishes it."""

    def __init__(self, **kwargs):
        kwargs.setdefault('node_name', NODE_NAME)
        super().__init__(**kwargs)
        # values from --params-file or -p are checked against the table before rclpy sees them
        self._cfg = cfg = make_config(declare_table(self, PARAMETERS))
        p = cfg.values
        self.bag_path = cfg.bag_path
        try:
            self.bag = bagmod.BagWriter(
                self.bag_path, compression=p['compression'], chunk_size=p['chunk_size'],
                max_bag_size=p['max_bag_size'], max_bag_duration=p['max_bag_duration'],
                custom_data={'recorder': 'gear_rig_sim recorder_node',
                             'log_time': 'sim time (see docs/recording.md)'})
        except bagmod.BagError as exc:
            raise ParameterError('output', str(exc)) from None
        self._tolerance_ns = int(p['stamp_tolerance'] * 1e9)
        self._closed = False
        self._summary = None
        self.fault: StorageFault | None = None   # set once a write fails; the run then ends
        self._not_written = 0                     # messages received but not in the bag
        self._timeline = LogTimeline(self._write, p['reorder_window'])
        self._drain = True
        self._subs = TopicSubscriptions(
            self, cfg, self.bag, make_callback=self._make_callback, on_clock=self._on_clock_only,
            on_stream=self._timeline.add_stream, on_fault=self._storage_failed)
        self._topics = self._subs.topics
        self._ignored = self._subs.ignored
        self._diag_pub = None
        if p['diagnostics_period'] > 0:
            self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
            self.create_timer(p['diagnostics_period'], self.publish_diagnostics)
        self.create_timer(p['discovery_period'], self.discover)
        if p['chunk_interval'] > 0:
            self.create_timer(p['chunk_interval'], self._flush)
        self.create_timer(max(p['reorder_window'] / 2, 0.01), self._on_release_timer)
        self.get_logger().info(
            f'recording into {self.bag_path} ({p["compression"]}, chunk {p["chunk_size"]} B): '
            f'{", ".join(cfg.requested)}'
            + (f', any topic under {", ".join(cfg.prefixes)}' if cfg.prefixes else '')
            + (', and every other discovered topic' if p['all_topics'] else ''))
        self.discover()

    def discover(self):
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        if not self._closed and self.fault is None:
            self._subs.discover()

    # ------------------------------------------------------------------ hot path
    def _on_clock_only(self, data):
        t = stamp_ns(data)
        if t is not None:
            self._timeline.observe(t)

    def _make_callback(self, st: TopicState):
        timeline = self._timeline
        sim_source = st.sim_time_source
        log = self.get_logger()

        def callback(data, info):
            process(data, info)
            if self._drain:
                self._drain_subscription(st, process)

        def process(data, info):
            t, warning = st.time_of(data, timeline.sim_now, self._tolerance_ns)
            if warning:
                log.warning(warning)
            pub_seq = info['publication_sequence_number'] or 0
            st.count_message(len(data), pub_seq)
            if self.fault is not None:
                self._not_written += 1
                return
            if sim_source and t is not None:
                timeline.observe(t)
                timeline.push(st.index, t, data, pub_seq, stream=st.index)
            else:
                timeline.push(st.index, t, data, pub_seq)

        return callback

    def _drain_subscription(self, st: TopicState, process):
        """
        Take up to DRAIN_MAX more queued messages of this subscription right away.

        The executor spends far more per message (rebuilding and waiting on its wait set) than
        the recording itself; taking the backlog here, the way the executor takes one message,
        keeps the recorder ahead of the fast-mode sim. Uses rclpy's subscription handle
        (``take_message``, as rclpy's executors do); if that is unavailable, draining is off.
        """
        sub = st.subscription
        if sub is None:
            return
        try:
            with sub.handle:
                take = sub.handle.take_message
                msg_type = sub.msg_type
                for _ in range(DRAIN_MAX):
                    taken = take(msg_type, True)
                    if taken is None:
                        break
                    process(taken[0], taken[1])
        except AttributeError:
            self._drain = False
            self.get_logger().warning('rclpy has no Subscription.handle.take_message here; '
                                      'taking one message per executor round')

    def _write(self, index, log_time, data, publish_time, sequence):
        """Write one message of the timeline into the bag, unless a storage fault stopped it."""
        if self.fault is not None:
            self._not_written += 1
            return
        try:
            self.bag.write(index, log_time, data, publish_time, sequence)
        except StorageFault as fault:
            self._not_written += 1
            self._storage_failed(fault)

    def _flush(self):
        if self.fault is None and not self._closed:
            try:
                self.bag.flush()
            except StorageFault as fault:
                self._storage_failed(fault)

    def _storage_failed(self, fault: StorageFault):
        """Write failed: the writer has closed what is on disk; stop recording (main exits 4)."""
        if self.fault is not None:
            return
        self.fault = fault
        self._not_written += fault.lost + self._timeline.drop_buffered()
        self.get_logger().error(
            f'storage fault, recording stopped: {fault}; '
            + ('the bag is closed and readable' if fault.finished else
               f'the last file needs `recover {self.bag_path}`'))

    def _on_release_timer(self):
        if not self._closed and self.fault is None:
            self._timeline.release()

    # ------------------------------------------------------------------ status
    @property
    def message_count(self) -> int:
        return sum(st.count for st in self._topics.values())

    @property
    def drops(self) -> int:
        return sum(st.drops for st in self._topics.values())

    @property
    def topics(self) -> dict:
        return self._topics

    @property
    def ignored_topics(self) -> dict:
        return dict(self._ignored)

    def missing_topics(self) -> list:
        return self._subs.missing()

    def publish_diagnostics(self):
        if self._diag_pub is None or self._closed:
            return
        drops = self.drops
        missing = [t for t in self.missing_topics() if t in self._subs.warned_missing]
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: recording'
        status.hardware_id = str(self.bag_path)
        if self.fault is not None:
            status.level = DiagnosticStatus.ERROR
            status.message = f'storage fault: {self.fault.reason}'
        elif drops:
            status.level = DiagnosticStatus.WARN
            status.message = f'{drops} message(s) DROPPED'
        elif missing or self._ignored:
            status.level = DiagnosticStatus.WARN
            status.message = ('not recording: '
                              + ', '.join(missing + sorted(self._ignored)))
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'recording {len(self._topics)} topics'
        tl = self._timeline
        values = [('messages', self.message_count), ('dropped', drops),
                  ('bytes_on_disk', self.bag.bytes_on_disk), ('files', len(self.bag.files)),
                  ('sim_time', f'{tl.last_log / 1e9:.6f}'),
                  ('log_time_clamped', tl.clamped),
                  ('reorder_buffered', tl.buffered),
                  ('chunk_pending', self.bag.pending_messages)]
        for st in self._topics.values():
            values.append((f'messages {st.name}', st.count))
            if st.drops:
                values.append((f'dropped {st.name}', st.drops))
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        msg = DiagnosticArray()
        now = tl.sim_now or 0
        msg.header.stamp.sec = now // 1_000_000_000
        msg.header.stamp.nanosec = now % 1_000_000_000
        msg.status = [status]
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ close
    def summary(self) -> dict:
        tl = self._timeline
        wall = (time.monotonic() - tl.first_wall) if tl.first_wall else 0.0
        files = self.bag.files
        start = min((f.start for f in files if f.start is not None), default=0)
        end = max((f.end for f in files if f.end is not None), default=0)
        payload = sum(st.bytes for st in self._topics.values())
        n = self.message_count
        in_bag = {t.name: t.message_count for t in self.bag.topics}
        topics = {}
        for name, st in self._topics.items():
            topics[name] = st.as_dict()
            topics[name]['in_bag'] = in_bag.get(name, 0)
        s = {
            'bag': str(self.bag_path),
            'closed_cleanly': self.bag.closed and self.fault is None,
            'files': [f.path for f in files],
            'file_bytes': self.bag.bytes_on_disk,
            'message_count': n,
            'messages_in_bag': self.bag.message_count,
            'payload_bytes': payload,
            'start_time_s': start / 1e9,
            'end_time_s': end / 1e9,
            'duration_s': (end - start) / 1e9,
            'wall_time_s': round(wall, 3),
            'messages_per_s_wall': round(n / wall, 1) if wall > 0 else None,
            'mb_per_s_wall': round(payload / wall / 1e6, 3) if wall > 0 else None,
            'dropped': self.drops,
            'log_time_clamped': tl.clamped,
            'log_time_raised_to_origin': tl.raised_to_origin,
            'topics': topics,
            'missing_topics': self.missing_topics(),
            'ignored_topics': dict(self._ignored),
            'log_time_rule': LOG_TIME_RULE,
            'parameters': dict(self._cfg.values),
        }
        if self.fault is not None:
            s['storage_fault'] = dict(self.fault.as_dict(), messages_not_written=self._not_written)
        return s

    def close(self) -> dict:
        """
        Finish the bag (chunk, index, metadata.yaml) and write summary.json. Idempotent.

        After a storage fault the writer has already closed what is on disk; summary.json then
        says why and what is in the bag (if even it cannot be written, the log says so).
        """
        if self._closed:
            return self._summary
        self._closed = True
        self._subs.close()
        if self.fault is None:
            self._timeline.release(everything=True)
        if self.fault is None:
            try:
                self.bag.close()
            except StorageFault as fault:
                self._storage_failed(fault)
        self._summary = s = self.summary()
        log = self.get_logger()
        try:
            write_summary(self.bag_path, s)
        except OSError as exc:
            s['summary_error'] = os_error_text(exc)
            log.error(f'could not write {self.bag_path}/summary.json: {os_error_text(exc)}')
        counts = ', '.join(f'{k} {v["in_bag"]}' for k, v in s['topics'].items())
        log.info(
            f'closed {self.bag_path}: {s["messages_in_bag"]} messages ({counts}), '
            f'{s["file_bytes"] / 1e6:.2f} MB in {len(s["files"])} file(s), '
            f'{s["duration_s"]:.3f} s of sim time, {s["dropped"]} dropped')
        if s['dropped']:
            log.warning(f'{s["dropped"]} message(s) were DROPPED; see summary.json')
        return s

    def destroy_node(self):
        self.close()          # a bag is never left open, whatever ended the node
        super().destroy_node()


def drain(executor, node: RecorderNode, max_seconds=1.0):
    """Take what is still queued after a stop request, until a few idle rounds in a row."""
    deadline = time.monotonic() + max_seconds
    idle = 0
    while idle < 5 and time.monotonic() < deadline:
        before = node.message_count
        executor.spin_once(timeout_sec=0.02)
        idle = idle + 1 if node.message_count == before else 0


def fault_line(node: RecorderNode) -> str:
    """Return the one line a storage fault ends the run with."""
    f, s = node.fault, node._summary or {}
    kept = ('the bag is closed and readable' if f.finished
            else f'run `recover {node.bag_path}` to finish its last file')
    where = ('summary.json has the counts' if 'summary_error' not in s
             else f'summary.json NOT written ({s["summary_error"]})')
    return (f'{NODE_NAME}: error: storage fault: {f}; stopped with {node.bag.message_count} '
            f'messages in the bag ({node._not_written} received but not written); {kept}; '
            f'{where}')


def main(args=None):
    """
    Run the recorder until SIGINT/SIGTERM (exit 0) or a storage fault (exit 4).

    rclpy's own signal handlers are not installed (``startup.run_node``): SIGINT and SIGTERM
    only set a flag; the loop then drains the queues and closes the bag (index, metadata.yaml,
    summary.json). SIGXFSZ is ignored, so a write beyond a file-size limit (``ulimit -f``)
    fails with EFBIG and is handled as a storage fault instead of killing the process.
    """
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    def finish(node: RecorderNode, signalled, executor):
        if node.fault is None:
            drain(executor, node)
        node.close()
        if node.fault is not None:
            print(fault_line(node), file=sys.stderr)
            return EXIT_STORAGE_FAULT
        return 0

    return run_node(NODE_NAME, NODE_NAME, RecorderNode, args,
                    done=lambda node: node.fault is not None, finish=finish)


if __name__ == '__main__':
    sys.exit(main())
