"""Scan an MCAP file record by record, checking each chunk before trusting it, with or without tolerating damage.

The reader and `recover` are both sinks of one scan: items come in file order
and nothing bigger than one chunk is held in memory. Damage is named in one
line that says where it is and how to recover.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import zstandard
from google.protobuf.message import DecodeError as ProtobufDecodeError
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from daq.errors import RecordingError

# A chunk this writer makes is a second of data (a few MB at most); a claim of
# more is corruption, and trusting it would allocate whatever it says.
MAX_CHUNK_UNCOMPRESSED = 1 << 30


class _BoundedFile:
    """A read-only file view whose read(n) never asks for more than what is left.

    A corrupt length field can claim gigabytes; buffered reads would allocate
    that much before finding the file is shorter.
    """

    def __init__(self, f: io.BufferedReader, size: int) -> None:
        self._f = f
        self.size = size
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        left = self.size - self.pos
        n = left if n is None or n < 0 else min(n, left)
        data = self._f.read(n)
        self.pos += len(data)
        return data


# Everything a damaged file can make the mcap reader, zstandard or json raise.
PARSE_ERRORS = (
    McapError,
    ProtobufDecodeError,  # a damaged binary block (daq.recording.binary)
    struct.error,
    ValueError,  # includes UnicodeDecodeError, json.JSONDecodeError, CRCValidationError
    KeyError,
    IndexError,
    TypeError,
    AttributeError,
    OverflowError,
    zstandard.ZstdError,
    zlib.error,
    MemoryError,
    RecursionError,
)


def _chunk_records(chunk: Chunk, skip: ChannelSkip | None = None) -> list:
    """The schema/channel/message records of a chunk, checked (sizes, CRC) before trusting them."""
    if chunk.compression not in ("", "zstd"):
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if chunk.uncompressed_size > MAX_CHUNK_UNCOMPRESSED:
        raise McapError(f"chunk claims {chunk.uncompressed_size} uncompressed bytes")
    if chunk.compression == "zstd":
        declared = zstandard.frame_content_size(chunk.data)
        if declared not in (-1, chunk.uncompressed_size):
            raise McapError(f"chunk size {chunk.uncompressed_size} disagrees with its zstd frame ({declared})")
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    else:
        data = chunk.data
    if len(data) != chunk.uncompressed_size:
        raise McapError(f"chunk holds {len(data)} bytes, its header says {chunk.uncompressed_size}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch")
    return _split_records(data, skip)


class ChannelSkip:
    """Channels whose messages a scan only counts: `leave[channel id]` True -> counted in `skipped`, not parsed."""

    def __init__(self) -> None:
        self.leave: dict[int, bool] = {}
        self.skipped: dict[int, int] = {}


_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size  # channel id, sequence, log time, publish time: 22 bytes


def _split_records(data: bytes, skip: ChannelSkip | None = None) -> list:
    """The records of a chunk's plain bytes: Message records parsed here (one struct call each, the bulk of a
    file), Schema and Channel records by mcap's own reader; unknown opcodes skipped, as mcap does."""
    records: list = []
    view = memoryview(data)
    end = len(data)
    pos = 0
    head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    append = records.append
    leave = skip.leave if skip is not None else {}
    skipped = skip.skipped if skip is not None else {}
    while pos < end:
        opcode, length = head(data, pos)
        start = pos + 9
        pos = start + length
        if pos > end:
            raise McapError(f"a chunk record of {length} bytes runs past the chunk's end")
        if opcode == 0x05:  # Message
            if length < _MESSAGE_HEAD_SIZE:
                raise McapError(f"a message record of {length} bytes")
            channel_id, sequence, log_time, publish_time = message_head(data, start)
            if leave.get(channel_id):
                skipped[channel_id] = skipped.get(channel_id, 0) + 1
                continue
            payload = bytes(view[start + _MESSAGE_HEAD_SIZE : pos])
            append(
                Message(
                    channel_id=channel_id, log_time=log_time, data=payload, publish_time=publish_time, sequence=sequence
                )
            )
        elif opcode in (0x03, 0x04):  # Schema, Channel
            plain = Chunk(
                compression="",
                data=data[start - 9 : pos],
                message_start_time=0,
                message_end_time=0,
                uncompressed_crc=0,
                uncompressed_size=pos - start + 9,
            )
            records.extend(breakup_chunk(plain))
    return records


_INDEXES = (Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX, Opcode.METADATA_INDEX)


class _StreamReader(StreamReader):
    """mcap's StreamReader that steps over index records instead of parsing them entry by entry.

    A scan reads every chunk in order and never uses the indexes (a message index is 16 bytes per
    message: parsing them was a fifth of reading a file); `recover` writes new ones."""

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode in _INDEXES or opcode == Opcode.SUMMARY_OFFSET:
            self._stream.read(length)
            return _SKIPPED  # yielded (truthy), so the scan knows the file is good up to here
        return super()._read_record(opcode, length)


class _Skipped:
    """An index record stepped over."""


_SKIPPED = _Skipped()


@dataclass
class FileScan:
    """What one pass of the stream reader over a file found."""

    header: Header | None = None
    records: list = field(default_factory=list)  # Metadata, Attachment, and ("chunk", [records]) in file order
    chunks: int = 0
    bad_chunks: int = 0
    good_end: int = 0  # offset just past the last complete record
    complete: bool = False  # footer + closing magic present
    statistics: Statistics | None = None
    error: str | None = None


def scan_file(
    path: str, tolerate_damage: bool, sink: Callable[[Any], None] | None = None, skip: ChannelSkip | None = None
) -> FileScan:
    """Read the file record by record with mcap's StreamReader, handing each item to `sink` as it comes.

    Items, in file order: the Header, Metadata and Attachment records, and
    ("chunk", [Schema | Channel | Message records]) per chunk, so an hour-long
    file is never held in memory (default sink: collect into scan.records).
    tolerate_damage=False: the first problem raises RecordingError. True: a
    chunk that fails its checks is skipped and a torn tail ends the scan.
    skip: channels whose messages are only counted (the reader's topics not asked for).
    """
    scan = FileScan()
    if sink is None:
        sink = scan.records.append
    try:
        f = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open the session file: {exc.strerror or exc}") from exc
    with f:
        size = os.fstat(f.fileno()).st_size
        bounded = _BoundedFile(f, size)
        # mcap calls only read(n) on its input, but declares a whole IO[bytes] (or a RawIOBase, which it buffers)
        reader = _StreamReader(bounded, emit_chunks=True, record_size_limit=max(size, 1))  # type: ignore[arg-type]
        records = reader.records
        in_summary = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                scan.complete = True
                break
            except PARSE_ERRORS as exc:
                if bounded.pos == 0 or scan.header is None:
                    raise RecordingError(f"{path}: not an MCAP file ({describe_error(exc)})") from exc
                scan.error = f"torn or corrupt record at byte {scan.good_end} ({describe_error(exc)})"
                if not tolerate_damage:
                    raise RecordingError(damage_message(path, scan.error)) from exc
                break
            scan.good_end = bounded.pos
            if isinstance(record, Header):
                if scan.header is None:
                    scan.header = record
                    sink(record)
            elif scan.header is None:
                raise RecordingError(f"{path}: not an MCAP file (no header record)")
            elif isinstance(record, Chunk):
                scan.chunks += 1
                try:
                    contents = _chunk_records(record, skip)
                except PARSE_ERRORS as exc:
                    scan.bad_chunks += 1
                    if not tolerate_damage:
                        raise RecordingError(
                            damage_message(path, f"chunk {scan.chunks} is corrupt ({describe_error(exc)})")
                        ) from exc
                else:
                    sink(("chunk", contents))
            elif isinstance(record, Metadata | Attachment) and not in_summary:
                sink(record)
            elif isinstance(record, Schema | Channel | Message) and not in_summary:
                sink(("chunk", [record]))  # unchunked records (other writers)
            elif isinstance(record, DataEnd):
                in_summary = True
            elif isinstance(record, Statistics):
                scan.statistics = record
            elif isinstance(record, Footer):
                pass
    return scan


def describe_error(exc: BaseException) -> str:
    """An exception as "Type: message" (just "Type" when it has no message)."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def damage_message(path: str, what: str) -> str:
    """The one-line error of a damaged file: what is wrong, and the `rhhi recover` command that saves the rest."""
    return f"{path}: {what}; if the recorder was killed, run `rhhi recover {path} FIXED.mcap`"


def iter_chunk_spans(path: str | os.PathLike) -> Iterator[tuple[int, int, int]]:
    """(message_start_time, message_end_time, message count) of each chunk of a file, in file order."""
    scan = scan_file(os.fspath(path), tolerate_damage=False)
    for item in scan.records:
        if isinstance(item, tuple):  # chunk contents (Header, Metadata, Attachment records are not)
            msgs = [r for r in item[1] if isinstance(r, Message)]
            if msgs:
                yield min(m.log_time for m in msgs), max(m.log_time for m in msgs), len(msgs)
