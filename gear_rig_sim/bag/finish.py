"""
Finishing an MCAP file in place after a storage fault.

Index what is on disk, append the summary and the footer. After a write fails (full disk, file-size
limit, I/O error) the writer truncates its file back to the end of the last record that was written
whole (:class:`~.writer.BagWriter` tracks it). :func:`finish_in_place` then reads the file's
top-level records (chunks are not decompressed), builds the chunk indexes and statistics, and
appends DataEnd, the summary section and the footer, so the file is a complete, indexed MCAP again
without rewriting it. That needs only a few kB, which the truncated partial write usually gives
back; if even that cannot be written the file is cut back to the same boundary, and ``recover`` can
finish it later.
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, MessageIndex, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)

from .layout import MCAP_MAGIC, BagError


@dataclass
class FileStats:
    """What :func:`finish_in_place` found on disk."""

    message_count: int = 0
    start: int | None = None
    end: int | None = None
    channel_message_counts: dict = field(default_factory=dict)   # channel id -> messages
    chunks: int = 0


def _chunk_header(body_head: bytes):
    start, end, usize, _crc, clen = struct.unpack_from('<QQQII', body_head)
    compression = body_head[32:32 + clen].decode()
    csize, = struct.unpack_from('<Q', body_head, 32 + clen)
    return start, end, usize, compression, csize


def scan_records(path, end: int):
    """
    Index the top-level records of ``path`` up to byte ``end`` (a record boundary).

    Returns ``(chunk_indexes, stats, metadata_records)``. Raises BagError if the bytes are not
    whole MCAP records up to ``end``.
    """
    indexes: list[ChunkIndex] = []
    stats = FileStats()
    metadata = []
    with open(path, 'rb') as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f'{path}: not an MCAP file')
        pos = len(MCAP_MAGIC)
        current = None
        while pos < end:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                raise BagError(f'{path}: record cut short at byte {pos}')
            op, length = struct.unpack('<BQ', head)
            body_at = pos + 9
            if body_at + length > end:
                raise BagError(f'{path}: record at byte {pos} runs past byte {end}')
            if op == Opcode.CHUNK:
                start, stop, usize, compression, csize = _chunk_header(f.read(min(length, 4096)))
                current = ChunkIndex(message_start_time=start, message_end_time=stop,
                                     chunk_start_offset=pos, chunk_length=9 + length,
                                     message_index_offsets={}, message_index_length=0,
                                     compression=compression, compressed_size=csize,
                                     uncompressed_size=usize)
                indexes.append(current)
            elif op == Opcode.MESSAGE_INDEX and current is not None:
                mi = MessageIndex.read(ReadDataStream(io.BytesIO(f.read(length))))
                current.message_index_offsets[mi.channel_id] = pos
                current.message_index_length += 9 + length
                n = len(mi.records)
                stats.channel_message_counts[mi.channel_id] = (
                    stats.channel_message_counts.get(mi.channel_id, 0) + n)
                stats.message_count += n
            elif op == Opcode.METADATA:
                md = Metadata.read(ReadDataStream(io.BytesIO(f.read(length))))
                metadata.append(MetadataIndex(offset=pos, length=9 + length, name=md.name))
            elif op in (Opcode.DATA_END, Opcode.FOOTER):
                raise BagError(f'{path}: already finished')
            pos = body_at + length
    # a chunk without message indexes (cut before them) would be unindexed: not counted
    indexes = [c for c in indexes if c.message_index_offsets]
    if indexes:
        stats.start = min(c.message_start_time for c in indexes)
        stats.end = max(c.message_end_time for c in indexes)
    stats.chunks = len(indexes)
    return indexes, stats, metadata


def _summary(schemas, channels, statistics, indexes, metadata_indexes, summary_start: int):
    builder = RecordBuilder()
    offsets = []

    def group(opcode, records):
        start = builder.count
        for r in records:
            r.write(builder)
        if builder.count > start:
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=builder.count - start))
    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, channels)
    group(Opcode.STATISTICS, [statistics])
    group(Opcode.CHUNK_INDEX, indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    offset_start = summary_start + builder.count
    for o in offsets:
        o.write(builder)
    data = builder.end()
    crc = zlib.crc32(data)
    crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start),
                     crc)
    footer = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=offset_start,
           summary_crc=crc).write(footer)
    return data + footer.end() + MCAP_MAGIC


def finish_in_place(path, end: int, schemas: list[Schema], channels: list[Channel],
                    metadata: dict[str, dict] | None = None) -> FileStats:
    """
    Cut ``path`` at ``end`` (a record boundary) and append DataEnd, summary and footer.

    ``schemas`` and ``channels`` are the records the writer registered in this file (they sit
    inside its chunks, which are not decompressed here); ``metadata`` is appended as metadata
    records first. On an OSError the file is cut back to ``end`` again and the error raised.
    """
    indexes, stats, metadata_indexes = scan_records(path, end)
    statistics = Statistics(
        message_count=stats.message_count, schema_count=len(schemas),
        channel_count=len(channels), attachment_count=0,
        metadata_count=len(metadata_indexes) + len(metadata or {}), chunk_count=len(indexes),
        message_start_time=stats.start or 0, message_end_time=stats.end or 0,
        channel_message_counts=dict(stats.channel_message_counts))
    fd = os.open(path, os.O_WRONLY)
    try:
        os.ftruncate(fd, end)
        data = RecordBuilder()
        pos = end
        for name, values in (metadata or {}).items():
            start = data.count
            Metadata(name=name, metadata=values).write(data)
            metadata_indexes.append(MetadataIndex(offset=pos + start, length=data.count - start,
                                                  name=name))
        DataEnd(data_section_crc=0).write(data)
        tail = data.end()
        tail += _summary(schemas, channels, statistics, indexes, metadata_indexes, pos + len(tail))
        view = memoryview(tail)
        os.lseek(fd, end, os.SEEK_SET)
        try:
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except OSError:
            os.ftruncate(fd, end)
            raise
    finally:
        os.close(fd)
    return stats
