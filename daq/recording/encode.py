"""Message encoders (pure): samples and values -> the JSON payload bytes of each topic.

Payloads are printf-formatted fixed-point text (decimals per quantity from
`schema`), one C call per message; non-finite numbers become JSON null.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.recording.schema import (
    DECIMALS_ANGLE,
    DECIMALS_DEG,
    DECIMALS_MVN_QUAT,
    DECIMALS_POSITION,
    DECIMALS_QUAT,
    DECIMALS_RATE,
    DECIMALS_TORQUE,
    DECIMALS_WRENCH,
    DECIMALS_WRENCH_COMPENSATED,
)
from daq.rotations import matrix_to_quat
from daq.samples import N_JOINTS, SENSOR_NAMES, ImuSample, InteractionSample, PoseSample, WrenchSample


def vec_format(n: int, decimals: int) -> str:
    """The printf format of n comma-separated numbers with `decimals` decimals ("%.4f,%.4f,...")."""
    return ",".join([f"%.{decimals}f"] * n)


# printf templates of the payloads (the writer's batch writes fill them from arrays directly)
FMT_WRENCH_BLOCK = '{"mono_ns":[%s],"bus_time_s":[%s],"raw":[%s],"wrench":[%s],"overload":[%s]}'
FMT_IMU = '{"mono_ns":%d,"quaternion":[' + vec_format(4, DECIMALS_QUAT) + '],"packet_counter":%s,"sample_time_fine":%s}'
_FMT_INTERACTION = (
    '{"mono_ns":%d,"q":['
    + vec_format(N_JOINTS, DECIMALS_ANGLE)
    + '],"qdot":['
    + vec_format(N_JOINTS, DECIMALS_RATE)
    + '],"tau":['
    + vec_format(N_JOINTS, DECIMALS_TORQUE)
    + '],"wrenches":{'
    + ",".join(f'"{name}":[{vec_format(6, DECIMALS_WRENCH_COMPENSATED)}]' for name in SENSOR_NAMES)
    + '},"missing":%s}'
)
FMT_PREDICTION = '{"mono_ns":%d,"tau_hat":[' + vec_format(N_JOINTS, DECIMALS_TORQUE) + '],"flags":%s}'
FMT_GROUND_TRUTH = '{"mono_ns":%d,"tau":[' + vec_format(N_JOINTS, DECIMALS_TORQUE) + "]}"
_FMT_SEGMENT = (
    '{"id":%d,"position":['
    + vec_format(3, DECIMALS_POSITION)
    + '],"quaternion":['
    + vec_format(4, DECIMALS_MVN_QUAT)
    + "]}"
)
_FMT_JOINT = '{"parent":%d,"child":%d,"angles_deg":[' + vec_format(3, DECIMALS_DEG) + "]}"

_json_compact = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=lambda o: _jsonable(o)).encode


def _jsonable(value: Any) -> Any:
    """numpy scalars/arrays and tuples -> JSON types; non-finite floats -> None (JSON has no NaN)."""
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [_jsonable(v) for v in value]
    if value is None or isinstance(value, str | int | bool):
        return value
    return str(value)


def compact_json(value: Any) -> str:
    """Any value as compact JSON text (numpy types and tuples converted, non-finite floats as null)."""
    return _json_compact(_jsonable(value))


def finish_payload(text: str) -> bytes:
    """A printf-formatted payload as bytes, its nan/inf (not JSON) replaced by null."""
    # '%f' prints non-finite values as nan/inf, which JSON does not have; none of our keys contain them.
    if "nan" in text or "inf" in text:
        text = text.replace("-inf", "null").replace("inf", "null").replace("nan", "null")
    return text.encode()


def _opt_int(value: int | None) -> str:
    return "null" if value is None else str(int(value))


def _opt_seconds(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "null"
    return "%.6f" % value  # noqa: UP031 - µs: CAN interface timestamps carry no more


def encode_wrench_block(samples: Sequence[WrenchSample], decoded: bool = True) -> bytes:
    """The /rft/<sensor>/wrench payload of consecutive samples of one sensor.

    decoded=False leaves out the N/N·m values when every sample has raw counts
    (the reader divides by the channel's dividers).
    """
    with_raw = all(s.raw is not None for s in samples)
    raw = ""
    if with_raw and samples:
        counts = np.concatenate([np.asarray(s.raw).reshape(6) for s in samples]).astype(np.int64)
        raw = ",".join(map(str, counts.tolist()))
    if decoded or not with_raw:
        values = np.concatenate([np.asarray(s.wrench, dtype=float).reshape(6) for s in samples]).tolist()
        wrench = vec_format(len(values), DECIMALS_WRENCH) % tuple(values)
    else:
        wrench = ""
    return finish_payload(
        FMT_WRENCH_BLOCK
        % (
            ",".join(str(int(s.host_ns)) for s in samples),
            ",".join(_opt_seconds(s.bus_time_s) for s in samples),
            raw,
            wrench,
            ",".join(str(int(s.overload)) for s in samples),
        )
    )


def encode_wrench(sample: WrenchSample, decoded: bool = True) -> bytes:
    """The /rft/<sensor>/wrench payload of one sample alone (a block of one)."""
    return encode_wrench_block([sample], decoded)


def encode_imu(sample: ImuSample) -> bytes:
    """The /xsens/imu/<tracker> payload of one sample."""
    return finish_payload(
        FMT_IMU
        % (
            sample.host_ns,
            *np.asarray(sample.quaternion, dtype=float).reshape(4).tolist(),
            _opt_int(sample.packet_counter),
            _opt_int(sample.sample_time_fine),
        )
    )


def encode_pose(sample: PoseSample) -> bytes:
    """The /xsens/mvn/pose payload of one MVN sample."""
    segments = ",".join(
        _FMT_SEGMENT
        % (
            int(sid),
            *np.asarray(pos, dtype=float).reshape(3).tolist(),
            *np.asarray(quat, dtype=float).reshape(4).tolist(),
        )
        for sid, (pos, quat) in sorted(sample.segments.items())
    )
    joints = ",".join(
        _FMT_JOINT % (int(parent), int(child), *np.asarray(angles, dtype=float).reshape(3).tolist())
        for (parent, child), angles in sorted(sample.joints.items())
    )
    # printf formatting throughout: one C call per message, measurably faster than f-strings here
    return finish_payload(
        '{"mono_ns":%d,"sample_counter":%d,"time_code_ms":%d,"segments":[%s],"joints":[%s]}'  # noqa: UP031
        % (sample.host_ns, sample.sample_counter, sample.time_code_ms, segments, joints)
    )


def encode_interaction_values(t_ns: int, values: list[float], missing: Sequence[str]) -> bytes:
    """The /interaction payload of one tick from its 48 values (q, qdot, tau (10) each, then wrenches (3 * 6))."""
    return finish_payload(_FMT_INTERACTION % (t_ns, *values, compact_json(list(missing)) if missing else "[]"))


def encode_interaction(sample: InteractionSample) -> bytes:
    """The /interaction payload of one 100 Hz tick."""
    values = np.concatenate(
        [
            np.asarray(sample.q, dtype=float).reshape(N_JOINTS),
            np.asarray(sample.qdot, dtype=float).reshape(N_JOINTS),
            np.asarray(sample.tau, dtype=float).reshape(N_JOINTS),
            np.asarray(sample.wrenches, dtype=float).reshape(len(SENSOR_NAMES) * 6),
        ]
    ).tolist()
    return encode_interaction_values(sample.t_ns, values, sample.missing)


@dataclass(frozen=True, slots=True)
class Transform:
    """One frame transform for /tf: child pose in the parent frame.

    translation: (3,) m. rotation: (4,) [w, x, y, z] (written as Foxglove's {x, y, z, w}).
    """

    parent: str
    child: str
    translation: np.ndarray
    rotation: np.ndarray


def tf_from_poses(poses: Mapping[str, tuple[np.ndarray, np.ndarray]], parent: str = "world") -> list[Transform]:
    """Turn `{frame: (R (3, 3) parent<-frame, p (3,) m)}` (e.g. `UpperBodyModel.segment_poses(q)`) into transforms."""
    return [
        Transform(parent, name, np.asarray(p, dtype=float).reshape(3), matrix_to_quat(R))
        for name, (R, p) in poses.items()
    ]


def encode_tf(wall_ns: int, transforms: Iterable[Transform | tuple]) -> bytes:
    """A foxglove.FrameTransforms payload; each transform a `Transform` or (parent, child, translation, wxyz)."""
    sec, nsec = divmod(int(wall_ns), 1_000_000_000)
    items = []
    for tf in transforms:
        if not isinstance(tf, Transform):
            tf = Transform(*tf)
        x, y, z = np.asarray(tf.translation, dtype=float).reshape(3).tolist()
        qw, qx, qy, qz = np.asarray(tf.rotation, dtype=float).reshape(4).tolist()
        items.append(
            '{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":%s,"child_frame_id":%s,'  # noqa: UP031
            '"translation":{"x":%.6f,"y":%.6f,"z":%.6f},"rotation":{"x":%.7f,"y":%.7f,"z":%.7f,"w":%.7f}}'
            % (sec, nsec, json.dumps(str(tf.parent)), json.dumps(str(tf.child)), x, y, z, qx, qy, qz, qw)
        )
    return finish_payload('{"transforms":[' + ",".join(items) + "]}")
