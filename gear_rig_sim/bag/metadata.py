"""
rosbag2's metadata.yaml (version 9), from per-topic and per-file accounts.

Version 9 is what rosbag2 on Jazzy writes.

Chunk compression (zstd, lz4 or none) happens inside the MCAP chunks, as rosbag2's MCAP plugin
does with its storage presets; ``compression_mode`` therefore stays empty (that field means
rosbag2's whole-file or per-message compression, which ``ros2 bag play`` would try to undo).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..common.files import atomic_write_text
from .layout import MESSAGE_ENCODING, METADATA_FILE

METADATA_VERSION = 9          # rosbag2 on Jazzy writes version 9
ROS_DISTRO = 'jazzy'
STORAGE_ID = 'mcap'


@dataclass
class TopicInfo:
    name: str
    type: str
    definition: str
    qos_profiles: list = field(default_factory=list)
    type_hash: str = ''
    message_count: int = 0
    bytes: int = 0
    first_log_time: int | None = None
    last_log_time: int | None = None


@dataclass
class FileInfo:
    path: str
    message_count: int = 0
    start: int | None = None
    end: int | None = None
    size: int = 0


def build_metadata(topics, files, custom_data=None) -> dict:
    starts = [f.start for f in files if f.start is not None]
    ends = [f.end for f in files if f.end is not None]
    start = min(starts) if starts else 0
    duration = (max(ends) - start) if ends else 0
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_ID,
        'duration': {'nanoseconds': int(duration)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(sum(t.message_count for t in topics)),
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': MESSAGE_ENCODING,
                'offered_qos_profiles': list(t.qos_profiles),
                'type_description_hash': t.type_hash,
            },
            'message_count': int(t.message_count),
        } for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [{
            'path': f.path,
            'starting_time': {'nanoseconds_since_epoch': int(f.start or 0)},
            'duration': {'nanoseconds': int((f.end - f.start) if f.start is not None else 0)},
            'message_count': int(f.message_count),
        } for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }}


def serialized_bag_info(metadata: dict) -> str:
    """Return the ``rosbag2_bagfile_information`` part as YAML (the MCAP ``rosbag2`` record)."""
    return yaml.safe_dump(metadata['rosbag2_bagfile_information'], sort_keys=False)


def write_metadata_file(bag_dir, metadata: dict):
    """Write <bag>/metadata.yaml atomically, so a reader never sees half a file."""
    atomic_write_text(Path(bag_dir) / METADATA_FILE,
                      yaml.safe_dump(metadata, sort_keys=False, default_flow_style=False))


def read_custom_data(bag_dir) -> dict | None:
    """``custom_data`` of an existing metadata.yaml, or None (missing or unreadable)."""
    path = Path(bag_dir) / METADATA_FILE
    if not path.exists():
        return None
    try:
        return yaml.safe_load(path.read_text())['rosbag2_bagfile_information'].get('custom_data')
    except Exception:
        return None
