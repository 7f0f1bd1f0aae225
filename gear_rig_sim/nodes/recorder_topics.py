"""
The recorder's topics: which are wanted, discovery on the graph, and their subscriptions.

:class:`TopicSubscriptions` is the bookkeeping half of ``recorder_node`` (the node keeps
parameters, timers, the hot path and ``/diagnostics``): it scans the graph every
``discovery_period``, subscribes to every wanted topic that has a publisher with the QoS
``ros2 bag record`` would use, registers each in the bag with its schema and type hash, and
keeps the per-topic state (:class:`gear_rig_sim.bag.topics.TopicState`).
"""
from __future__ import annotations

import importlib
import time

from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import bag as bagmod
from ..bag.msgdefs import first_field_is_time, message_definition, split_type_name, type_hash
from ..bag.qos import qos_dict
from ..bag.settings import RecorderConfig
from ..bag.topics import (MODE_CHECKED_STAMP, MODE_DTE_BATCH, MODE_NAMES, MODE_SIM_NOW,
                          MODE_TRUSTED_STAMP, TopicState)
from ..bag.writer import StorageFault
from ..common.interface import CLOCK


def import_message_type(type_name: str):
    """
    Return the Python class of 'pkg/msg/Type'.

    The type support a subscription needs, even a raw one; raises ImportError or AttributeError
    if it is not installed.
    """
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
    """
    Return what ``ros2 bag record`` subscribes with.

    Reliable if every publisher is, transient local if every publisher is, depth ``max(min_depth,
    publisher depths)``; and whether reliable.
    """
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


class TopicSubscriptions:
    """
    The recorded topics of ``node``: discovery, subscriptions and their :class:`TopicState`.

    ``make_callback(st)`` gives a topic's message callback, ``on_clock(data)`` takes /clock when
    it is kept for timekeeping only, ``on_stream(index)`` is told of a new sim-time stream and
    ``on_fault(fault)`` of a storage fault while registering a topic in the bag.
    """

    def __init__(self, node, cfg: RecorderConfig, bag, *, make_callback, on_clock, on_stream,
                 on_fault):
        self.node = node
        self._cfg = cfg
        self.bag = bag
        self._make_callback = make_callback
        self._on_clock_only = on_clock
        self._on_stream = on_stream
        self._on_fault = on_fault
        self.topics: dict[str, TopicState] = {}
        self.ignored: dict[str, str] = {}       # topic -> reason (unknown type, ...)
        self.warned_missing: set[str] = set()
        self._started = time.monotonic()
        self._clock_only = None   # /clock kept for timekeeping when not recorded
        self.stopped = False

    def missing(self) -> list:
        return [t for t in self._cfg.requested if t not in self.topics]

    def close(self):
        """Destroy every subscription (idempotent); discovery stops."""
        self.stopped = True
        for st in self.topics.values():
            if st.subscription is not None:
                self.node.destroy_subscription(st.subscription)
                st.subscription = None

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
        if self.stopped:
            return
        graph = dict(self.node.get_topic_names_and_types())
        for name, types in graph.items():
            if name in self.topics:
                st = self.topics[name]
                st.single_publisher = self.node.count_publishers(name) == 1
                continue
            if name in self.ignored or not self._wanted(name):
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            if len(set(types)) > 1:
                self.node.get_logger().warning(
                    f'topic {name} is published with several types {types}; recording '
                    f'{types[0]} only')
            self.subscribe(name, types[0], publishers)
        if CLOCK not in self.topics and self._clock_only is None and CLOCK in graph:
            # /clock is needed for the log time even when it is not recorded
            from rosgraph_msgs.msg import Clock
            self._clock_only = self.node.create_subscription(
                Clock, CLOCK, self._on_clock_only, QoSProfile(depth=100), raw=True)
        elapsed = time.monotonic() - self._started
        if elapsed >= self._cfg['no_publisher_warning']:
            for name in self._cfg.requested:
                if (name not in self.topics and name not in self.ignored
                        and name not in self.warned_missing):
                    self.warned_missing.add(name)
                    self.node.get_logger().warning(
                        f'requested topic {name} has no publisher after {elapsed:.1f} s; still '
                        'recording the others, and it will be recorded if a publisher appears')

    def _schema(self, name, type_name, publishers) -> tuple[str, str]:
        """Return the schema text and type hash to record ``name`` with ('' text: raw CDR only)."""
        log = self.node.get_logger()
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

    def subscribe(self, name, type_name, publishers):
        log = self.node.get_logger()
        try:
            msg_class = import_message_type(type_name)
        except (ImportError, AttributeError, bagmod.BagError) as exc:
            self.ignored[name] = f'unknown type {type_name} ({exc})'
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
            self._on_fault(fault)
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
            st.subscription = self.node.create_subscription(
                msg_class, name, callback, qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=on_incompatible,
                                                           message_lost=on_lost))
        except UnsupportedEventTypeError:
            st.subscription = self.node.create_subscription(
                msg_class, name, callback, qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=on_incompatible))
        if self._clock_only is not None and name == CLOCK:
            self.node.destroy_subscription(self._clock_only)
            self._clock_only = None
        self.topics[name] = st
        if st.sim_time_source:
            self._on_stream(index)      # hold the watermark until it speaks
        log.info(f'recording {name} [{type_name}] ({len(publishers)} publisher(s), '
                 f'{"reliable" if reliable else "best effort"}, depth {qos.depth}, '
                 f'log time: {MODE_NAMES[mode]})')
