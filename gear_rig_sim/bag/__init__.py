"""rosbag2-compatible MCAP bags without rosbag2: writing, splitting, metadata and recovery.

Nothing here imports rclpy: the recorder node feeds serialized CDR bytes in, and the same code
serves the benchmark, ``recover`` and the tests.

A bag is a directory (what ``ros2 bag record -s mcap`` makes)::

    <bag>/metadata.yaml        rosbag2 metadata, version 9 (the Jazzy format)
    <bag>/<bag>_0.mcap         MCAP, profile ``ros2``: ``ros2msg`` schemas with nested
    <bag>/<bag>_1.mcap ...     definitions, ``cdr`` messages, channel metadata
                               ``offered_qos_profiles`` (+ ``topic_type_hash``)
    <bag>/summary.json         the recorder's own summary: counts, bytes, drops

Chunk compression (zstd, lz4 or none) happens inside the MCAP chunks, as rosbag2's MCAP plugin
does with its storage presets; ``compression_mode`` in metadata.yaml therefore stays empty (that
field means rosbag2's whole-file or per-message compression, which ``ros2 bag play`` would try to
undo).

Durability: the writer never buffers finished chunks in user space. Every completed chunk goes
to the kernel with ``os.write`` as soon as it is built, so a SIGKILL loses only the chunk that was
still being filled (bounded by ``chunk_size`` and by how often the owner calls :meth:`flush`).
:func:`recover_bag` rebuilds indexed files and metadata.yaml from what survived.
"""
from __future__ import annotations

import json
import os
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

METADATA_VERSION = 9          # rosbag2 on Jazzy writes version 9
ROS_DISTRO = 'jazzy'
STORAGE_ID = 'mcap'
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = 'gear_rig_sim recorder (mcap-python)'
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}
MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8   # opcode, length, channel, seq, log, publish
DEFINITION_SEPARATOR = '=' * 80

PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))

# RMW_DURATION_INFINITE as rosbag2 writes it (rmw_time_t {sec, nsec}).
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}


class BagError(RuntimeError):
    """A bag cannot be written, read or recovered as asked."""


# ----------------------------------------------------------------------------------------
# Message definitions (ros2msg with nested definitions)
# ----------------------------------------------------------------------------------------

def split_type_name(type_name: str) -> tuple[str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> ('sensor_msgs', 'JointState')."""
    parts = type_name.strip().split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise BagError(f'{type_name!r} is not a message type name (pkg/msg/Type)')


def share_prefixes() -> list[Path]:
    """Where <prefix>/share/<pkg>/msg/*.msg may live: AMENT_PREFIX_PATH, then this Python's."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    seen, out = set(), []
    for p in prefixes:
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out


def find_msg_file(pkg: str, name: str) -> Path:
    for prefix in share_prefixes():
        candidate = prefix / 'share' / pkg / 'msg' / f'{name}.msg'
        if candidate.is_file():
            return candidate
    raise BagError(f'no definition for {pkg}/msg/{name}: {pkg}/msg/{name}.msg is in no '
                   f'share/ of {", ".join(str(p) for p in share_prefixes())}')


def field_types(text: str, pkg: str) -> list[tuple[str, str]]:
    """Non-primitive field types of a .msg text, as (pkg, Type), in order of appearance."""
    out = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        base = line.split()[0]
        base = base.split('[', 1)[0].split('<=', 1)[0]
        if base in PRIMITIVE_TYPES:
            continue
        if '/' in base:
            dep_pkg, dep_name = split_type_name(base)
        elif base == 'Header':
            dep_pkg, dep_name = 'std_msgs', 'Header'
        else:
            dep_pkg, dep_name = pkg, base
        out.append((dep_pkg, dep_name))
    return out


def message_definition(type_name: str) -> str:
    """The full ros2msg schema text: the type's .msg, then every nested type once.

    Nested definitions follow, depth first, each after a line of 80 ``=`` and ``MSG: pkg/Type``,
    the layout rosbag2's MCAP plugin writes and mcap-ros2-support / Rerun / Foxglove parse.
    """
    pkg, name = split_type_name(type_name)
    root = find_msg_file(pkg, name).read_text()
    parts = [root.rstrip('\n') + '\n']
    seen = {(pkg, name)}

    def visit(text, text_pkg):
        for dep in field_types(text, text_pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = find_msg_file(*dep).read_text()
            parts.append(f'{DEFINITION_SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n'
                         + dep_text.rstrip('\n') + '\n')
            visit(dep_text, dep[0])

    visit(root, pkg)
    return ''.join(parts)


def first_field_is_time(type_name: str) -> bool:
    """True if the message starts with a std_msgs/Header or a builtin_interfaces/Time.

    Then bytes 4..12 of its CDR encoding are the stamp (int32 sec, uint32 nanosec).
    """
    try:
        pkg, name = split_type_name(type_name)
        text = find_msg_file(pkg, name).read_text()
    except BagError:
        return False
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        if '=' in line:
            continue  # a constant (TYPE NAME=VALUE), not a field
        return line.split()[0] in ('std_msgs/Header', 'Header', 'builtin_interfaces/Time')
    return False


# ----------------------------------------------------------------------------------------
# QoS in rosbag2's metadata format (version 9: policy names as strings)
# ----------------------------------------------------------------------------------------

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
    """The channel-metadata string: the YAML list rosbag2 stores in ``offered_qos_profiles``."""
    if not profiles:
        return ''
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False)


def load_qos_profiles(text: str) -> list[dict]:
    if not text:
        return []
    loaded = yaml.safe_load(text)
    return list(loaded) if isinstance(loaded, list) else []


# ----------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------

class _UnbufferedFile:
    """A write-through file for mcap.Writer: every record batch goes straight to os.write.

    mcap.Writer writes only whole records (a chunk and its message indexes at once), so with
    no user-space buffer everything it wrote survives a SIGKILL of this process.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self):
        pass

    def fsync(self):
        os.fsync(self._fd)

    def close(self):
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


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


class BagWriter:
    """Writes one rosbag2 bag directory of MCAP files.

    ``chunk_size``: uncompressed bytes of messages per chunk. ``max_bag_size``: start a new file
    once the current one holds this many bytes (0: never; files overshoot by at most one chunk,
    since a file is cut only between chunks). ``max_bag_duration``: start a new file once the
    current one spans this many seconds of log time (0: never).

    Log times must be non-decreasing: :meth:`write` refuses anything else (the recorder clamps).
    """

    def __init__(self, path, *, compression='zstd', chunk_size=1 << 20, max_bag_size=0,
                 max_bag_duration=0.0, custom_data=None):
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise BagError(f'compression {compression!r} is not one of {", ".join(COMPRESSIONS)}')
        if chunk_size < 1:
            raise BagError(f'chunk_size {chunk_size} must be >= 1 byte')
        if max_bag_size < 0 or max_bag_duration < 0:
            raise BagError('max_bag_size and max_bag_duration must be >= 0 (0: no splitting)')
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'{self.path} already exists and is not an empty directory; '
                           'choose another output name')
        self.path.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(round(max_bag_duration * 1e9))
        self.custom_data = dict(custom_data or {})
        self.topics: list[TopicInfo] = []
        self.files: list[FileInfo] = []
        self.last_log_time: int | None = None
        self.chunks_written = 0
        self._writer: Writer | None = None
        self._stream: _UnbufferedFile | None = None
        self._channel_ids: dict[int, int] = {}      # topic index -> channel id in this file
        self._schema_ids: dict[str, int] = {}       # type -> schema id in this file
        self._pending = 0                           # bytes in the chunk being built
        self._pending_messages = 0
        self._closed = False
        self._open_file()

    # --- files ---
    def _file_name(self, index: int) -> str:
        return f'{self.path.name}_{index}.mcap'

    def _open_file(self):
        info = FileInfo(self._file_name(len(self.files)))
        self._stream = _UnbufferedFile(self.path / info.path)
        # chunk_size is handled here (see write()), so mcap.Writer never cuts a chunk itself.
        self._writer = Writer(self._stream, chunk_size=1 << 62,
                              compression=COMPRESSIONS[self.compression])
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._channel_ids = {}
        self._schema_ids = {}
        self.files.append(info)
        for index in range(len(self.topics)):
            self._register(index)

    def _register(self, index: int):
        topic = self.topics[index]
        schema_id = self._schema_ids.get(topic.type)
        if schema_id is None:
            if topic.definition:
                schema_id = self._writer.register_schema(
                    name=topic.type, encoding=SCHEMA_ENCODING, data=topic.definition.encode())
            else:
                schema_id = 0
            self._schema_ids[topic.type] = schema_id
        metadata = {'offered_qos_profiles': dump_qos_profiles(topic.qos_profiles),
                    'topic_type_hash': topic.type_hash}
        self._channel_ids[index] = self._writer.register_channel(
            topic=topic.name, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
            metadata=metadata)

    def _close_file(self):
        self._finish_chunk()
        info = self.files[-1]
        self._writer.add_metadata('rosbag2', {
            'serialized_metadata': yaml.safe_dump(self._metadata()['rosbag2_bagfile_information'],
                                                  sort_keys=False)})
        self._writer.finish()
        self._stream.fsync()
        self._stream.close()
        info.size = (self.path / info.path).stat().st_size
        self._writer = None
        self._stream = None

    def split(self):
        """Close the current file (indexed) and continue in a new one."""
        self._close_file()
        self._open_file()
        self.write_metadata()

    # --- topics and messages ---
    def add_topic(self, name: str, msg_type: str, definition: str, qos_profiles=(),
                  type_hash: str = '') -> int:
        """Register a topic (a channel in every file from now on); returns its index."""
        if self._closed:
            raise BagError('bag is closed')
        for i, t in enumerate(self.topics):
            if t.name == name:
                if t.type != msg_type:
                    raise BagError(f'topic {name} already recorded as {t.type}, not {msg_type}')
                return i
        self.topics.append(TopicInfo(name, msg_type, definition, list(qos_profiles), type_hash))
        index = len(self.topics) - 1
        self._register(index)
        return index

    def write(self, topic: int, log_time: int, data, publish_time: int | None = None,
              sequence: int = 0):
        """Append one serialized message. ``log_time`` in ns, never below the previous one."""
        if self.last_log_time is not None and log_time < self.last_log_time:
            raise BagError(f'log time {log_time} ns is before the previous {self.last_log_time} '
                           'ns; a bag must be in log-time order')
        info = self.files[-1]
        if info.message_count and (
                (self.max_bag_size and self._stream.tell() >= self.max_bag_size)
                or (self.max_bag_duration_ns
                    and log_time - info.start >= self.max_bag_duration_ns)):
            self.split()
            info = self.files[-1]
        self._writer.add_message(self._channel_ids[topic], log_time, data,
                                 log_time if publish_time is None else publish_time,
                                 sequence & 0xFFFFFFFF)
        size = len(data)
        t = self.topics[topic]
        t.message_count += 1
        t.bytes += size
        if t.first_log_time is None:
            t.first_log_time = log_time
        t.last_log_time = log_time
        info.message_count += 1
        if info.start is None:
            info.start = log_time
        info.end = log_time
        self.last_log_time = log_time
        self._pending += size + MESSAGE_RECORD_OVERHEAD
        self._pending_messages += 1
        if self._pending >= self.chunk_size:
            self._finish_chunk()

    def _finish_chunk(self):
        if self._pending_messages:
            self._writer.flush()   # compresses the chunk and writes it with its message index
            self.chunks_written += 1
        self._pending = 0
        self._pending_messages = 0

    def flush(self):
        """Write the chunk being built now (bounds what a SIGKILL can lose)."""
        if not self._closed:
            self._finish_chunk()

    @property
    def pending_messages(self) -> int:
        return self._pending_messages

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics)

    @property
    def bytes_on_disk(self) -> int:
        done = sum(f.size for f in self.files[:-1])
        return done + (self._stream.tell() if self._stream else self.files[-1].size)

    # --- metadata ---
    def _metadata(self) -> dict:
        return build_metadata(self.topics, self.files, self.custom_data)

    def write_metadata(self):
        write_metadata_file(self.path, self._metadata())

    def close(self):
        """Finish the file (chunk, index, summary) and write metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._close_file()
        self._closed = True
        self.write_metadata()

    @property
    def closed(self) -> bool:
        return self._closed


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


def write_metadata_file(bag_dir: Path, metadata: dict):
    """Write metadata.yaml atomically (tmp + rename), so a reader never sees half a file."""
    bag_dir = Path(bag_dir)
    tmp = bag_dir / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(metadata, sort_keys=False, default_flow_style=False))
    os.replace(tmp, bag_dir / 'metadata.yaml')


def write_json(path: Path, data: dict):
    tmp = Path(str(path) + '.tmp')
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + '\n')
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------
# Reading back and recovery
# ----------------------------------------------------------------------------------------

def mcap_files(bag_dir) -> list[Path]:
    """The bag's .mcap files in split order (<name>_<index>.mcap sorts by index)."""
    def key(p: Path):
        stem = p.stem.rsplit('_', 1)
        return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else 1 << 30, p.name)
    return sorted(Path(bag_dir).glob('*.mcap'), key=key)


def has_footer(path) -> bool:
    """True if the file ends with the MCAP magic (a writer finished it)."""
    magic = b'\x89MCAP0\r\n'
    size = os.path.getsize(path)
    if size < 2 * len(magic):
        return False
    with open(path, 'rb') as f:
        f.seek(-len(magic), os.SEEK_END)
        return f.read() == magic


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
    """Read every intact record of an MCAP file, in file order, stopping at the damage.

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
    """Make a bag readable after its recorder was killed: rewrite damaged files, redo metadata.

    Each .mcap without a valid footer is read up to the damage (:func:`salvage_mcap`) and
    rewritten, indexed, to a temporary file that then replaces it; the damaged original is kept
    as ``<file>.truncated`` unless ``keep_original`` is False. Intact files are left alone.
    metadata.yaml is rebuilt from the files' contents. Returns a report dict.
    """
    bag_dir = Path(bag_dir)
    files = mcap_files(bag_dir)
    if not files:
        raise BagError(f'{bag_dir} holds no .mcap files')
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
    old_custom = None
    meta_path = bag_dir / 'metadata.yaml'
    if meta_path.exists():
        try:
            old_custom = yaml.safe_load(meta_path.read_text())[
                'rosbag2_bagfile_information'].get('custom_data')
        except Exception:
            old_custom = None
    custom = dict(old_custom or {})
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
    """Counts and channels of a finished file from its summary section (no message scan)."""
    from mcap.reader import make_reader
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
            channel.topic, _ros_type(schema.name if schema else ''),
            schema.data.decode() if schema else '',
            load_qos_profiles(channel.metadata.get('offered_qos_profiles', '')),
            channel.metadata.get('topic_type_hash', ''))
    return t


def _ros_type(schema_name: str) -> str:
    """Schema names are 'pkg/msg/Type' (rosbag2) or 'pkg/Type'; metadata wants pkg/msg/Type."""
    if not schema_name:
        return ''
    try:
        pkg, name = split_type_name(schema_name)
    except BagError:
        return schema_name
    return f'{pkg}/msg/{name}'


def _rewrite(path: Path, salvage: Salvage, compression: str, chunk_size: int,
             keep_original: bool):
    tmp = path.with_name(path.name + '.recovering')
    stream = _UnbufferedFile(tmp)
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
