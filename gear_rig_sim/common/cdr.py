"""
Read the few fields the recorder needs straight from CDR bytes, without deserializing.

CDR (XCDR1, what ROS 2 puts on the wire) starts with a 4-byte encapsulation header; byte 1 is 1
for little endian and 0 for big endian. Alignment is relative to the end of that header.

- A message whose first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``
  (JointState, DiagnosticArray, rosgraph_msgs/Clock) has its stamp at bytes 4..12:
  int32 sec, uint32 nanosec.
- ``dte_batch`` (std_msgs/Float64MultiArray) is walked through its layout (the dimension labels
  are variable-length strings) to the float64 data; only the header values are read.
  ``dte_bundle`` is read the same way, its dimension sizes splitting the data into batches.
"""
from __future__ import annotations

import struct

from .interface import DTE_HEADER_SIZE, H_DT, H_FIRST_TIME, H_SEQUENCE

_LE_TIME = struct.Struct('<iI')
_BE_TIME = struct.Struct('>iI')


def _endian(data) -> str:
    return '<' if data[1] == 1 else '>'


def stamp_ns(data) -> int | None:
    """Return the leading Header/Time stamp in ns, or None if the buffer is too short."""
    if len(data) < 12:
        return None
    sec, nsec = (_LE_TIME if data[1] == 1 else _BE_TIME).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def _align(pos: int, n: int) -> int:
    # positions are absolute in the buffer; alignment counts from offset 4
    rel = pos - 4
    return pos + ((-rel) % n)


def _data_start(data, sizes: list | None = None):
    """
    (endianness, layout.data_offset, value count, byte offset of data[0]).

    ``sizes``, if given, receives each ``layout.dim[i].size``.
    """
    e = _endian(data)
    u32 = struct.Struct(e + 'I')
    pos = 4
    (ndim,) = u32.unpack_from(data, pos)
    pos += 4
    if ndim > 64:
        raise ValueError('implausible dimension count')
    for _ in range(ndim):
        (slen,) = u32.unpack_from(data, pos)
        pos += 4 + slen
        pos = _align(pos, 4)
        if sizes is not None:
            sizes.append(u32.unpack_from(data, pos)[0])
        pos += 8          # size, stride
    (data_offset,) = u32.unpack_from(data, pos)
    pos += 4
    (n,) = u32.unpack_from(data, pos)
    pos += 4
    pos = _align(pos, 8)
    if pos + 8 * n > len(data):
        raise ValueError('truncated data')
    return e, data_offset, n, pos


def float64_multiarray_values(data):
    """
    Return (layout.data_offset, all data values) of a serialized std_msgs/Float64MultiArray.

    The values are a read-only numpy float64 view: no copy, no full deserialization.
    """
    import numpy as np
    e, data_offset, n, pos = _data_start(data)
    return data_offset, np.frombuffer(data, dtype=np.dtype(e + 'f8'), count=n, offset=pos)


def float64_multiarray_header(data, count: int = DTE_HEADER_SIZE):
    """
    Return (data_offset, value count, the first ``count`` values) of a Float64MultiArray.

    None if the bytes are malformed or too short.
    """
    try:
        e, data_offset, n, pos = _data_start(data)
        k = min(count, n)
        values = struct.unpack_from(f'{e}{k}d', data, pos)
        return data_offset, n, values
    except (struct.error, IndexError, ValueError):
        return None


def dte_batch_peek(data):
    """
    (sequence, sim time of the last sample [ns]) of a dte_batch message, or None.

    The last sample's time is ``H_FIRST_TIME + (n - 1) * H_DT`` with n the sample count: the
    sim time the batch ends at, i.e. the tick's end, the time the other rig topics are stamped.
    """
    parsed = float64_multiarray_header(data)
    if parsed is None:
        return None
    _, n, h = parsed
    if len(h) < DTE_HEADER_SIZE:
        return None
    samples = n - DTE_HEADER_SIZE
    t_last = h[H_FIRST_TIME] + max(samples - 1, 0) * h[H_DT]
    return int(h[H_SEQUENCE]), int(round(t_last * 1e9))


def split_dte_batch(data):
    """(header, samples) of a serialized ``dte_batch`` message (read-only views, no copy)."""
    offset, values = float64_multiarray_values(data)
    if offset < DTE_HEADER_SIZE or offset > values.size:
        raise ValueError(f'data_offset {offset} is not a dte_batch header')
    return values[:offset], values[offset:]


def split_dte_bundle(data):
    """
    Return (header, samples) of every dte_batch in a serialized ``dte_bundle`` (views, no copy).

    Raises ValueError if the sizes do not add up to the data or a part is not a batch.
    """
    import numpy as np
    sizes: list = []
    e, data_offset, n, pos = _data_start(data, sizes)
    if data_offset != 0 or sum(sizes) != n:
        raise ValueError(f'dimension sizes {sum(sizes)} do not add up to {n} values')
    values = np.frombuffer(data, dtype=np.dtype(e + 'f8'), count=n, offset=pos)
    parts, start = [], 0
    for size in sizes:
        if size < DTE_HEADER_SIZE:
            raise ValueError(f'a part of {size} values has no dte_batch header')
        parts.append((values[start:start + DTE_HEADER_SIZE],
                      values[start + DTE_HEADER_SIZE:start + size]))
        start += size
    return parts


def joint_state_fields(data):
    """
    (stamp [ns], names, position, velocity, effort) of a serialized sensor_msgs/JointState.

    The three arrays are read-only numpy float64 views into ``data`` (no copy). Raises
    ValueError if the bytes are malformed or cut short.
    """
    import numpy as np
    try:
        e = _endian(data)
        u32 = struct.Struct(e + 'I')
        stamp = stamp_ns(data)
        if stamp is None:
            raise ValueError('shorter than a header stamp')
        (slen,) = u32.unpack_from(data, 12)       # header.frame_id, NUL included
        pos = _align(16 + slen, 4)
        (count,) = u32.unpack_from(data, pos)
        pos += 4
        if count > 100_000:
            raise ValueError('implausible name count')
        names = []
        for _ in range(count):
            pos = _align(pos, 4)
            (slen,) = u32.unpack_from(data, pos)
            pos += 4
            if slen == 0 or pos + slen > len(data):
                raise ValueError('truncated name')
            names.append(bytes(data[pos:pos + slen - 1]).decode('utf-8', 'replace'))
            pos += slen
        arrays = []
        for _ in range(3):
            pos = _align(pos, 4)
            (n,) = u32.unpack_from(data, pos)
            pos += 4
            if n:
                pos = _align(pos, 8)
            if pos + 8 * n > len(data):
                raise ValueError('truncated array')
            arrays.append(np.frombuffer(data, dtype=np.dtype(e + 'f8'), count=n, offset=pos))
            pos += 8 * n
    except struct.error as exc:
        raise ValueError(f'malformed JointState: {exc}') from None
    return (stamp, names, *arrays)
