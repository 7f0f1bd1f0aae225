"""recorder_node: records the rig's topics into a rosbag2-compatible MCAP bag, losing nothing.

Every subscription is ``raw=True``: the serialized CDR bytes go straight into the MCAP writer
(:mod:`gear_rig_sim.bag.writer`); nothing is deserialized on the hot path. Each topic's schema
and type hash come from rosbags' Jazzy typestore (:mod:`gear_rig_sim.bag.msgdefs`).

This module is the ROS side: parameters (the table in :mod:`gear_rig_sim.bag.settings`), topic
discovery and subscriptions, timers and ``/diagnostics``. What is not ROS lives in the bag
layer and is tested there: how a topic's log time is read from its bytes and its drops counted
(:mod:`gear_rig_sim.bag.topics`), the reorder buffer and the bag's time origin
(:mod:`gear_rig_sim.bag.timeline`), and what happens on a full disk or another storage fault
(:class:`gear_rig_sim.bag.writer.StorageFault`). docs/recording.md has the rules.

Exit codes: 0 closed cleanly (SIGINT/SIGTERM), 2 bad input (a parameter, a params file, an
output that cannot be created), 4 a storage fault stopped the recording (summary.json says why).
"""
from __future__ import annotations

import importlib
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from .. import bag as bagmod
from ..bag.msgdefs import first_field_is_time, message_definition, split_type_name, type_hash
from ..bag.qos import qos_dict
from ..bag.settings import PARAMETERS, make_config
from ..bag.summary import LOG_TIME_RULE, write_summary
from ..bag.timeline import LogTimeline
from ..bag.topics import (MODE_CHECKED_STAMP, MODE_DTE_BATCH, MODE_NAMES, MODE_SIM_NOW,
                          MODE_TRUSTED_STAMP, TopicState)

__all__ = ['MODE_CHECKED_STAMP', 'MODE_DTE_BATCH', 'MODE_SIM_NOW', 'MODE_TRUSTED_STAMP',
           'RecorderNode', 'TopicState', 'main']
from ..bag.writer import StorageFault
from ..common.cdr import stamp_ns
from ..common.files import os_error_text
from ..common.interface import CLOCK, DIAGNOSTICS
from ..model.params import ParameterError
from .ros_params import declare_table
from .startup import run_node

NODE_NAME = 'recorder_node'
DRAIN_MAX = 256               # queued messages taken per callback, see _drain_subscription
EXIT_STORAGE_FAULT = 4


def import_message_type(type_name: str):
    """The Python class of 'pkg/msg/Type' (the type support a subscription needs, even a raw
    one); raises ImportError/AttributeError if not installed."""
    pkg, name = split_type_name(type_name)
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def qos_to_dict(qos: QoSProfile) -> dict:
    def duration(d):
        ns = d.nanoseconds
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
    return qos_dict(
        history=qos.history.name.lower(), depth=qos.depth,
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        deadline=duration(qos.deadline), lifespan=duration(qos.lifespan),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=duration(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def subscription_qos(publishers, min_depth: int) -> tuple[QoSProfile, bool]:
    """What ``ros2 bag record`` subscribes with: reliable if every publisher is, transient local
    if every publisher is, depth ``max(min_depth, publisher depths)``; and whether reliable."""
    reliable = all(pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   for pub in publishers)
    latched = all(pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  for pub in publishers)
    depth = max([min_depth] + [pub.qos_profile.depth for pub in publishers])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    ), reliable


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
        self._topics: dict[str, TopicState] = {}
        self._ignored: dict[str, str] = {}       # topic -> reason (unknown type, ...)
        self._warned_missing: set[str] = set()
        self._tolerance_ns = int(p['stamp_tolerance'] * 1e9)
        self._started = time.monotonic()
        self._closed = False
        self._summary = None
        self.fault: StorageFault | None = None   # set once a write fails; the run then ends
        self._not_written = 0                     # messages received but not in the bag
        self._timeline = LogTimeline(self._write, p['reorder_window'])
        self._drain = True
        self._clock_only = None   # /clock kept for timekeeping when not recorded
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

    # ------------------------------------------------------------------ discovery
    def _wanted(self, name: str) -> bool:
        cfg = self._cfg
        if name in cfg.requested:
            return True
        if name in cfg.exclude:
            return False
        if cfg['all_topics']:
            return True
        return any(name.startswith(x) for x in cfg.prefixes)

    def discover(self):
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        if self._closed or self.fault is not None:
            return
        graph = dict(self.get_topic_names_and_types())
        for name, types in graph.items():
            if name in self._topics:
                st = self._topics[name]
                st.single_publisher = self.count_publishers(name) == 1
                continue
            if name in self._ignored or not self._wanted(name):
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            if len(set(types)) > 1:
                self.get_logger().warning(
                    f'topic {name} is published with several types {types}; recording '
                    f'{types[0]} only')
            self._subscribe(name, types[0], publishers)
        if CLOCK not in self._topics and self._clock_only is None and CLOCK in graph:
            # /clock is needed for the log time even when it is not recorded
            from rosgraph_msgs.msg import Clock
            self._clock_only = self.create_subscription(
                Clock, CLOCK, self._on_clock_only, QoSProfile(depth=100), raw=True)
        elapsed = time.monotonic() - self._started
        if elapsed >= self._cfg['no_publisher_warning']:
            for name in self._cfg.requested:
                if (name not in self._topics and name not in self._ignored
                        and name not in self._warned_missing):
                    self._warned_missing.add(name)
                    self.get_logger().warning(
                        f'requested topic {name} has no publisher after {elapsed:.1f} s; still '
                        'recording the others, and it will be recorded if a publisher appears')

    def _schema(self, name, type_name, publishers) -> tuple[str, str]:
        """The schema text and type hash to record ``name`` with ('' text: raw CDR only)."""
        log = self.get_logger()
        offered_hash = str(publishers[0].topic_type_hash) if publishers else ''
        if not offered_hash.startswith('RIHS01_'):
            offered_hash = ''
        try:
            definition, rihs01 = message_definition(type_name), type_hash(type_name)
        except bagmod.BagError as exc:
            log.warning(f'{name}: {exc}; recording it without a schema (readers will get raw '
                        'CDR bytes only)')
            return '', offered_hash
        if offered_hash and offered_hash != rihs01:
            log.warning(f'{name}: the publisher\'s {type_name} (type hash {offered_hash}) is not '
                        f'the ROS 2 Jazzy one ({rihs01}); recording it without a schema (readers '
                        'will get raw CDR bytes only)')
            return '', offered_hash
        return definition, rihs01

    def _subscribe(self, name, type_name, publishers):
        log = self.get_logger()
        try:
            msg_class = import_message_type(type_name)
        except (ImportError, AttributeError, bagmod.BagError) as exc:
            self._ignored[name] = f'unknown type {type_name} ({exc})'
            log.warning(f'not recording {name}: its type {type_name} is not installed here '
                        f'({type(exc).__name__}: {exc}); recording the other topics')
            return
        definition, rihs01 = self._schema(name, type_name, publishers)
        qos, reliable = subscription_qos(publishers, self._cfg['qos_depth'])
        if name == self._cfg.dte_topic and type_name == 'std_msgs/msg/Float64MultiArray':
            mode = MODE_DTE_BATCH
        elif first_field_is_time(type_name):
            mode = MODE_TRUSTED_STAMP if name in self._cfg.trusted else MODE_CHECKED_STAMP
        else:
            mode = MODE_SIM_NOW
        try:
            index = self.bag.add_topic(name, type_name, definition,
                                       [qos_to_dict(pub.qos_profile) for pub in publishers],
                                       rihs01)
        except StorageFault as fault:
            self._storage_failed(fault)
            return
        st = TopicState(name, type_name, index, mode)
        st.single_publisher = len(publishers) == 1
        callback = self._make_callback(st)

        def on_incompatible(event, st=st):
            st.incompatible += 1
            log.warning(f'a publisher on {name} offers QoS incompatible with the recorder '
                        f'(policy {event.last_policy_kind}); its messages are NOT recorded')

        def on_lost(event, st=st):
            st.dds_lost += event.total_count_change
            log.warning(f'{name}: DDS reports {event.total_count_change} lost message(s) '
                        f'({event.total_count} so far)')

        try:
            st.subscription = self.create_subscription(
                msg_class, name, callback, qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=on_incompatible,
                                                           message_lost=on_lost))
        except UnsupportedEventTypeError:
            st.subscription = self.create_subscription(
                msg_class, name, callback, qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=on_incompatible))
        if self._clock_only is not None and name == CLOCK:
            self.destroy_subscription(self._clock_only)
            self._clock_only = None
        self._topics[name] = st
        if st.sim_time_source:
            self._timeline.add_stream(index)      # hold the watermark until it speaks
        log.info(f'recording {name} [{type_name}] ({len(publishers)} publisher(s), '
                 f'{"reliable" if reliable else "best effort"}, depth {qos.depth}, '
                 f'log time: {MODE_NAMES[mode]})')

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
        """Take up to DRAIN_MAX more queued messages of this subscription right away.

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
        """The timeline's output: one message into the bag, unless a storage fault stopped it."""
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
        """Writing failed: the writer has closed what is on disk; stop recording (main exits 4)."""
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
        return [t for t in self._cfg.requested if t not in self._topics]

    def publish_diagnostics(self):
        if self._diag_pub is None or self._closed:
            return
        drops = self.drops
        missing = [t for t in self.missing_topics() if t in self._warned_missing]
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
        """Finish the bag (chunk, index, metadata.yaml) and write summary.json. Idempotent.

        After a storage fault the writer has already closed what is on disk; summary.json then
        says why and what is in the bag (if even it cannot be written, the log says so)."""
        if self._closed:
            return self._summary
        self._closed = True
        for st in self._topics.values():
            if st.subscription is not None:
                self.destroy_subscription(st.subscription)
                st.subscription = None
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
    """The one line a storage fault ends the run with."""
    f, s = node.fault, node._summary or {}
    kept = ('the bag is closed and readable' if f.finished
            else f'run `recover {node.bag_path}` to finish its last file')
    where = ('summary.json has the counts' if 'summary_error' not in s
             else f'summary.json NOT written ({s["summary_error"]})')
    return (f'{NODE_NAME}: error: storage fault: {f}; stopped with {node.bag.message_count} '
            f'messages in the bag ({node._not_written} received but not written); {kept}; '
            f'{where}')


def main(args=None):
    """Run the recorder until SIGINT/SIGTERM (exit 0) or a storage fault (exit 4).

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
