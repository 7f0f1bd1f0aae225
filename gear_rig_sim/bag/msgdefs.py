"""
Message definitions and type hashes for the bag's schemas, from rosbags' Jazzy typestore.

The recorder gets serialized bytes only, so each topic's schema (the ``ros2msg`` text MCAP
readers decode with) and its RIHS01 type hash come from ``rosbags``' built-in ROS 2 Jazzy type
store rather than from the installed ``.msg`` files. ``generate_msgdef`` writes the layout
rosbag2's MCAP plugin writes: the type's fields, then every nested type once, depth first, each
after a line of 80 ``=`` and ``MSG: pkg/Type``. It leaves out the comments of the ``.msg``
files, and names every nested type in full (``std_msgs/MultiArrayLayout``, not
``MultiArrayLayout``).

Nothing here imports rclpy or a ROS message package. The type store is built on first use
(about 0.1 s), so ``recover`` and ``replay``, which only copy or read schemas, never pay for it.
"""
from __future__ import annotations

from functools import lru_cache

from .layout import BagError

HEADER_TYPE = 'std_msgs/msg/Header'
TIME_TYPE = 'builtin_interfaces/msg/Time'


def split_type_name(type_name: str) -> tuple[str, str]:
    """
    Split a message type name into (package, type).

    'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> ('sensor_msgs', 'JointState').
    """
    parts = type_name.strip().split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise BagError(f'{type_name!r} is not a message type name (pkg/msg/Type)')


def ros_type_name(schema_name: str) -> str:
    """
    Return a schema name as the metadata wants it: pkg/msg/Type.

    Schema names are 'pkg/msg/Type' (rosbag2) or 'pkg/Type'; any other name comes back as it is.
    """
    if not schema_name:
        return ''
    try:
        pkg, name = split_type_name(schema_name)
    except BagError:
        return schema_name
    return f'{pkg}/msg/{name}'


@lru_cache(maxsize=1)
def typestore():
    """Return rosbags' type store of ROS 2 Jazzy (every standard message type of the distro)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _known(type_name: str) -> str:
    name = ros_type_name(type_name)
    if name not in typestore().fielddefs:
        raise BagError(f'no definition for {name}: it is not a ROS 2 Jazzy type that rosbags '
                       'knows')
    return name


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Return the full ros2msg schema text of a type: its fields, then every nested type once."""
    definition, _md5 = typestore().generate_msgdef(_known(type_name), ros_version=2)
    return definition


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """Return the type's RIHS01 hash (``RIHS01_<sha256>``): what rmw reports as topic_type_hash."""
    return typestore().hash_rihs01(_known(type_name))


def first_field_is_time(type_name: str) -> bool:
    """
    Return True if the message starts with a std_msgs/Header or a builtin_interfaces/Time.

    Then bytes 4..12 of its CDR encoding are the stamp (int32 sec, uint32 nanosec). False for a
    type the type store does not know.
    """
    try:
        name = _known(type_name)
    except BagError:
        return False
    fields = typestore().fielddefs[name][1]       # constants are kept apart, in [0]
    if not fields:
        return False
    from rosbags.interfaces import Nodetype
    _field_name, (node_type, arg) = fields[0]
    return node_type == Nodetype.NAME and arg in (HEADER_TYPE, TIME_TYPE)
