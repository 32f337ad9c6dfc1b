"""Foxglove's own message types, with the official schemas (the `foxglove-schemas-protobuf` package).

Foxglove's panels know these types: /tf (`foxglove.FrameTransforms`) poses the
body in the 3D panel as a linked chain, pelvis to hand, with the three cuff
sensor frames on their segments; /scene/cuffs (`foxglove.SceneUpdate`) draws
each cuff's force as an arrow in its sensor frame; /log (`foxglove.Log`)
shows the session's events in the Log panel. The frame names are the URDF's
link names (`rhhi model --urdf`, attached to each session as body.urdf), so
Foxglove can show the URDF on the same frames.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2

from daq.recording.encode import Transform
from daq.rotations import matrix_to_quat
from daq.samples import SENSOR_NAMES

TOPIC_SCENE = "/scene/cuffs"
TOPIC_LOG = "/log"

# the chain /tf draws: each segment's frame in the one before (URDF link names; the clavicle
# segment is the model's "shoulder", T8 to the right shoulder)
BODY_CHAIN = ("pelvis_link", "trunk_link", "shoulder_link", "upper_arm_link", "forearm_link", "hand_link")
WORLD_FRAME = "world"

NATIVE_CLASSES: dict[str, Any] = {
    "foxglove.FrameTransforms": FrameTransforms,
    "foxglove.SceneUpdate": SceneUpdate,
    "foxglove.Log": Log,
}

LOG_INFO = 2  # foxglove.Log.Level.INFO
ARROW_M_PER_N = 0.01  # 1 cm of arrow per newton
ARROW_COLOURS = {"clavicle": (0.2, 0.6, 1.0), "upper_arm": (1.0, 0.6, 0.1), "forearm": (0.9, 0.2, 0.3)}


def descriptor_set(cls: Any) -> bytes:
    """The FileDescriptorSet of a message class with every file it imports (imports first): an MCAP protobuf schema."""
    files: list[descriptor_pb2.FileDescriptorProto] = []
    seen: set[str] = set()

    def add(fd: Any) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        fd.CopyToProto(proto)
        files.append(proto)

    add(cls.DESCRIPTOR.file)
    return descriptor_pb2.FileDescriptorSet(file=files).SerializeToString()


NATIVE_SCHEMA_DATA = {name: descriptor_set(cls) for name, cls in NATIVE_CLASSES.items()}


def _stamp(message: Any, wall_ns: int) -> None:
    sec, nsec = divmod(int(wall_ns), 1_000_000_000)
    message.seconds, message.nanos = sec, nsec


def encode_frame_transforms(wall_ns: int, transforms: Iterable[Transform | tuple]) -> bytes:
    """foxglove.FrameTransforms; each transform a `Transform` or (parent, child, translation, wxyz)."""
    out = FrameTransforms()
    for tf in transforms:
        if not isinstance(tf, Transform):
            tf = Transform(*tf)
        item = out.transforms.add(parent_frame_id=str(tf.parent), child_frame_id=str(tf.child))
        _stamp(item.timestamp, wall_ns)
        x, y, z = np.asarray(tf.translation, dtype=float).reshape(3).tolist()
        item.translation.x, item.translation.y, item.translation.z = x, y, z
        w, qx, qy, qz = np.asarray(tf.rotation, dtype=float).reshape(4).tolist()
        item.rotation.x, item.rotation.y, item.rotation.z, item.rotation.w = qx, qy, qz, w
    return out.SerializeToString()


def encode_log(wall_ns: int, message: str, name: str = "rhhi", level: int = LOG_INFO) -> bytes:
    """foxglove.Log: one line for the Log panel."""
    out = Log(level=Log.Level.ValueType(level), message=message, name=name)
    _stamp(out.timestamp, wall_ns)
    return out.SerializeToString()


def event_text(kind: str, fields: Mapping[str, Any]) -> str:
    """An event as one Log line: kind and its fields ("trial.start variation=v1 repetition=2")."""
    parts = [kind]
    for key, value in fields.items():
        if isinstance(value, str | int | float | bool) or value is None:
            parts.append(f"{key}={value}")
        else:
            parts.append(f"{key}=({np.asarray(value).size} values)")
    return " ".join(parts)


def _rotation_taking_x_to(dx: float, dy: float, dz: float) -> tuple[float, float, float, float]:
    """(x, y, z, w): the shortest rotation taking +x onto the unit vector d, in floats (a cuff arrow at 5 Hz:
    numpy's per-call cost was most of it). The axis is x × d term by term as np.cross writes it (signed zeros
    and all)."""
    ax, ay, az = 0.0 * dz - 0.0 * dy, 0.0 * dx - 1.0 * dz, 1.0 * dy - 0.0 * dx
    s = math.sqrt(ax * ax + ay * ay + az * az)
    c = dx
    if s < 1e-12:
        return (0.0, 0.0, 1.0, 0.0) if c < 0 else (0.0, 0.0, 0.0, 1.0)
    half = math.atan2(s, c) / 2
    sin_half = math.sin(half)
    return ax / s * sin_half, ay / s * sin_half, az / s * sin_half, math.cos(half)


def encode_cuff_arrows(wall_ns: int, wrenches: np.ndarray, frames: Iterable[str] = SENSOR_NAMES) -> bytes:
    """foxglove.SceneUpdate: each cuff's force (wrenches (3, 6), N in its sensor frame) as an arrow in that frame."""
    out = SceneUpdate()
    for name, wrench in zip(frames, np.asarray(wrenches, dtype=float).reshape(-1, 6).tolist(), strict=True):
        fx, fy, fz = wrench[:3]
        finite = math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)
        magnitude = math.sqrt(fx * fx + fy * fy + fz * fz) if finite else 0.0
        entity = out.entities.add(frame_id=name, id=f"cuff_force_{name}", frame_locked=True)
        _stamp(entity.timestamp, wall_ns)
        entity.metadata.add(key="force_N", value=f"{magnitude:.2f}")
        length = magnitude * ARROW_M_PER_N
        arrow = entity.arrows.add(
            shaft_length=max(length - 0.02, 0.0),
            shaft_diameter=0.008,
            head_length=min(0.02, length),
            head_diameter=0.02,
        )
        if magnitude > 0:
            qx, qy, qz, qw = _rotation_taking_x_to(fx / magnitude, fy / magnitude, fz / magnitude)
        else:
            qx, qy, qz, qw = 0.0, 0.0, 0.0, 1.0
        arrow.pose.orientation.x, arrow.pose.orientation.y = qx, qy
        arrow.pose.orientation.z, arrow.pose.orientation.w = qz, qw
        r, g, b = ARROW_COLOURS.get(name, (0.8, 0.8, 0.8))
        arrow.color.r, arrow.color.g, arrow.color.b, arrow.color.a = r, g, b, 1.0
    return out.SerializeToString()


def _relative(parent: tuple[np.ndarray, np.ndarray], child: tuple[np.ndarray, np.ndarray]) -> tuple[Any, Any]:
    Rp, pp = (np.asarray(v, dtype=float) for v in parent)
    Rc, pc = (np.asarray(v, dtype=float) for v in child)
    return Rp.T @ Rc, Rp.T @ (pc - pp)


def body_transforms(body: Any, q: np.ndarray) -> list[Transform]:
    """/tf of one posture: world → pelvis → trunk → shoulder (clavicle) → upper arm → forearm → hand, each
    frame in the one before, and each cuff's sensor frame in its segment's (body: a daq.body.UpperBodyModel):
    its mount (segment←sensor), which the forward kinematics through the world gave to ~1e-16. The rotations
    become quaternions in one call (per call is what scipy's conversion costs)."""
    segments = body.segment_poses(q)
    world = (np.eye(3), np.zeros(3))
    poses = {f"{name}_link": (R, p) for name, (R, p) in segments.items()}
    frames: list[tuple[str, str, Any, Any]] = []
    parent_pose, parent = world, WORLD_FRAME
    for link in BODY_CHAIN:
        R, p = _relative(parent_pose, poses[link])
        frames.append((parent, link, p, R))
        parent_pose, parent = poses[link], link
    for name in body.sensor_frames:  # a cuff's sensor frame in its segment's is its mount, whatever q is
        mount = body.mounts[name]
        frames.append((f"{mount.segment}_link", name, np.array(mount.translation, dtype=float), mount.rotation))
    quats = matrix_to_quat(np.stack([R for *_, R in frames]))
    return [Transform(parent, child, p, quat) for (parent, child, p, _), quat in zip(frames, quats, strict=True)]
