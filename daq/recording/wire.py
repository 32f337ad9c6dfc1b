"""Protobuf wire format, read with numpy: one message's top-level fields, and every varint of packed fields at once.

The device blocks (`daq.recording.binary`) are decoded from these, not field by
field through the protobuf runtime: a topic's packed fields are concatenated and
their varints decoded in one numpy pass. Anything that is not well-formed raises
ValueError (the reader names the file and the damage).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise ValueError("a varint longer than 10 bytes")


def walk(buf: bytes) -> dict[int, Any]:
    """The top-level fields of one protobuf message: number -> [bytes] (length-delimited) or int (varint)."""
    out: dict[int, Any] = {}
    pos, end = 0, len(buf)
    while pos < end:
        tag = buf[pos]
        pos += 1
        if tag >= 0x80:  # field numbers from 16 on (none in these schemas, but valid protobuf)
            tag, pos = _varint(buf, pos - 1)
        kind = tag & 7
        if kind == 2:
            length = buf[pos]
            pos += 1
            if length >= 0x80:
                length, pos = _varint(buf, pos - 1)
            stop = pos + length
            if stop > end:
                raise ValueError("a field runs past the end of its message")
            parts = out.get(tag >> 3)
            if parts is None:
                out[tag >> 3] = [buf[pos:stop]]
            elif isinstance(parts, list):
                parts.append(buf[pos:stop])
            else:
                raise ValueError(f"field {tag >> 3} is both a varint and length-delimited")
            pos = stop
        elif kind == 0:
            if isinstance(out.get(tag >> 3), list):
                raise ValueError(f"field {tag >> 3} is both a varint and length-delimited")
            out[tag >> 3], pos = _varint(buf, pos)
        else:
            raise ValueError(f"unexpected protobuf wire type {kind}")
    return out


def decode_varints(data: bytes, signed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Every varint of concatenated packed fields at once: (values int64, the end flag of each byte)."""
    b = np.frombuffer(data, dtype=np.uint8)
    if b.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    ends = b < 0x80
    if not ends[-1]:
        raise ValueError("a packed field ends inside a varint")
    starts = np.flatnonzero(np.concatenate(([True], ends[:-1])))
    group = np.cumsum(np.concatenate(([0], ends[:-1].astype(np.int64))))
    position = np.arange(b.size) - starts[group]
    if position.max(initial=0) > 9:
        raise ValueError("a varint longer than 10 bytes")
    parts = (b & 0x7F).astype(np.uint64) << (7 * position).astype(np.uint64)
    values = np.add.reduceat(parts, starts)
    if signed:  # zigzag
        return ((values >> np.uint64(1)) ^ (np.uint64(0) - (values & np.uint64(1)))).view(np.int64), ends
    return values.view(np.int64), ends
