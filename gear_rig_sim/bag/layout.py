"""
What a bag is on disk: the directory's files, the MCAP profile and encodings, the bag error.

A bag is a directory (what ``ros2 bag record -s mcap`` makes)::

    <bag>/metadata.yaml        rosbag2 metadata, version 9 (the Jazzy format), see .metadata
    <bag>/<bag>_0.mcap         MCAP, profile ``ros2``: ``ros2msg`` schemas with nested
    <bag>/<bag>_1.mcap ...     definitions (.msgdefs), ``cdr`` messages, channel metadata
                               ``offered_qos_profiles`` (.qos) + ``topic_type_hash``
    <bag>/summary.json         the recorder's own summary: counts, bytes, drops (.summary)
"""
from __future__ import annotations

import os
from pathlib import Path

from mcap.writer import CompressionType

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = 'gear_rig_sim recorder (mcap-python)'
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}
METADATA_FILE = 'metadata.yaml'
SUMMARY_FILE = 'summary.json'
# space held on the bag's file system while recording, freed on a storage fault (or at close)
# so that the last file's index, metadata.yaml and summary.json still fit on a full disk
RESERVE_FILE = '.space_reserve'
RESERVE_BYTES = 256 * 1024
MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(RuntimeError):
    """A bag cannot be written, read or recovered as asked."""


def mcap_file_name(bag_dir, index: int) -> str:
    """Return the name of a bag's index-th file: <bag name>_<index>.mcap."""
    return f'{Path(bag_dir).name}_{index}.mcap'


def mcap_files(bag_dir) -> list[Path]:
    """
    Return the bag's .mcap files in split order (<name>_<index>.mcap sorts by index).

    Regular files only.
    """
    def key(p: Path):
        stem = p.stem.rsplit('_', 1)
        return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else 1 << 30, p.name)
    return sorted((p for p in Path(bag_dir).glob('*.mcap') if p.is_file()), key=key)


def has_footer(path) -> bool:
    """Return True if the file ends with the MCAP magic (a writer finished it)."""
    size = os.path.getsize(path)
    if size < 2 * len(MCAP_MAGIC):
        return False
    with open(path, 'rb') as f:
        f.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return f.read() == MCAP_MAGIC
