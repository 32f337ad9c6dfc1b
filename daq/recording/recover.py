"""Recover a killed session: rewrite a file without summary or footer, maybe with a torn last chunk, into a valid one.

A writer killed with SIGKILL leaves every chunk it closed on disk; `recover`
keeps each complete chunk that passes its checks, as its own chunk, with the
metadata and attachments.
"""

from __future__ import annotations

import os
from typing import Any

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from daq.errors import OutputError, RecordingError
from daq.output import atomic_output
from daq.recording.scan import PARSE_ERRORS, describe_error, scan_file


def recover(in_path: str | os.PathLike, out_path: str | os.PathLike, *, force: bool = True) -> dict[str, int]:
    """Rewrite a damaged session (killed writer: no summary/footer, torn last chunk) into a valid file.

    Every complete chunk that passes its checks is kept with its messages, as
    its own chunk; metadata and attachments are kept. Returns
    {"messages": kept, "chunks": kept, "chunks_dropped": corrupt ones,
    "bytes_dropped": bytes after the last complete record}. OUT is written whole or not at all
    (daq.output.atomic_output); force=False refuses an existing OUT.
    """
    in_path, out_path = os.fspath(in_path), os.fspath(out_path)
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise RecordingError(f"{out_path}: recover needs a different output file than its input")
    if not os.path.exists(in_path):
        raise RecordingError(f"{in_path}: no such file")
    counts = {"messages": 0, "chunks": 0}
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    schemas: dict[int, Schema] = {}
    writer: Writer

    def copy(item: Any) -> None:
        # Written as it is read: the output grows chunk by chunk, memory stays one chunk.
        if isinstance(item, Header):
            writer.start(profile=item.profile, library=item.library)
            return
        if isinstance(item, Metadata):
            writer.add_metadata(item.name, dict(item.metadata))
            return
        if isinstance(item, Attachment):
            writer.add_attachment(item.create_time, item.log_time, item.name, item.media_type, item.data)
            return
        wrote = False
        for record in item[1]:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.id not in channel_map:
                new_schema = 0
                if record.schema_id != 0:
                    if record.schema_id not in schemas:
                        continue  # its messages are dropped with it
                    if record.schema_id not in schema_map:
                        s = schemas[record.schema_id]
                        schema_map[record.schema_id] = writer.register_schema(s.name, s.encoding, s.data)
                    new_schema = schema_map[record.schema_id]
                channel_map[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, new_schema, dict(record.metadata)
                )
            elif isinstance(record, Message) and record.channel_id in channel_map:
                writer.add_message(
                    channel_map[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
                )
                counts["messages"] += 1
                wrote = True
        if wrote:
            counts["chunks"] += 1
            writer.flush()  # keep the original chunk boundaries (each ≤ 1 s)

    try:
        with atomic_output(out_path, force=force) as out:  # renamed over OUT only once complete
            writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=1 << 62)
            scan = scan_file(in_path, tolerate_damage=True, sink=copy)
            writer.finish()
    except OutputError as exc:
        raise RecordingError(str(exc)) from None
    except PARSE_ERRORS as exc:
        raise RecordingError(f"{in_path}: cannot be recovered ({describe_error(exc)})") from exc
    return {
        "messages": counts["messages"],
        "chunks": counts["chunks"],
        "chunks_dropped": scan.bad_chunks,
        "bytes_dropped": os.path.getsize(in_path) - scan.good_end,
    }
