"""
rosbag2-compatible MCAP bags without rosbag2, in one module a concern.

- :mod:`.layout`    the bag directory, MCAP profile and encodings, :class:`BagError`
- :mod:`.msgdefs`   schema text and RIHS01 type hashes, from rosbags' ROS 2 Jazzy typestore
- :mod:`.qos`       QoS profiles in rosbag2's format
- :mod:`.writer`    :class:`BagWriter`: chunked, split, kill-tolerant writing
- :mod:`.metadata`  metadata.yaml (rosbag2 version 9)
- :mod:`.recover`   salvage and rewrite the files of a killed recording
- :mod:`.summary`   summary.json and :func:`summarize_bag`

Nothing here imports rclpy or a ROS message package: the recorder node feeds serialized CDR
bytes in, and the same code serves the benchmark, ``recover``, ``replay`` and the tests.
"""
from .layout import COMPRESSIONS, BagError, has_footer, mcap_files
from .recover import recover_bag
from .summary import summarize_bag
from .writer import BagWriter

__all__ = ['COMPRESSIONS', 'BagError', 'BagWriter', 'has_footer', 'mcap_files', 'recover_bag',
           'summarize_bag']
