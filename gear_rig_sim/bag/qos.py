"""
QoS profiles in rosbag2's metadata format (version 9: policy names as strings).

The same YAML list goes into metadata.yaml (``offered_qos_profiles`` of each topic) and, as a
string, into each MCAP channel's metadata, as rosbag2 stores it.
"""
from __future__ import annotations

import yaml

# RMW_DURATION_INFINITE as rosbag2 writes it (rmw_time_t {sec, nsec}).
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}


def qos_dict(history='keep_last', depth=10, reliability='reliable', durability='volatile',
             deadline=None, lifespan=None, liveliness='automatic',
             liveliness_lease_duration=None, avoid_ros_namespace_conventions=False) -> dict:
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(deadline or INFINITE_DURATION),
        'lifespan': dict(lifespan or INFINITE_DURATION),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or INFINITE_DURATION),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: list[dict]) -> str:
    """
    Return the channel-metadata string of QoS profiles ('' for none).

    The YAML list rosbag2 stores in ``offered_qos_profiles``.
    """
    if not profiles:
        return ''
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False)


def load_qos_profiles(text: str) -> list[dict]:
    if not text:
        return []
    loaded = yaml.safe_load(text)
    return list(loaded) if isinstance(loaded, list) else []
