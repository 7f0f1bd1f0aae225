"""
Recovery of a bag whose recorder was killed: salvage what is intact, rewrite it indexed.

A SIGKILL leaves the last .mcap without its summary and footer, and metadata.yaml as it was at
the last split (or missing). Every chunk completed before the kill is on disk
(:mod:`.writer`), so :func:`recover_bag` reads each damaged file up to the damage, rewrites
what it read as a complete, indexed file, and rebuilds metadata.yaml from the files.
"""
from __future__ import annotations

import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

import yaml

from .layout import (COMPRESSIONS, LIBRARY, MCAP_MAGIC, METADATA_FILE, PROFILE, RESERVE_FILE,
                     BagError, has_footer, mcap_files)
from .metadata import (FileInfo, TopicInfo, build_metadata, read_custom_data,
                       write_metadata_file)
from .msgdefs import ros_type_name
from .qos import load_qos_profiles
from .writer import UnbufferedFile


class BagInputError(BagError):
    """The path given is not a bag that recover can work on (missing, not MCAP, ...)."""


def check_bag(bag_dir) -> list[Path]:
    """
    Return the bag's .mcap files, after checking that each one is an MCAP file; touches nothing.

    Raises :class:`BagInputError` for a path that does not exist, is not a directory, holds no
    .mcap files, or holds a file that does not start with the MCAP magic (not MCAP at all:
    there is nothing to salvage, and it is left as it is).
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.exists():
        raise BagInputError(f'{bag_dir} does not exist')
    if not bag_dir.is_dir():
        raise BagInputError(f'{bag_dir} is not a bag directory')
    files = mcap_files(bag_dir)
    if not files:
        raise BagInputError(f'{bag_dir} holds no .mcap files')
    for path in files:
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise BagInputError(f'{path} is not an MCAP file (it does not start with the MCAP '
                                'magic); nothing was changed')
    return files


def is_intact(bag_dir) -> int | None:
    """
    Return the message count of an intact bag, else None.

    Intact: every file is finished and indexed and metadata.yaml agrees with them, so there is
    nothing to recover.
    """
    bag_dir = Path(bag_dir)
    try:
        files = check_bag(bag_dir)
        meta = yaml.safe_load((bag_dir / METADATA_FILE).read_text())
        info = meta['rosbag2_bagfile_information']
        listed = {f['path']: f['message_count'] for f in info['files']}
    except (BagError, OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    if sorted(listed) != sorted(p.name for p in files):
        return None
    total = 0
    for path in files:
        summary = _intact_summary(path) if has_footer(path) else None
        if summary is None or summary.message_count != listed[path.name]:
            return None
        total += summary.message_count
    return total if total == info.get('message_count') else None


@dataclass
class Salvage:
    """What survives in one MCAP file, read sequentially up to the first damaged record."""

    schemas: dict
    channels: dict
    messages: list
    complete: bool          # the whole file read cleanly, footer included
    error: str = ''
    library: str = ''


def salvage_mcap(path) -> Salvage:
    """
    Read every intact record of an MCAP file, in file order, stopping at the damage.

    Chunks are CRC-checked; a chunk cut short by a kill is not read at all, so every message
    returned comes from a complete chunk (or a complete un-chunked record).
    """
    schemas, channels, messages = {}, {}, []
    complete, error, library = False, '', ''
    with open(path, 'rb') as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 32)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif type(record).__name__ == 'Header':
                    library = record.library
            complete = True
        except (McapError, EOFError, ValueError, struct.error, OSError) as exc:
            error = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
        except Exception as exc:  # zstandard / lz4 errors on a damaged chunk
            error = f'{type(exc).__name__}: {exc}'
    return Salvage(schemas, channels, messages, complete, error, library)


def recover_bag(bag_dir, *, keep_original=True, compression='zstd', chunk_size=1 << 20,
                log=print) -> dict:
    """
    Make a bag readable after its recorder was killed: rewrite damaged files, redo metadata.

    Each .mcap without a valid footer is read up to the damage (:func:`salvage_mcap`) and
    rewritten, indexed, to a temporary file that then replaces it; the damaged original is kept
    as ``<file>.truncated`` unless ``keep_original`` is False. Intact files are left alone.
    metadata.yaml is rebuilt from the files' contents. Returns a report dict.
    """
    bag_dir = Path(bag_dir)
    files = check_bag(bag_dir)
    topics: dict[str, TopicInfo] = {}
    file_infos: list[FileInfo] = []
    report = {'bag': str(bag_dir), 'files': []}
    for path in files:
        if has_footer(path):
            summary = _intact_summary(path)
            if summary is not None:
                report['files'].append({'file': path.name, 'was_complete': True,
                                        'messages': summary.message_count, 'action': 'intact'})
                _merge_summary(topics, summary)
                file_infos.append(summary)
                continue
        salvage = salvage_mcap(path)
        entry = {'file': path.name, 'was_complete': salvage.complete,
                 'messages': len(salvage.messages), 'error': salvage.error}
        if not salvage.messages:
            log(f'{path.name}: nothing recoverable ({salvage.error or "no messages"}); '
                'leaving it out of the bag')
            os.replace(path, path.with_name(path.name + '.truncated'))
            entry['action'] = 'dropped (no complete chunk)'
            report['files'].append(entry)
            continue
        _rewrite(path, salvage, compression, chunk_size, keep_original)
        entry['action'] = 'rewritten' + (f' (original kept as {path.name}.truncated)'
                                         if keep_original else '')
        log(f'{path.name}: recovered {len(salvage.messages)} messages from complete chunks '
            f'(stopped at: {salvage.error or "end of file"})')
        report['files'].append(entry)
        info = FileInfo(path.name)
        for channel in salvage.channels.values():
            _topic_from_channel(topics, channel, salvage.schemas)
        for msg in salvage.messages:
            channel = salvage.channels.get(msg.channel_id)
            if channel is None:
                continue
            t = topics[channel.topic]
            t.message_count += 1
            t.bytes += len(msg.data)
            info.message_count += 1
            info.start = msg.log_time if info.start is None else min(info.start, msg.log_time)
            info.end = msg.log_time if info.end is None else max(info.end, msg.log_time)
        info.size = path.stat().st_size
        file_infos.append(info)
    try:
        os.unlink(bag_dir / RESERVE_FILE)     # the killed recorder's space reserve
    except OSError:
        pass
    custom = dict(read_custom_data(bag_dir) or {})
    custom['recovered'] = time.strftime('%Y-%m-%dT%H:%M:%S%z')
    write_metadata_file(bag_dir, build_metadata(list(topics.values()), file_infos, custom))
    report['message_count'] = sum(t.message_count for t in topics.values())
    report['topics'] = {t.name: t.message_count for t in topics.values()}
    return report


@dataclass
class _FileSummary(FileInfo):
    channels: dict = field(default_factory=dict)
    schemas: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)


def _intact_summary(path: Path):
    """
    Return the message counts and channels of a finished file, from its summary section.

    No message is scanned. None when the file has no readable summary with statistics.
    """
    try:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
    except Exception:
        return None
    if summary is None or summary.statistics is None:
        return None
    st = summary.statistics
    info = _FileSummary(path.name, message_count=st.message_count,
                        start=st.message_start_time if st.message_count else None,
                        end=st.message_end_time if st.message_count else None,
                        size=path.stat().st_size, channels=dict(summary.channels),
                        schemas=dict(summary.schemas), counts=dict(st.channel_message_counts))
    return info


def _merge_summary(topics: dict, summary: _FileSummary):
    for cid, channel in summary.channels.items():
        t = _topic_from_channel(topics, channel, summary.schemas)
        t.message_count += summary.counts.get(cid, 0)


def _topic_from_channel(topics: dict, channel: Channel, schemas: dict) -> TopicInfo:
    t = topics.get(channel.topic)
    if t is None:
        schema = schemas.get(channel.schema_id)
        t = topics[channel.topic] = TopicInfo(
            channel.topic, ros_type_name(schema.name if schema else ''),
            schema.data.decode() if schema else '',
            load_qos_profiles(channel.metadata.get('offered_qos_profiles', '')),
            channel.metadata.get('topic_type_hash', ''))
    return t


def _rewrite(path: Path, salvage: Salvage, compression: str, chunk_size: int,
             keep_original: bool):
    tmp = path.with_name(path.name + '.recovering')
    stream = UnbufferedFile(tmp)
    writer = Writer(stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
    writer.start(profile=PROFILE, library=salvage.library or LIBRARY)
    schema_map, channel_map = {}, {}
    for sid, schema in salvage.schemas.items():
        schema_map[sid] = writer.register_schema(schema.name, schema.encoding, schema.data)
    for cid, channel in salvage.channels.items():
        channel_map[cid] = writer.register_channel(
            channel.topic, channel.message_encoding, schema_map.get(channel.schema_id, 0),
            dict(channel.metadata))
    for msg in salvage.messages:
        if msg.channel_id in channel_map:
            writer.add_message(channel_map[msg.channel_id], msg.log_time, msg.data,
                               msg.publish_time, msg.sequence)
    writer.finish()
    stream.fsync()
    stream.close()
    if keep_original:
        os.replace(path, path.with_name(path.name + '.truncated'))
    os.replace(tmp, path)
