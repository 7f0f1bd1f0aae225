"""recorder_node: records the rig's topics into a rosbag2-compatible MCAP bag, losing nothing.

Every subscription is ``raw=True``: the serialized CDR bytes go straight into the MCAP writer
(:mod:`gear_rig_sim.bag.writer`); nothing is deserialized on the hot path. Each topic's schema
and type hash come from rosbags' Jazzy typestore (:mod:`gear_rig_sim.bag.msgdefs`). The few fields
the recorder needs (stamps, the dte_batch sequence number) are read from the bytes
(:mod:`gear_rig_sim.common.cdr`).

Log time is sim time (docs/recording.md):

1. ``/clock`` and the rig topics stamped with a Header (joint_states, mesh_state,
   clutch_states, clutch_engaged): their stamp. These advance the recorder's sim time.
2. ``dte_batch``: the sim time of its last sample, ``H_FIRST_TIME + (n-1) * H_DT`` (the tick's
   end, which the other rig topics of that tick are stamped with). It advances the sim time too.
3. Any other message whose first field is a Header or Time (``/diagnostics``, ...): its stamp,
   unless that is more than ``stamp_tolerance`` s ahead of the recorder's sim time (a wall-clock
   stamp from a node without ``use_sim_time``); then the recorder's sim time.
4. Everything else (sweep results, ...): the recorder's sim time (the latest of 1 and 2).
5. Messages wait ``reorder_window`` in a reorder buffer and for the sim-time watermark (see
   :meth:`RecorderNode._enqueue`), so they are written in time order with their stamps intact;
   one that still comes too late is clamped to the last written time, so the file is always in
   log-time order. The message's own time (before clamping) is its MCAP ``publish_time``.

Drops: the ``dte_batch`` header carries a sequence number (+1 per tick); a jump is a gap and its
size is counted as dropped batches. DDS's own lost-sample events, and gaps in the DDS publication
sequence numbers on topics that have exactly one publisher, count too; a topic's drops are the
largest of these counts (they can see the same loss twice). Drops are published on
``/diagnostics`` and written to ``summary.json`` on close.
"""
from __future__ import annotations

import heapq
import importlib
import itertools
import posixpath
import signal
import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions

from .. import bag as bagmod
from ..bag.msgdefs import first_field_is_time, message_definition, split_type_name, type_hash
from ..bag.qos import qos_dict
from ..bag.summary import LOG_TIME_RULE, write_summary
from ..common.cdr import dte_batch_peek, stamp_ns
from ..common.interface import (CLOCK, CLUTCH_ENGAGED, CLUTCH_STATES, DIAGNOSTICS, DTE_BATCH,
                                JOINT_STATES, MESH_STATE, SWEEP_ODTE, SWEEP_POINT,
                                SWEEP_SUMMARY)

NODE_NAME = 'recorder_node'
RIG_TOPICS = (JOINT_STATES, MESH_STATE, CLUTCH_STATES, CLUTCH_ENGAGED, DTE_BATCH)
# the namespace all the sweep's result topics are under: '/sweep/'
DEFAULT_PREFIXES = ('/' + posixpath.commonpath([SWEEP_ODTE, SWEEP_POINT, SWEEP_SUMMARY]) + '/',)
DEFAULT_EXCLUDE = ('/rosout', '/parameter_events')
MAX_BUFFERED = 200_000        # messages held for reordering at most (bounds memory)
DRAIN_MAX = 256               # queued messages taken per callback, see _drain_subscription

# how a topic's log time is found (see the module docstring)
MODE_TRUSTED_STAMP, MODE_DTE_BATCH, MODE_CHECKED_STAMP, MODE_SIM_NOW = range(4)
MODE_NAMES = ('stamp (sim source)', 'dte_batch last sample', 'stamp if sim time', 'latest sim time')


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


def _descriptor(description, type_, *, read_only=True, floating=None, integer=None,
                constraints=''):
    d = ParameterDescriptor(description=description, type=type_, read_only=read_only,
                            additional_constraints=constraints)
    if floating is not None:
        d.floating_point_range = [FloatingPointRange(from_value=floating[0], to_value=floating[1],
                                                     step=0.0)]
    if integer is not None:
        d.integer_range = [IntegerRange(from_value=integer[0], to_value=integer[1], step=0)]
    return d


# name, default, descriptor. Everything is read once at start (read-only).
PARAMETERS = (
    ('output', '', _descriptor(
        'Bag directory to create (must not exist). Empty: rosbag2_YYYY_MM_DD-HH_MM_SS in the '
        'working directory', ParameterType.PARAMETER_STRING)),
    ('topics', [''], _descriptor(
        'Topics to record (absolute names, or relative to sim_namespace). Empty: the rig '
        'topics (joint_states, mesh_state, clutch_states, clutch_engaged, dte_batch), /clock '
        'and /diagnostics', ParameterType.PARAMETER_STRING_ARRAY)),
    ('topic_prefixes', list(DEFAULT_PREFIXES), _descriptor(
        'Also record every discovered topic whose name starts with one of these (the sweep '
        "results). [''] records none", ParameterType.PARAMETER_STRING_ARRAY)),
    ('all_topics', False, _descriptor(
        'Record every topic discovered on the graph (except exclude_topics)',
        ParameterType.PARAMETER_BOOL)),
    ('exclude_topics', list(DEFAULT_EXCLUDE), _descriptor(
        'Topics never recorded by topic_prefixes or all_topics',
        ParameterType.PARAMETER_STRING_ARRAY)),
    ('sim_namespace', '', _descriptor(
        "Namespace of the sim node whose topics are recorded ('' = root)",
        ParameterType.PARAMETER_STRING)),
    ('compression', 'zstd', _descriptor(
        'MCAP chunk compression', ParameterType.PARAMETER_STRING,
        constraints='one of: zstd, lz4, none')),
    ('chunk_size', 1 << 20, _descriptor(
        'Uncompressed size of an MCAP chunk [bytes]', ParameterType.PARAMETER_INTEGER,
        integer=(1024, 1 << 30))),
    ('chunk_interval', 1.0, _descriptor(
        'Longest wall time a message waits in memory before its chunk is written [s]; bounds '
        'what a SIGKILL can lose. 0: only when the chunk is full', ParameterType.PARAMETER_DOUBLE,
        floating=(0.0, 3600.0))),
    ('max_bag_size', 0, _descriptor(
        'Split to a new .mcap file once a file holds this many bytes [bytes]; 0 = no split by '
        'size. Files overshoot by at most one chunk', ParameterType.PARAMETER_INTEGER,
        integer=(0, 1 << 50))),
    ('max_bag_duration', 0.0, _descriptor(
        'Split to a new .mcap file once a file spans this much log (sim) time [s]; 0 = no split '
        'by duration', ParameterType.PARAMETER_DOUBLE, floating=(0.0, 1e9))),
    ('qos_depth', 10000, _descriptor(
        'Minimum history depth of each subscription [messages]; the publisher depth is used if '
        'larger. A burst deeper than this, while the recorder is behind, loses messages (and '
        'they are counted as dropped)', ParameterType.PARAMETER_INTEGER, integer=(1, 1_000_000))),
    ('discovery_period', 0.5, _descriptor(
        'How often the graph is scanned for new topics and publishers [s]',
        ParameterType.PARAMETER_DOUBLE, floating=(0.01, 60.0))),
    ('no_publisher_warning', 3.0, _descriptor(
        'Warn about a requested topic that has no publisher after this long [s]',
        ParameterType.PARAMETER_DOUBLE, floating=(0.0, 3600.0))),
    ('reorder_window', 0.5, _descriptor(
        'Wall time every message is held to put the topics into log-time order [s]; a message '
        'arriving later than this behind newer ones is clamped (see docs/recording.md)',
        ParameterType.PARAMETER_DOUBLE, floating=(0.0, 60.0))),
    ('stamp_tolerance', 1.0, _descriptor(
        'A stamp on a non-rig topic more than this far ahead of the sim time is not sim time '
        '[s]', ParameterType.PARAMETER_DOUBLE, floating=(0.0, 1e9))),
    ('diagnostics_period', 1.0, _descriptor(
        'Period of the recorder status on /diagnostics [s] (wall time); 0 = none',
        ParameterType.PARAMETER_DOUBLE, floating=(0.0, 3600.0))),
)


class TopicState:
    __slots__ = ('name', 'type', 'index', 'mode', 'subscription', 'count', 'bytes', 'last_seq',
                 'first_seq', 'seq_dropped', 'seq_gaps', 'seq_resets', 'dds_lost',
                 'last_pub_seq', 'dds_gaps', 'single_publisher', 'incompatible')

    def __init__(self, name, type_, index, mode):
        self.name, self.type, self.index, self.mode = name, type_, index, mode
        self.subscription = None
        self.count = self.bytes = 0
        self.first_seq = self.last_seq = None
        self.seq_dropped = self.seq_gaps = self.seq_resets = 0
        self.dds_lost = self.dds_gaps = self.incompatible = 0
        self.last_pub_seq = None
        self.single_publisher = False

    @property
    def drops(self) -> int:
        # three independent counts of the same losses: the largest is the best lower bound
        return max(self.seq_dropped, self.dds_lost, self.dds_gaps)

    def as_dict(self) -> dict:
        d = {'type': self.type, 'messages': self.count, 'bytes': self.bytes,
             'log_time_from': MODE_NAMES[self.mode], 'dropped': self.drops,
             'dds_lost': self.dds_lost, 'dds_sequence_gaps': self.dds_gaps}
        if self.mode == MODE_DTE_BATCH:
            d['sequence'] = {'first': self.first_seq, 'last': self.last_seq,
                             'gaps': self.seq_gaps, 'dropped': self.seq_dropped,
                             'resets': self.seq_resets}
        if self.incompatible:
            d['incompatible_publishers'] = self.incompatible
        return d


class RecorderNode(Node):
    """Records the configured topics into a bag; :meth:`close` finishes it."""

    def __init__(self, **kwargs):
        kwargs.setdefault('node_name', NODE_NAME)
        super().__init__(**kwargs)
        for name, default, descriptor in PARAMETERS:
            self.declare_parameter(name, default, descriptor)
        p = {name: self.get_parameter(name).value for name, _, _ in PARAMETERS}
        self._p = p
        if p['compression'] not in bagmod.COMPRESSIONS:
            raise ValueError(f"compression {p['compression']!r} is not one of "
                             f"{', '.join(bagmod.COMPRESSIONS)}")
        ns = p['sim_namespace'].strip('/')
        self._ns = f'/{ns}' if ns else ''
        requested = [t for t in p['topics'] if t]
        if not requested:
            requested = [f'{self._ns}/{t}' for t in RIG_TOPICS] + [CLOCK, DIAGNOSTICS]
        self._requested = [self._absolute(t) for t in requested]
        self._prefixes = [x for x in p['topic_prefixes'] if x]
        self._exclude = set(p['exclude_topics'])
        self._trusted = {f'{self._ns}/{t}' for t in RIG_TOPICS} | {CLOCK}
        self._dte_topic = f'{self._ns}/{DTE_BATCH}'

        output = p['output'] or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        self.bag_path = Path(output).resolve()
        self.bag = bagmod.BagWriter(
            self.bag_path, compression=p['compression'], chunk_size=p['chunk_size'],
            max_bag_size=p['max_bag_size'], max_bag_duration=p['max_bag_duration'],
            custom_data={'recorder': 'gear_rig_sim recorder_node',
                         'log_time': 'sim time (see docs/recording.md)'})
        self._topics: dict[str, TopicState] = {}
        self._ignored: dict[str, str] = {}       # topic -> reason (unknown type, ...)
        self._warned_missing: set[str] = set()
        self._sim_now = 0
        self._last_log = 0
        self._clamped = 0
        self._tolerance_ns = int(p['stamp_tolerance'] * 1e9)
        self._started = time.monotonic()
        self._first_wall = None
        self._closed = False
        self._summary = None
        self._heap = []                           # reorder buffer, see _enqueue
        self._arrivals = itertools.count()
        self._streams = {}                        # trusted topic index -> (latest t, wall)
        self._hold = p['reorder_window']
        self._drain = True
        self._clock_only = None   # /clock kept for timekeeping when not recorded

        self._diag_pub = None
        if p['diagnostics_period'] > 0:
            self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
            self.create_timer(p['diagnostics_period'], self.publish_diagnostics)
        self.create_timer(p['discovery_period'], self.discover)
        if p['chunk_interval'] > 0:
            self.create_timer(p['chunk_interval'], self.bag.flush)
        self.create_timer(max(self._hold / 2, 0.01), self._on_release_timer)
        self.get_logger().info(
            f'recording into {self.bag_path} ({p["compression"]}, chunk {p["chunk_size"]} B): '
            f'{", ".join(self._requested)}'
            + (f', any topic under {", ".join(self._prefixes)}' if self._prefixes else '')
            + (', and every other discovered topic' if p['all_topics'] else ''))
        self.discover()

    # ------------------------------------------------------------------ discovery
    def _absolute(self, name: str) -> str:
        return name if name.startswith('/') else f'{self._ns}/{name}'

    def _wanted(self, name: str) -> bool:
        if name in self._requested:
            return True
        if name in self._exclude:
            return False
        if self._p['all_topics']:
            return True
        return any(name.startswith(x) for x in self._prefixes)

    def discover(self):
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        if self._closed:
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
        if elapsed >= self._p['no_publisher_warning']:
            for name in self._requested:
                if (name not in self._topics and name not in self._ignored
                        and name not in self._warned_missing):
                    self._warned_missing.add(name)
                    self.get_logger().warning(
                        f'requested topic {name} has no publisher after {elapsed:.1f} s; still '
                        'recording the others, and it will be recorded if a publisher appears')

    def _subscribe(self, name, type_name, publishers):
        log = self.get_logger()
        try:
            msg_class = import_message_type(type_name)
        except (ImportError, AttributeError, bagmod.BagError) as exc:
            self._ignored[name] = f'unknown type {type_name} ({exc})'
            log.warning(f'not recording {name}: its type {type_name} is not installed here '
                        f'({type(exc).__name__}: {exc}); recording the other topics')
            return
        offered_hash = str(publishers[0].topic_type_hash) if publishers else ''
        if not offered_hash.startswith('RIHS01_'):
            offered_hash = ''
        try:
            definition, rihs01 = message_definition(type_name), type_hash(type_name)
        except bagmod.BagError as exc:
            definition, rihs01 = '', offered_hash
            log.warning(f'{name}: {exc}; recording it without a schema (readers will get raw '
                        'CDR bytes only)')
        if definition and offered_hash and offered_hash != rihs01:
            log.warning(f'{name}: the publisher\'s {type_name} (type hash {offered_hash}) is not '
                        f'the ROS 2 Jazzy one ({rihs01}); recording it without a schema (readers '
                        'will get raw CDR bytes only)')
            definition, rihs01 = '', offered_hash
        offered = [qos_to_dict(pub.qos_profile) for pub in publishers]
        reliable = all(pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                       for pub in publishers)
        latched = all(pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      for pub in publishers)
        depth = max([self._p['qos_depth']] + [pub.qos_profile.depth for pub in publishers])
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        if name == self._dte_topic and type_name == 'std_msgs/msg/Float64MultiArray':
            mode = MODE_DTE_BATCH
        elif first_field_is_time(type_name):
            mode = MODE_TRUSTED_STAMP if name in self._trusted else MODE_CHECKED_STAMP
        else:
            mode = MODE_SIM_NOW
        index = self.bag.add_topic(name, type_name, definition, offered, rihs01)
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
        if mode in (MODE_TRUSTED_STAMP, MODE_DTE_BATCH):
            self._streams[index] = (-1, time.monotonic())   # hold the watermark until it speaks
        log.info(f'recording {name} [{type_name}] ({len(publishers)} publisher(s), '
                 f'{"reliable" if reliable else "best effort"}, depth {depth}, '
                 f'log time: {MODE_NAMES[mode]})')

    # ------------------------------------------------------------------ hot path
    def _on_clock_only(self, data):
        t = stamp_ns(data)
        if t is not None and t > self._sim_now:
            self._sim_now = t

    def _make_callback(self, st: TopicState):
        index = st.index
        mode = st.mode
        trusted = mode in (MODE_TRUSTED_STAMP, MODE_DTE_BATCH)
        enqueue = self._enqueue

        def callback(data, info):
            process(data, info)
            if self._drain:
                self._drain_subscription(st, process)

        def process(data, info):
            if mode == MODE_TRUSTED_STAMP:
                t = stamp_ns(data)
                if t is None:
                    t = self._sim_now
                elif t > self._sim_now:
                    self._sim_now = t
            elif mode == MODE_DTE_BATCH:
                peek = dte_batch_peek(data)
                if peek is None:
                    t = self._sim_now
                else:
                    seq, t = peek
                    if t > self._sim_now:
                        self._sim_now = t
                    last = st.last_seq
                    if last is None:
                        st.first_seq = seq
                    elif seq == last + 1:
                        pass
                    elif seq > last + 1:
                        st.seq_gaps += 1
                        st.seq_dropped += seq - last - 1
                        self.get_logger().warning(
                            f'{st.name}: sequence gap {last} -> {seq}: '
                            f'{seq - last - 1} batch(es) lost before the recorder')
                    else:
                        st.seq_resets += 1
                        self.get_logger().warning(
                            f'{st.name}: sequence went back {last} -> {seq} (sim restarted?)')
                    st.last_seq = seq
            elif mode == MODE_CHECKED_STAMP:
                t = stamp_ns(data)
                if t is None or t > self._sim_now + self._tolerance_ns:
                    t = self._sim_now
            else:
                t = self._sim_now
            pub_seq = info['publication_sequence_number'] or 0
            st.count += 1
            st.bytes += len(data)
            if st.single_publisher and pub_seq:
                last = st.last_pub_seq
                if last is not None and pub_seq > last + 1:
                    st.dds_gaps += pub_seq - last - 1
                st.last_pub_seq = pub_seq
            else:
                st.last_pub_seq = None
            enqueue(index, t, data, pub_seq, trusted)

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

    def _enqueue(self, index, t, data, pub_seq, trusted):
        """Hold a message in the reorder buffer; write out what is safe to write.

        Each topic arrives in order, but the executor interleaves topics arbitrarily, and a
        node such as the sweep publishes results stamped a little in the sim's past. Every
        message therefore waits ``reorder_window`` (wall time) in a heap ordered by its time,
        and then until the watermark, the lowest latest-time over the sim-time streams (the
        trusted topics, each registered when subscribed), has reached it: no stream will then
        deliver anything earlier. If the stream holding the watermark back has itself been
        silent for ``reorder_window`` (sim paused, publisher gone), the wait for it is skipped.
        So the file is in log-time order without rewriting stamps; clamping (rule 5) only
        touches a message that arrives more than ``reorder_window`` after later ones.
        """
        now = time.monotonic()
        if self._first_wall is None:
            self._first_wall = now
        heapq.heappush(self._heap, (t, next(self._arrivals), index, data, pub_seq, now))
        if trusted:
            self._streams[index] = (t, now)
        self._release(now)

    def _release(self, now=None, everything=False):
        heap = self._heap
        if not heap:
            return
        if now is None:
            now = time.monotonic()
        horizon = now - self._hold
        if self._streams:
            watermark, seen = min(self._streams.values())
        else:
            watermark, seen = -1, horizon
        stalled = seen <= horizon
        write = self.bag.write
        limit = MAX_BUFFERED
        while heap:
            item = heap[0]
            if not (everything or len(heap) > limit
                    or (item[5] <= horizon and (item[0] <= watermark or stalled))):
                break
            heapq.heappop(heap)
            t = item[0]
            log_time = t if t >= self._last_log else self._last_log
            if log_time != t:
                self._clamped += 1
            self._last_log = log_time
            write(item[2], log_time, item[3], t, item[4])

    def _on_release_timer(self):
        if not self._closed:
            self._release()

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
        return [t for t in self._requested if t not in self._topics]

    def publish_diagnostics(self):
        if self._diag_pub is None or self._closed:
            return
        drops = self.drops
        missing = [t for t in self.missing_topics() if t in self._warned_missing]
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: recording'
        status.hardware_id = str(self.bag_path)
        if drops:
            status.level = DiagnosticStatus.WARN
            status.message = f'{drops} message(s) DROPPED'
        elif missing or self._ignored:
            status.level = DiagnosticStatus.WARN
            status.message = ('not recording: '
                              + ', '.join(missing + sorted(self._ignored)))
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'recording {len(self._topics)} topics'
        values = [('messages', self.message_count), ('dropped', drops),
                  ('bytes_on_disk', self.bag.bytes_on_disk), ('files', len(self.bag.files)),
                  ('sim_time', f'{self._last_log / 1e9:.6f}'),
                  ('log_time_clamped', self._clamped),
                  ('reorder_buffered', len(self._heap)),
                  ('chunk_pending', self.bag.pending_messages)]
        for st in self._topics.values():
            values.append((f'messages {st.name}', st.count))
            if st.drops:
                values.append((f'dropped {st.name}', st.drops))
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        msg = DiagnosticArray()
        msg.header.stamp.sec = self._sim_now // 1_000_000_000
        msg.header.stamp.nanosec = self._sim_now % 1_000_000_000
        msg.status = [status]
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ close
    def summary(self) -> dict:
        wall = (time.monotonic() - self._first_wall) if self._first_wall else 0.0
        files = self.bag.files
        start = min((f.start for f in files if f.start is not None), default=0)
        end = max((f.end for f in files if f.end is not None), default=0)
        payload = sum(st.bytes for st in self._topics.values())
        n = self.message_count
        return {
            'bag': str(self.bag_path),
            'closed_cleanly': self.bag.closed,
            'files': [f.path for f in files],
            'file_bytes': self.bag.bytes_on_disk,
            'message_count': n,
            'payload_bytes': payload,
            'start_time_s': start / 1e9,
            'end_time_s': end / 1e9,
            'duration_s': (end - start) / 1e9,
            'wall_time_s': round(wall, 3),
            'messages_per_s_wall': round(n / wall, 1) if wall > 0 else None,
            'mb_per_s_wall': round(payload / wall / 1e6, 3) if wall > 0 else None,
            'dropped': self.drops,
            'log_time_clamped': self._clamped,
            'topics': {name: st.as_dict() for name, st in self._topics.items()},
            'missing_topics': self.missing_topics(),
            'ignored_topics': dict(self._ignored),
            'log_time_rule': LOG_TIME_RULE,
            'parameters': {k: v for k, v in self._p.items()},
        }

    def close(self) -> dict:
        """Finish the bag (chunk, index, metadata.yaml) and write summary.json. Idempotent."""
        if self._closed:
            return self._summary
        self._closed = True
        for st in self._topics.values():
            if st.subscription is not None:
                self.destroy_subscription(st.subscription)
                st.subscription = None
        self._release(everything=True)
        self.bag.close()
        self._summary = self.summary()
        write_summary(self.bag_path, self._summary)
        s = self._summary
        counts = ', '.join(f'{k} {v["messages"]}' for k, v in s['topics'].items())
        self.get_logger().info(
            f'closed {self.bag_path}: {s["message_count"]} messages ({counts}), '
            f'{s["file_bytes"] / 1e6:.2f} MB in {len(s["files"])} file(s), '
            f'{s["duration_s"]:.3f} s of sim time, {s["dropped"]} dropped')
        if s['dropped']:
            self.get_logger().warning(f'{s["dropped"]} message(s) were DROPPED; see summary.json')
        return self._summary


def drain(executor, node: RecorderNode, max_seconds=1.0):
    """Take what is still queued after a stop request, until a few idle rounds in a row."""
    deadline = time.monotonic() + max_seconds
    idle = 0
    while idle < 5 and time.monotonic() < deadline:
        before = node.message_count
        executor.spin_once(timeout_sec=0.02)
        idle = idle + 1 if node.message_count == before else 0


def main(args=None):
    """Run the recorder until SIGINT/SIGTERM, then close the bag cleanly.

    rclpy's own signal handlers are not installed: an exception raised inside a write would
    leave a half-built chunk. SIGINT and SIGTERM only set a flag; the loop then drains the
    queues and closes the bag (index, metadata.yaml, summary.json).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = []

    def request_stop(signum, frame):
        stop.append(signum)

    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = RecorderNode()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok():
            drain(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (bagmod.BagError, ValueError) as exc:    # output exists, bad parameter value
        print(f'recorder_node: error: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close()
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
    return 0


if __name__ == '__main__':
    sys.exit(main())
