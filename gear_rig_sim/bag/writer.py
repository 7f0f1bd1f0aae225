"""
BagWriter: one rosbag2 bag directory of MCAP files, written so that a kill loses little.

Durability: the writer never buffers finished chunks in user space. Every completed chunk goes
to the kernel with ``os.write`` as soon as it is built, so a SIGKILL loses only the chunk that was
still being filled (bounded by ``chunk_size`` and by how often the owner calls
:meth:`BagWriter.flush`). :func:`gear_rig_sim.bag.recover.recover_bag` rebuilds indexed files and
metadata.yaml from what survived.

Storage faults: an OSError while writing (ENOSPC, EFBIG under a file-size limit, EIO, a split
file that cannot be created) makes the writer stop for good. It frees the space it holds in
reserve (``.space_reserve``, RESERVE_BYTES, made at start so that a full disk still has room for
the closing writes), cuts the current file back to
the end of the last record written whole, tries to finish it in place
(:func:`.finish.finish_in_place`: index, summary, footer), corrects its counts to what is on
disk, writes metadata.yaml, and raises :class:`StorageFault`; every later call raises it again.
:attr:`BagWriter.fault` says what happened and whether the last file still needs ``recover``.

The writer takes serialized CDR bytes and never looks inside them; the schema text and type hash
of a topic come from the caller (the recorder takes them from :mod:`.msgdefs`).
"""
from __future__ import annotations

import errno
import os
from pathlib import Path

from mcap.records import Channel, Schema
from mcap.writer import Writer

from ..common.files import os_error_text
from .finish import finish_in_place

from .layout import (COMPRESSIONS, LIBRARY, MESSAGE_ENCODING, PROFILE, RESERVE_BYTES,
                     RESERVE_FILE, SCHEMA_ENCODING, BagError, mcap_file_name)
from .metadata import (FileInfo, TopicInfo, build_metadata, serialized_bag_info,
                       write_metadata_file)
from .qos import dump_qos_profiles

MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8   # opcode, length, channel, seq, log, publish


class StorageFault(BagError):
    """
    Writing the bag failed with an OSError; the bag was closed with what is on disk.

    ``errno_name`` (ENOSPC, EFBIG, EIO, ...), ``reason`` (the OS's text), ``file`` (the file the
    write went to), ``operation``, ``finished`` (the last .mcap was finished in place: the bag
    is readable as it is), ``metadata_written`` (metadata.yaml is up to date) and ``lost``
    (messages that were handed to the writer but are not on disk).
    """

    def __init__(self, operation: str, file: str, exc: OSError):
        self.errno = exc.errno
        self.errno_name = errno.errorcode.get(exc.errno, str(exc.errno))
        self.reason = os_error_text(exc)
        self.operation = operation
        self.file = file
        self.finished = False
        self.metadata_written = False
        self.lost = 0
        super().__init__(f'{operation} {file}: {self.reason} ({self.errno_name})')

    def as_dict(self) -> dict:
        return {'errno': self.errno_name, 'reason': self.reason, 'operation': self.operation,
                'file': self.file, 'last_file_finished': self.finished,
                'metadata_written': self.metadata_written, 'messages_lost_in_writer': self.lost,
                'needs_recover': not self.finished}


class UnbufferedFile:
    """
    A write-through file for mcap.Writer: every record batch goes straight to os.write.

    mcap.Writer writes only whole records (a chunk and its message indexes at once), so with
    no user-space buffer everything it wrote survives a SIGKILL of this process.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    @property
    def fd(self) -> int:
        return self._fd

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


class BagWriter:
    """
    Writes one rosbag2 bag directory of MCAP files.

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
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f'cannot create {self.path}: {os_error_text(exc)}') from None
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
        self._stream: UnbufferedFile | None = None
        self._channel_ids: dict[int, int] = {}      # topic index -> channel id in this file
        self._schema_ids: dict[str, int] = {}       # type -> schema id in this file
        self._pending = 0                           # bytes in the chunk being built
        self._pending_messages = 0
        self._pending_topics: dict[int, list] = {}  # topic index -> [messages, bytes] not on disk
        self._flushed_end: int | None = None       # last log time on disk in this file
        self._good_end = 0                          # end of the last whole record in this file
        self._records: tuple[list, list] = ([], [])   # this file's Schema and Channel records
        self._closed = False
        self.fault: StorageFault | None = None
        self._reserve = self._make_reserve()
        try:
            self._open_file()
        except OSError as exc:
            raise BagError(f'cannot write {self.path / mcap_file_name(self.path, 0)}: '
                           f'{os_error_text(exc)}') from None

    # --- files ---
    def _open_file(self):
        info = FileInfo(mcap_file_name(self.path, len(self.files)))
        stream = UnbufferedFile(self.path / info.path)
        # chunk_size is handled here (see write()), so mcap.Writer never cuts a chunk itself.
        writer = Writer(stream, chunk_size=1 << 62, compression=COMPRESSIONS[self.compression])
        try:
            writer.start(profile=PROFILE, library=LIBRARY)
        except OSError:          # not even the header fits: as if the file had never been begun
            stream.close()
            try:
                os.unlink(self.path / info.path)
            except OSError:
                pass
            raise
        self._stream, self._writer = stream, writer
        self._good_end = self._stream.tell()
        self._flushed_end = None
        self._channel_ids = {}
        self._schema_ids = {}
        self._records = ([], [])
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
                self._records[0].append(Schema(id=schema_id, name=topic.type,
                                               encoding=SCHEMA_ENCODING,
                                               data=topic.definition.encode()))
            else:
                schema_id = 0
            self._schema_ids[topic.type] = schema_id
        metadata = {'offered_qos_profiles': dump_qos_profiles(topic.qos_profiles),
                    'topic_type_hash': topic.type_hash}
        self._channel_ids[index] = self._writer.register_channel(
            topic=topic.name, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
            metadata=metadata)
        self._records[1].append(Channel(id=self._channel_ids[index], topic=topic.name,
                                        message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
                                        metadata=metadata))

    def _close_file(self):
        self._finish_chunk()
        info = self.files[-1]
        self._writer.add_metadata('rosbag2',
                                  {'serialized_metadata': serialized_bag_info(self._metadata())})
        self._writer.finish()
        self._stream.fsync()
        self._stream.close()
        info.size = (self.path / info.path).stat().st_size
        self._writer = None
        self._stream = None

    def split(self):
        """Close the current file (indexed) and continue in a new one."""
        with self._storage('split'):
            self._split()

    def _split(self):
        self._close_file()
        self._open_file()
        self.write_metadata()

    # --- topics and messages ---
    def add_topic(self, name: str, msg_type: str, definition: str, qos_profiles=(),
                  type_hash: str = '') -> int:
        """Register a topic (a channel in every file from now on); returns its index."""
        if self.fault is not None:
            raise self.fault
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
        if self.fault is not None:
            raise self.fault
        if self.last_log_time is not None and log_time < self.last_log_time:
            raise BagError(f'log time {log_time} ns is before the previous {self.last_log_time} '
                           'ns; a bag must be in log-time order')
        info = self.files[-1]
        if info.message_count and (
                (self.max_bag_size and self._stream.tell() >= self.max_bag_size)
                or (self.max_bag_duration_ns
                    and log_time - info.start >= self.max_bag_duration_ns)):
            with self._storage('split'):
                self._split()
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
        pending = self._pending_topics.setdefault(topic, [0, 0])
        pending[0] += 1
        pending[1] += size
        if self._pending >= self.chunk_size:
            with self._storage('write'):
                self._finish_chunk()

    def _finish_chunk(self):
        if self._pending_messages:
            self._writer.flush()   # compresses the chunk and writes it with its message index
            self.chunks_written += 1
            self._good_end = self._stream.tell()
            self._flushed_end = self.files[-1].end
        self._pending = 0
        self._pending_messages = 0
        self._pending_topics = {}

    def flush(self):
        """Write the chunk being built now (bounds what a SIGKILL can lose)."""
        if self.fault is not None:
            raise self.fault
        if not self._closed:
            with self._storage('write'):
                self._finish_chunk()

    # --- storage faults
    def _storage(self, operation: str):
        return _StorageGuard(self, operation)

    def _make_reserve(self) -> Path | None:
        path = self.path / RESERVE_FILE
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.write(fd, bytes(RESERVE_BYTES))      # real blocks, not a sparse file
            finally:
                os.close(fd)
            return path
        except OSError:              # best effort: a disk that is full already gets none
            try:
                os.unlink(path)
            except OSError:
                pass
            return None

    def _free_reserve(self):
        if self._reserve is not None:
            try:
                os.unlink(self._reserve)
            except OSError:
                pass
            self._reserve = None

    def _on_fault(self, operation: str, exc: OSError) -> StorageFault:
        """Stop for good after ``exc``: keep what is on disk readable, see the module doc."""
        self._free_reserve()
        target = exc.filename or (self.path / self.files[-1].path if self.files else self.path)
        fault = StorageFault(operation, str(target), exc)
        self.fault = fault
        self._closed = True
        # what was handed over but is not on disk: the chunk being built (or being written)
        info = self.files[-1]
        for index, (n, size) in self._pending_topics.items():
            self.topics[index].message_count -= n
            self.topics[index].bytes -= size
        fault.lost = self._pending_messages
        info.message_count -= self._pending_messages
        self._pending = self._pending_messages = 0
        self._pending_topics = {}
        if info.message_count <= 0:
            info.message_count, info.start, info.end = 0, None, None
        else:
            info.end = self._flushed_end
        if self._stream is not None:
            path = self.path / info.path
            records = ([], []) if info.message_count == 0 else self._records
            try:
                finish_in_place(path, self._good_end, *records, metadata={
                    'rosbag2': {'serialized_metadata': serialized_bag_info(self._metadata())}})
                fault.finished = True
            except (OSError, BagError):
                try:                  # leave it cut at a record boundary: recover finishes it
                    os.truncate(path, self._good_end)
                except OSError:
                    pass
            self._stream.close()
            self._stream = None
            self._writer = None
            try:
                info.size = path.stat().st_size
            except OSError:
                pass
        else:
            fault.finished = True     # the failed file was never opened: the others are closed
        try:
            self.write_metadata()
            fault.metadata_written = True
        except OSError:
            pass
        return fault

    @property
    def pending_messages(self) -> int:
        return self._pending_messages

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics)

    @property
    def bytes_on_disk(self) -> int:
        if self._stream is None:
            return sum(f.size for f in self.files)
        done = sum(f.size for f in self.files[:-1])
        return done + (self._stream.tell() if self._stream else self.files[-1].size)

    # --- metadata ---
    def _metadata(self) -> dict:
        return build_metadata(self.topics, self.files, self.custom_data)

    def write_metadata(self):
        write_metadata_file(self.path, self._metadata())

    def close(self):
        """
        Finish the file (chunk, index, summary) and write metadata.yaml.

        Idempotent; after a storage fault it does nothing (the fault already closed what could be
        closed).
        """
        if self._closed:
            return
        with self._storage('close'):
            self._close_file()
            self._closed = True
            self._free_reserve()
            self.write_metadata()

    @property
    def closed(self) -> bool:
        return self._closed


class _StorageGuard:
    """``with writer._storage(op):`` turns an OSError into the writer's :class:`StorageFault`."""

    def __init__(self, writer: BagWriter, operation: str):
        self.writer = writer
        self.operation = operation

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, OSError) and self.writer.fault is None:
            raise self.writer._on_fault(self.operation, exc) from exc
        return False
