"""
The recorder's settings: its parameter table and the checked configuration, without ROS.

``recorder_node`` declares exactly :data:`PARAMETERS` (through ``nodes/ros_params.py``), the
table in docs/recording.md is generated from them (``python -m gear_rig_sim.cli.param_docs``),
and :func:`make_config` turns a complete set of values into a :class:`RecorderConfig` or raises
:class:`ParameterError` naming the parameter. Every entry is read once at start (read-only).
"""
from __future__ import annotations

import posixpath
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ..common.interface import (CLOCK, CLUTCH_ENGAGED, CLUTCH_STATES, DIAGNOSTICS, DTE_BATCH,
                                DTE_BUNDLE, JOINT_STATES, MESH_STATE, SWEEP_ODTE, SWEEP_POINT,
                                SWEEP_SUMMARY)
from ..model.params import Param, ParameterError, check_values
from .layout import COMPRESSIONS

RIG_TOPICS = (JOINT_STATES, MESH_STATE, CLUTCH_STATES, CLUTCH_ENGAGED, DTE_BATCH)
# the namespace all the sweep's result topics are under: '/sweep/'
DEFAULT_PREFIXES = ('/' + posixpath.commonpath([SWEEP_ODTE, SWEEP_POINT, SWEEP_SUMMARY]) + '/',)
DEFAULT_EXCLUDE = ('/rosout', '/parameter_events')


def _p(name, default, unit, description, minimum=None, maximum=None, min_exclusive=False,
       choices=()):
    return Param(name, default, unit, description, minimum, maximum, min_exclusive, choices,
                 group='recorder', read_only=True)


PARAMETERS: tuple[Param, ...] = (
    _p('output', '', '-', 'Bag directory to create; it must not exist (or be empty). Empty: '
       'rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory'),
    _p('topics', [''], '-', 'Topics to record (absolute names, or relative to sim_namespace). '
       'Empty: the rig topics (joint_states, mesh_state, clutch_states, clutch_engaged, '
       'dte_batch), /clock and /diagnostics'),
    _p('topic_prefixes', list(DEFAULT_PREFIXES), '-', 'Also record every discovered topic '
       "whose name starts with one of these (the sweep results /sweep/odte, /sweep/point, "
       "/sweep/summary). [''] records none"),
    _p('all_topics', False, '-', 'Record every topic discovered on the graph (except '
       "exclude_topics, and the sim's dte_bundle: the same batches as dte_batch)"),
    _p('exclude_topics', list(DEFAULT_EXCLUDE), '-', 'Topics never recorded by topic_prefixes '
       'or all_topics'),
    _p('sim_namespace', '', '-', "Namespace of the sim node whose topics are recorded ('' = "
       'root)'),
    _p('compression', 'zstd', '-', 'MCAP chunk compression', choices=tuple(COMPRESSIONS)),
    _p('chunk_size', 1 << 20, 'bytes', 'Uncompressed size of an MCAP chunk', 1024, 1e9),
    _p('chunk_interval', 1.0, 's', 'Longest wall time a message waits in memory before its '
       'chunk is written; bounds what a SIGKILL can lose. 0: only when the chunk is full',
       0.0, 3600.0),
    _p('max_bag_size', 0, 'bytes', 'Split to a new .mcap file once a file holds this many '
       'bytes; 0 = no split by size. Files overshoot by at most one chunk', 0, 1e15),
    _p('max_bag_duration', 0.0, 's', 'Split to a new .mcap file once a file spans this much '
       'log (sim) time; 0 = no split by duration', 0.0, 1e9),
    _p('qos_depth', 10000, 'messages', 'Minimum history depth of each subscription; the '
       'publisher depth is used if larger. A burst deeper than this, while the recorder is '
       'behind, loses messages (and they are counted as dropped)', 1, 1_000_000),
    _p('discovery_period', 0.5, 's', 'How often the graph is scanned for new topics and '
       'publishers', 0.01, 60.0),
    _p('no_publisher_warning', 3.0, 's', 'Warn about a requested topic that has no publisher '
       'after this long', 0.0, 3600.0),
    _p('reorder_window', 0.5, 's', 'Wall time every message is held to put the topics into '
       'log-time order; a message arriving later than this behind newer ones is clamped',
       0.0, 60.0),
    _p('stamp_tolerance', 1.0, 's', 'A stamp on a non-rig topic more than this far ahead of '
       'the sim time is not sim time', 0.0, 1e9),
    _p('diagnostics_period', 1.0, 's', 'Period of the recorder status on /diagnostics (wall '
       'time); 0 = none', 0.0, 3600.0),
)
BY_NAME: dict[str, Param] = {p.name: p for p in PARAMETERS}


@dataclass
class RecorderConfig:
    """Validated recorder settings (the node's parameters), topic names resolved."""

    values: dict              # every parameter, coerced (what summary.json reports)
    bag_path: Path
    namespace: str            # '' or '/ns'
    requested: list           # absolute topic names asked for
    prefixes: list
    exclude: set
    trusted: set              # topics whose stamps are sim time (rule 1 and 2)
    dte_topic: str

    def __getitem__(self, name):
        return self.values[name]


_TOPIC = re.compile(r'(/[A-Za-z_~{][A-Za-z0-9_{}]*)+')


def make_config(values: Mapping[str, Any], now=None) -> RecorderConfig:
    """
    Check a complete set of recorder values; raise ParameterError naming the first bad one.

    Names outside the table (rclpy's own) are ignored.
    """
    v = check_values({k: x for k, x in values.items() if k in BY_NAME}, BY_NAME)
    ns = v['sim_namespace'].strip('/')
    ns = f'/{ns}' if ns else ''
    if ns and not _TOPIC.fullmatch(ns):
        raise ParameterError('sim_namespace', f'{v["sim_namespace"]!r} is not a namespace')

    def absolute(name):
        return name if name.startswith('/') else f'{ns}/{name}'
    requested = [t for t in v['topics'] if t]
    if not requested:
        requested = [f'{ns}/{t}' for t in RIG_TOPICS] + [CLOCK, DIAGNOSTICS]
    requested = [absolute(t) for t in requested]
    for t in requested:
        if not _TOPIC.fullmatch(t):
            raise ParameterError('topics', f'{t!r} is not a topic name')
    output = v['output'] or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S', now)
    return RecorderConfig(
        values=v, bag_path=Path(output).resolve(), namespace=ns, requested=requested,
        prefixes=[x for x in v['topic_prefixes'] if x],
        # dte_bundle repeats dte_batch, and reading it makes the sim build it: only on request
        exclude=set(v['exclude_topics']) | {f'{ns}/{DTE_BUNDLE}'},
        trusted={f'{ns}/{t}' for t in RIG_TOPICS} | {CLOCK}, dte_topic=f'{ns}/{DTE_BATCH}')
