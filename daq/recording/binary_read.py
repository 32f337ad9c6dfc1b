"""The reader's side of format 2: the protobuf blocks of the device topics -> a Session's arrays."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from mcap.records import Channel, Schema

from daq.errors import RecordingError
from daq.recording import binary
from daq.recording.scan import damage_message


def _class_of(
    path: str, channels: Mapping[int, Channel], schemas: Mapping[int, Schema], topic: str
) -> tuple[Any, dict[str, str]]:
    channel = next(c for c in channels.values() if c.topic == topic)
    schema = schemas.get(channel.schema_id)
    if schema is None or schema.name not in binary.SCHEMA_NAMES.values():
        raise RecordingError(damage_message(path, f"{topic}: protobuf messages without a known block schema"))
    return binary.message_class(schema.name, schema.data), dict(channel.metadata)


def decode_binary_topics(
    path: str,
    payloads_by_topic: Mapping[str, list[bytes]],
    channels: Mapping[int, Channel],
    schemas: Mapping[int, Schema],
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, np.ndarray]], dict[str, Any] | None]:
    """(wrench per sensor, imu per tracker, pose or None) from the protobuf topics one scan kept."""
    wrench: dict[str, dict[str, np.ndarray]] = {}
    imu: dict[str, dict[str, np.ndarray]] = {}
    pose = None
    for topic in sorted(payloads_by_topic):
        payloads = payloads_by_topic[topic]
        cls, meta = _class_of(path, channels, schemas, topic)
        name = cls.DESCRIPTOR.full_name
        if name == binary.SCHEMA_WRENCH and topic.startswith("/rft/") and topic.endswith("/wrench"):
            scale = None
            if "force_divider" in meta:
                fd, td = float(meta["force_divider"]), float(meta["torque_divider"])
                scale = np.array([fd, fd, fd, td, td, td])
            wrench[topic[len("/rft/") : -len("/wrench")]] = binary.decode_wrench_blocks(cls, payloads, scale, topic)
        elif name == binary.SCHEMA_IMU and topic.startswith("/xsens/imu/"):
            imu[topic[len("/xsens/imu/") :]] = binary.decode_imu_blocks(cls, payloads)
        elif name == binary.SCHEMA_POSE:
            pose = binary.decode_pose_blocks(cls, payloads)
    return wrench, imu, pose
