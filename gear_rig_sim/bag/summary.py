"""
Summary.json, the recorder's own account of a bag.

:func:`summarize_bag`, which counts a bag's messages from its files (what ``recover`` writes into
summary.json).
"""
from __future__ import annotations

import json
from pathlib import Path

from ..common.cdr import dte_batch_peek
from ..common.files import atomic_write_text
from ..common.interface import DTE_BATCH
from .layout import SUMMARY_FILE, mcap_files
from .msgdefs import ros_type_name

LOG_TIME_RULE = (
    'log time = sim time: /clock and Header-stamped rig topics use their stamp; dte_batch the '
    'time of its last sample; other Header/Time-stamped topics their stamp unless it is more '
    'than stamp_tolerance ahead of the latest sim time; everything else the latest sim time; '
    'put in order by a reorder buffer (reorder_window, sim-time watermark), a late message '
    'clamped to be non-decreasing. publish_time = the unclamped time. See docs/recording.md.')


def write_summary(bag_dir, summary: dict):
    """Write <bag>/summary.json atomically."""
    atomic_write_text(Path(bag_dir) / SUMMARY_FILE,
                      json.dumps(summary, indent=2, sort_keys=False) + '\n')


def read_summary(bag_dir) -> dict:
    """<bag>/summary.json, or {} if it is missing or not JSON."""
    path = Path(bag_dir) / SUMMARY_FILE
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except ValueError:
        return {}


def summarize_bag(bag_dir, dte_topics=(f'/{DTE_BATCH}',)) -> dict:
    """Return the counts per topic and dte_batch sequence gaps of a bag, from its files."""
    from mcap.reader import make_reader
    topics = {}
    for path in mcap_files(bag_dir):
        with open(path, 'rb') as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages():
                d = topics.setdefault(channel.topic, {
                    'type': ros_type_name(schema.name if schema else ''),
                    'messages': 0, 'bytes': 0})
                d['messages'] += 1
                d['bytes'] += len(message.data)
                if channel.topic in dte_topics:
                    peek = dte_batch_peek(message.data)
                    if peek is None:
                        continue
                    seq = peek[0]
                    s = d.setdefault('sequence', {'first': seq, 'last': None, 'gaps': 0,
                                                  'dropped': 0})
                    if s['last'] is not None and seq > s['last'] + 1:
                        s['gaps'] += 1
                        s['dropped'] += seq - s['last'] - 1
                    s['last'] = seq
    return topics
