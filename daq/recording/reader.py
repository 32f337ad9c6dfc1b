"""Read a closed session file back: one scan collects the JSON bodies, then a Session is built from them step by step.

Times are host monotonic ns; every topic comes back as numpy arrays (see
`Session`), /interaction also cut into trials. A truncated or corrupt file
raises RecordingError naming the file and the damage.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema, Statistics

from daq.errors import RecordingError
from daq.recording.binary_read import decode_binary_topics
from daq.recording.decode import (
    decode_diagnostics,
    decode_events,
    decode_ground_truth,
    decode_imu,
    decode_interaction,
    decode_pose,
    decode_prediction,
    decode_wrench_blocks,
)
from daq.recording.scan import PARSE_ERRORS, ChannelSkip, FileScan, damage_message, describe_error, scan_file
from daq.recording.schema import (
    TOPIC_DIAGNOSTICS,
    TOPIC_EVENTS,
    TOPIC_GROUND_TRUTH,
    TOPIC_INTERACTION,
    TOPIC_POSE,
    TOPIC_TF,
)
from daq.recording.trials import Event, Trial, split_trials

# msgspec's JSON decoder (already the configuration's): ~3x json.loads on these bodies; its DecodeError is a
# ValueError, so damage is reported as before
_decode_json = msgspec.json.decode

_Bodies = dict[str, list[dict[str, Any]]]  # topic -> the JSON bodies of its messages
_Streams = dict[str, dict[str, np.ndarray]]  # sensor, tracker or learner -> its arrays


@dataclass
class Session:
    """A session file read back. Times are host monotonic ns (wall = t + wall_minus_monotonic_ns).

    interaction: {"t_ns" (N,), "q", "qdot", "tau" (N, 10), "wrenches" (N, 3, 6)} plus .interaction_missing;
    wrench[sensor]: per sample {"t_ns" (M,), "wrench" (M, 6) N/N·m, "raw" (M, 6) counts (nan where the
    driver gave none), "overload" (M,), "bus_time_s" (M,) (nan where none)};
    imu[tracker]: {"t_ns", "quaternion" (M, 4), "packet_counter", "sample_time_fine"} (nan where absent);
    pose: {"t_ns", "sample_counter", "time_code_ms", "segment_ids" (S,), "positions" (M, S, 3),
    "quaternions" (M, S, 4), "joints" [(parent, child)], "joint_angles_deg" (M, J, 3)};
    predictions[learner]: {"t_ns", "tau_hat" (M, 10), "flags" [M tuples of names]};
    ground_truth: {"t_ns", "tau"} or None.
    """

    path: str
    metadata: dict[str, Any]
    metadata_records: dict[str, dict[str, str]]
    wall_minus_monotonic_ns: int
    attachments: dict[str, bytes]
    events: list[Event]
    interaction: dict[str, np.ndarray]
    interaction_missing: list[tuple[str, ...]]
    wrench: dict[str, dict[str, np.ndarray]]
    imu: dict[str, dict[str, np.ndarray]]
    pose: dict[str, Any] | None
    predictions: dict[str, dict[str, Any]]
    ground_truth: dict[str, np.ndarray] | None
    diagnostics: list[tuple[int, dict[str, Any]]]
    tf_count: int
    message_counts: dict[str, int]
    schemas: dict[str, str]  # topic -> schema name
    trials: list[Trial]

    @property
    def calibration_toml(self) -> str | None:
        """The attached calibration file's text, if one was attached."""
        data = self.attachments.get("calibration.toml")
        return None if data is None else data.decode("utf-8", errors="replace")


def read_session(path: str | os.PathLike, raw: bool = True) -> Session:
    """Read a closed session file. raw=False skips the device topics, /tf and /diagnostics (faster).

    A truncated or corrupt file raises RecordingError naming the file and the damage.
    """
    path = os.fspath(path)
    collected = _Collected(path, raw)
    try:
        scan = scan_file(path, tolerate_damage=False, sink=collected.take, skip=collected.skip)
    except PARSE_ERRORS as exc:
        raise RecordingError(damage_message(path, f"unexpected content ({describe_error(exc)})")) from exc
    _check_closed(path, scan)
    try:
        return _build_session(path, scan, collected)
    except PARSE_ERRORS as exc:
        raise RecordingError(damage_message(path, f"unexpected content ({describe_error(exc)})")) from exc


# --------------------------------------------------------------------------- the scan: collect records and bodies


@dataclass
class _Collected:
    """What one scan of a file kept: schema and channel records, metadata, attachments, message bodies."""

    path: str
    raw: bool  # False: leave the device topics, /tf and /diagnostics undecoded
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata_records: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    per_topic: _Bodies = field(default_factory=dict)  # in file order
    binary_topics: dict[str, list[bytes]] = field(default_factory=dict)  # protobuf payloads, in file order
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> messages read
    tf_count: int = 0
    skip: ChannelSkip = field(default_factory=ChannelSkip)  # channels only counted: unwanted topics

    def take(self, item: Any) -> None:
        """The scan's sink: keep one Header, Metadata, Attachment or ("chunk", records) item."""
        # Decode as the stream goes by: only JSON bodies of the wanted topics stay in memory.
        if isinstance(item, Metadata):
            self.metadata_records[item.name] = dict(item.metadata)
            return
        if isinstance(item, Attachment):
            self.attachments[item.name] = item.data
            return
        if isinstance(item, Header):
            return
        for record in item[1]:
            if isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.schema_id != 0 and record.schema_id not in self.schemas:
                    raise RecordingError(damage_message(self.path, f"channel {record.topic!r} has no schema record"))
                self.channels[record.id] = record
                self.skip.leave[record.id] = not self._wanted(record)
            elif isinstance(record, Message):
                self._take_message(record)

    def _wanted(self, channel: Channel) -> bool:
        """Whether the Session needs this channel's messages (else the scan only counts them)."""
        topic = channel.topic
        if channel.message_encoding == "protobuf":
            return self.raw and topic.startswith(("/rft/", "/xsens/"))
        if topic == TOPIC_TF:
            return False  # counted only (tf_count)
        if not self.raw and (topic.startswith(("/rft/", "/xsens/")) or topic == TOPIC_DIAGNOSTICS):
            return False
        return channel.message_encoding == "json"

    def _take_message(self, record: Message) -> None:
        """Count one message and keep its JSON body, unless raw=False leaves its topic out."""
        channel = self.channels.get(record.channel_id)
        if channel is None:
            raise RecordingError(damage_message(self.path, f"message on unknown channel {record.channel_id}"))
        self.counts[record.channel_id] = self.counts.get(record.channel_id, 0) + 1
        topic = channel.topic
        if topic == TOPIC_TF:
            self.tf_count += 1
            if not self.raw:
                return
        if not self.raw and (topic.startswith(("/rft/", "/xsens/")) or topic == TOPIC_DIAGNOSTICS):
            return
        if channel.message_encoding == "protobuf":
            if topic.startswith(("/rft/", "/xsens/")):  # the device blocks; /tf, /scene, /log are for viewers
                self.binary_topics.setdefault(topic, []).append(record.data)
            return
        if channel.message_encoding != "json":
            return
        body = _decode_json(record.data)
        if not isinstance(body, dict):
            raise RecordingError(damage_message(self.path, f"{topic}: a message is not a JSON object"))
        self.per_topic.setdefault(topic, []).append(body)


def _check_closed(path: str, scan: FileScan) -> None:
    """A file without summary and footer was not closed: say where it ends."""
    if not scan.complete or scan.statistics is None:
        raise RecordingError(
            damage_message(path, f"no summary/footer after byte {scan.good_end} (the file was not closed)")
        )


# --------------------------------------------------------------------------- building the Session


def _build_session(path: str, scan: FileScan, collected: _Collected) -> Session:
    """Turn the decoded bodies of one pass into a Session."""
    for channel_id, n in collected.skip.skipped.items():  # messages of channels only counted
        collected.counts[channel_id] = collected.counts.get(channel_id, 0) + n
        if collected.channels[channel_id].topic == TOPIC_TF:
            collected.tf_count += n
    _check_message_count(path, scan.statistics, collected.counts)
    offset = _wall_minus_monotonic_ns(path, collected.metadata_records)
    metadata = _session_metadata(path, collected.metadata_records)
    per_topic = collected.per_topic
    interaction, interaction_missing = decode_interaction(_sorted_bodies(per_topic, TOPIC_INTERACTION))
    wrench, imu, predictions = _device_and_prediction_streams(per_topic, collected.channels)
    pose = decode_pose(_sorted_bodies(per_topic, TOPIC_POSE)) if TOPIC_POSE in per_topic else None
    binary_wrench, binary_imu, binary_pose = decode_binary_topics(
        path, collected.binary_topics, collected.channels, collected.schemas
    )
    wrench.update(binary_wrench)
    imu.update(binary_imu)
    pose = binary_pose if binary_pose is not None else pose
    ground_truth = None
    if TOPIC_GROUND_TRUTH in per_topic:
        ground_truth = decode_ground_truth(_sorted_bodies(per_topic, TOPIC_GROUND_TRUTH))
    events = decode_events(_sorted_bodies(per_topic, TOPIC_EVENTS))
    diagnostics = decode_diagnostics(_sorted_bodies(per_topic, TOPIC_DIAGNOSTICS))
    message_counts = _message_counts(collected.channels, collected.counts)
    topic_schemas = _topic_schemas(collected.channels, collected.schemas)
    trials = split_trials(events, interaction, interaction_missing, ground_truth)
    return Session(
        path=path,
        metadata=metadata,
        metadata_records=collected.metadata_records,
        wall_minus_monotonic_ns=offset,
        attachments=collected.attachments,
        events=events,
        interaction=interaction,
        interaction_missing=interaction_missing,
        wrench=wrench,
        imu=imu,
        pose=pose,
        predictions=predictions,
        ground_truth=ground_truth,
        diagnostics=diagnostics,
        tf_count=collected.tf_count,
        message_counts=message_counts,
        schemas=topic_schemas,
        trials=trials,
    )


def _check_message_count(path: str, stats: Statistics | None, counts: dict[int, int]) -> None:
    """The messages read must add up to the count in the summary's statistics."""
    if stats is not None and sum(counts.values()) != stats.message_count:
        raise RecordingError(
            damage_message(path, f"{sum(counts.values())} messages read, the summary says {stats.message_count}")
        )


def _wall_minus_monotonic_ns(path: str, metadata_records: dict[str, dict[str, str]]) -> int:
    """The session's fixed offset wall - monotonic, ns, from the rhhi.time metadata record (0 if absent)."""
    offset_text = metadata_records.get("rhhi.time", {}).get("wall_minus_monotonic_ns", "0")
    try:
        return int(offset_text)
    except ValueError as exc:
        raise RecordingError(f"{path}: metadata rhhi.time.wall_minus_monotonic_ns: expected an integer") from exc


def _session_metadata(path: str, metadata_records: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The session metadata: the exact JSON of rhhi.session, else the flattened "session" record."""
    meta_json = metadata_records.get("rhhi.session", {}).get("json")
    metadata = json.loads(meta_json) if meta_json is not None else dict(metadata_records.get("session", {}))
    if not isinstance(metadata, dict):
        raise RecordingError(f"{path}: metadata rhhi.session: expected a JSON object")
    return metadata


def _sorted_bodies(per_topic: _Bodies, topic: str) -> list[dict[str, Any]]:
    """The bodies of one topic in mono_ns order (sorted in place; [] if the topic has none)."""
    bodies = per_topic.get(topic, [])
    bodies.sort(key=lambda b: int(b["mono_ns"]))
    return bodies


def _device_and_prediction_streams(
    per_topic: _Bodies, channels: dict[int, Channel]
) -> tuple[_Streams, _Streams, _Streams]:
    """The /rft arrays per sensor, /xsens/imu arrays per tracker and /prediction arrays per learner."""
    topic_meta = {c.topic: c.metadata for c in channels.values()}
    wrench: _Streams = {}
    imu: _Streams = {}
    predictions: dict[str, dict[str, Any]] = {}
    for topic in sorted(per_topic):
        if topic.startswith("/rft/") and topic.endswith("/wrench"):
            wrench[topic[len("/rft/") : -len("/wrench")]] = decode_wrench_blocks(
                topic, per_topic[topic], topic_meta.get(topic, {})
            )
        elif topic.startswith("/xsens/imu/"):
            imu[topic[len("/xsens/imu/") :]] = decode_imu(_sorted_bodies(per_topic, topic))
        elif topic.startswith("/prediction/"):
            predictions[topic[len("/prediction/") :]] = decode_prediction(_sorted_bodies(per_topic, topic))
    return wrench, imu, predictions


def _message_counts(channels: dict[int, Channel], counts: dict[int, int]) -> dict[str, int]:
    """Messages read per topic (0 for a channel without any)."""
    message_counts = {channels[cid].topic: n for cid, n in counts.items()}
    for channel in channels.values():
        message_counts.setdefault(channel.topic, 0)
    return message_counts


def _topic_schemas(channels: dict[int, Channel], schemas: dict[int, Schema]) -> dict[str, str]:
    """The schema name of each topic ("" for a channel without a schema)."""
    return {c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "") for c in channels.values()}
