"""Record a session to one MCAP file, read it back as numpy arrays split by trial, and recover killed files.

Layout (docs/recording.md has the full field list): one channel per topic,
JSON messages with a JSON Schema each, zstd chunks. Log time is the host
wall clock (UTC ns) computed as ``monotonic ns + offset`` with the offset
``wall - monotonic`` fixed when the writer starts, so log times never jump
when NTP steps the wall clock; every payload also carries ``mono_ns`` (and
the device's own counter where it has one).

A chunk is closed (``mcap.writer.Writer.flush``: chunk written, stream
flushed to the OS) before it would span ``chunk_interval_s`` of log time,
and at least once per ``chunk_interval_s`` of real time while messages
arrive, so a daemon killed with SIGKILL loses at most the open chunk: the
last second. ``recover`` rewrites such a file (no summary, no footer, maybe
a torn last chunk) into a valid one with every complete chunk.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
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
from mcap.writer import CompressionType, IndexType, Writer

from daq.errors import RecordingError
from daq.rotations import matrix_to_quat
from daq.samples import N_JOINTS, SENSOR_NAMES, ImuSample, InteractionSample, PoseSample, WrenchSample

__all__ = [
    "EVENT_BIAS_CAPTURE",
    "EVENT_MARK",
    "EVENT_MODEL_LOAD",
    "EVENT_MODEL_UNLOAD",
    "EVENT_SESSION_START",
    "EVENT_SESSION_STOP",
    "EVENT_TRIAL_START",
    "EVENT_TRIAL_STOP",
    "SCHEMAS",
    "Event",
    "Session",
    "SessionWriter",
    "Transform",
    "Trial",
    "iter_chunk_spans",
    "read_session",
    "recover",
    "split_trials",
    "tf_from_poses",
]

PROFILE = "rhhi"
SESSION_FORMAT_VERSION = "1"

# Event kinds the reader understands (any other kind is recorded and returned as is).
EVENT_SESSION_START = "session.start"
EVENT_SESSION_STOP = "session.stop"
EVENT_TRIAL_START = "trial.start"  # fields: variation, repetition
EVENT_TRIAL_STOP = "trial.stop"
EVENT_MARK = "mark"  # fields: index (task point index, 0-based)
EVENT_BIAS_CAPTURE = "bias.capture"  # fields: variation, bias ((3, 6) nested list)
EVENT_MODEL_LOAD = "model.load"
EVENT_MODEL_UNLOAD = "model.unload"

TOPIC_INTERACTION = "/interaction"
TOPIC_EVENTS = "/events"
TOPIC_DIAGNOSTICS = "/diagnostics"
TOPIC_TF = "/tf"
TOPIC_POSE = "/xsens/mvn/pose"
TOPIC_GROUND_TRUTH = "/ground_truth/tau"
WRENCH_TOPIC = "/rft/{}/wrench"
IMU_TOPIC = "/xsens/imu/{}"
PREDICTION_TOPIC = "/prediction/{}"

# Decimals kept per quantity (absolute resolution): well below each sensor's
# resolution (RFT80 counts: 0.02 N, 1 mN·m; Xsens quaternions are float32), and
# fixed-point text compresses far better than 17-digit reprs.
DECIMALS_WRENCH = 4  # N, N·m: RFT80 values (raw / divider) are exact at 4 decimals
DECIMALS_WRENCH_COMPENSATED = 4  # N, N·m
# The 100 Hz profile the learners use keeps more digits than any sensor needs: it is
# small next to the raw streams, and off-line comparisons (hw_sim ground truth, the
# learners' regression tests) should not see rounding.
DECIMALS_ANGLE = 6  # rad
DECIMALS_RATE = 5  # rad/s
DECIMALS_TORQUE = 4  # N·m
DECIMALS_QUAT = 7  # Xbus trackers (float32 quaternions)
DECIMALS_MVN_QUAT = 5  # MVN segments: 1e-5 is ~1e-3 degree, far below MVN accuracy (~1 degree)
DECIMALS_POSITION = 3  # m (1 mm; MVN positions are good to about a centimetre)
DECIMALS_DEG = 3  # MVN joint angles, degrees (0.001 degree)

# A chunk this writer makes is a second of data (a few MB at most); a claim of
# more is corruption, and trusting it would allocate whatever it says.
MAX_CHUNK_UNCOMPRESSED = 1 << 30


def _vec(n: int, decimals: int) -> str:
    return ",".join([f"%.{decimals}f"] * n)


def _obj(title: str, properties: dict[str, Any], required: Sequence[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": list(required),
    }


# Foxglove builds its message definitions from these schemas and accepts one
# "type" string per field (no ["number", "null"] unions, no untyped fields), so
# nullable fields are typed by their non-null type and say so in the description.
def _num_array(n: int | None, description: str) -> dict[str, Any]:
    schema: dict[str, Any] = {
        "type": "array",
        "items": {"type": "number"},
        "description": description + " (null where not finite)",
    }
    if n is not None:
        schema["minItems"] = schema["maxItems"] = n
    return schema


_MONO = {"type": "integer", "description": "host monotonic time, ns (log time = mono_ns + session offset)"}
_JOINTS = "joint order of daq.body: trunk_flexion ... forearm_pronation"

# name -> JSON Schema; the schema name is also the MCAP schema record name.
SCHEMAS: dict[str, dict[str, Any]] = {
    "rhhi.RftWrench": _obj(
        "RFT80 F/T samples: a block of n consecutive samples (TX1/TX2 frame pairs) of one sensor",
        {
            "mono_ns": {"type": "array", "items": {"type": "integer"}, "description": "(n) host monotonic ns"},
            "bus_time_s": _num_array(None, "(n) CAN interface timestamps of the TX2 frames, s"),
            "raw": {
                "type": "array",
                "items": {"type": "integer"},
                "description": "(6n) int16 counts, sample after sample; empty if the driver gave none",
            },
            "wrench": _num_array(
                None,
                "(6n) [Fx, Fy, Fz] N, [Tx, Ty, Tz] N·m per sample, sensor frame; empty when raw is given and "
                "the channel metadata holds force_divider/torque_divider (wrench = raw / divider)",
            ),
            "overload": {
                "type": "array",
                "items": {"type": "integer"},
                "description": "(n) OVL bits, bit5 Fx ... bit0 Tz",
            },
        },
        ("mono_ns", "raw", "wrench", "overload"),
    ),
    "rhhi.XsensImu": _obj(
        "Xsens tracker orientation",
        {
            "mono_ns": _MONO,
            "quaternion": _num_array(4, "[w, x, y, z] world<-sensor"),
            "packet_counter": {"type": "integer", "description": "uint16 PacketCounter (or null)"},
            "sample_time_fine": {"type": "integer", "description": "10 kHz ticks, uint32 (or null)"},
        },
        ("mono_ns", "quaternion"),
    ),
    "rhhi.MvnPose": _obj(
        "Xsens MVN sample",
        {
            "mono_ns": _MONO,
            "sample_counter": {"type": "integer"},
            "time_code_ms": {"type": "integer"},
            "segments": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "id": {"type": "integer", "description": "MVN segment ID (1-based)"},
                        "position": _num_array(3, "m, MVN world frame"),
                        "quaternion": _num_array(4, "[w, x, y, z]"),
                    },
                },
            },
            "joints": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "parent": {"type": "integer", "description": "parent point ID"},
                        "child": {"type": "integer", "description": "child point ID"},
                        "angles_deg": _num_array(3, "ZXY Euler angles, degrees"),
                    },
                },
            },
        },
        ("mono_ns", "segments"),
    ),
    "rhhi.Interaction": _obj(
        "100 Hz interaction sample",
        {
            "mono_ns": _MONO,
            "q": _num_array(N_JOINTS, "rad; " + _JOINTS),
            "qdot": _num_array(N_JOINTS, "rad/s"),
            "tau": _num_array(N_JOINTS, "therapist joint torques, N·m"),
            "wrenches": {
                "type": "object",
                "description": "compensated wrenches [F N, T N·m] per sensor frame",
                "properties": {name: _num_array(6, f"{name} sensor frame") for name in SENSOR_NAMES},
            },
            "missing": {"type": "array", "items": {"type": "string"}, "description": "late streams"},
        },
        ("mono_ns", "q", "qdot", "tau", "wrenches"),
    ),
    "rhhi.Prediction": _obj(
        "learner prediction",
        {
            "mono_ns": _MONO,
            "tau_hat": _num_array(N_JOINTS, "predicted therapist torques, N·m"),
            "flags": {"type": "array", "items": {"type": "string"}},
        },
        ("mono_ns", "tau_hat"),
    ),
    "rhhi.GroundTruthTau": _obj(
        "simulated sessions only: the scenario's true therapist torques",
        {"mono_ns": _MONO, "tau": _num_array(N_JOINTS, "N·m")},
        ("mono_ns", "tau"),
    ),
    "rhhi.Event": {
        **_obj(
            "session event",
            {
                "kind": {"type": "string", "description": "session.start, trial.start, mark, ..."},
                "mono_ns": _MONO,
                # variation (trial.start, bias.capture) is a string or a number: left undeclared
                "repetition": {"type": "integer", "description": "trial.start"},
                "index": {"type": "integer", "description": "mark: task point index"},
            },
            ("kind", "mono_ns"),
        ),
        "additionalProperties": True,
    },
    "rhhi.Diagnostics": {
        **_obj("diagnostics (free-form: per-stream rates, drops, parse errors, ...)", {"mono_ns": _MONO}, ("mono_ns",)),
        "additionalProperties": True,
    },
    # Foxglove's well-known schema, so its 3D panel draws the frames.
    "foxglove.FrameTransforms": _obj(
        "foxglove.FrameTransforms",
        {
            "transforms": {
                "type": "array",
                "items": {
                    "title": "foxglove.FrameTransform",
                    "type": "object",
                    "properties": {
                        "timestamp": {
                            "type": "object",
                            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                        },
                        "parent_frame_id": {"type": "string"},
                        "child_frame_id": {"type": "string"},
                        "translation": {
                            "type": "object",
                            "properties": {k: {"type": "number"} for k in "xyz"},
                        },
                        "rotation": {
                            "type": "object",
                            "properties": {k: {"type": "number"} for k in "xyzw"},
                        },
                    },
                },
            }
        },
        ("transforms",),
    ),
}

_FMT_WRENCH_BLOCK = '{"mono_ns":[%s],"bus_time_s":[%s],"raw":[%s],"wrench":[%s],"overload":[%s]}'
_FMT_IMU = '{"mono_ns":%d,"quaternion":[' + _vec(4, DECIMALS_QUAT) + '],"packet_counter":%s,"sample_time_fine":%s}'
_FMT_INTERACTION = (
    '{"mono_ns":%d,"q":['
    + _vec(N_JOINTS, DECIMALS_ANGLE)
    + '],"qdot":['
    + _vec(N_JOINTS, DECIMALS_RATE)
    + '],"tau":['
    + _vec(N_JOINTS, DECIMALS_TORQUE)
    + '],"wrenches":{'
    + ",".join(f'"{name}":[{_vec(6, DECIMALS_WRENCH_COMPENSATED)}]' for name in SENSOR_NAMES)
    + '},"missing":%s}'
)
_FMT_PREDICTION = '{"mono_ns":%d,"tau_hat":[' + _vec(N_JOINTS, DECIMALS_TORQUE) + '],"flags":%s}'
_FMT_GROUND_TRUTH = '{"mono_ns":%d,"tau":[' + _vec(N_JOINTS, DECIMALS_TORQUE) + "]}"
_FMT_SEGMENT = (
    '{"id":%d,"position":[' + _vec(3, DECIMALS_POSITION) + '],"quaternion":[' + _vec(4, DECIMALS_MVN_QUAT) + "]}"
)
_FMT_JOINT = '{"parent":%d,"child":%d,"angles_deg":[' + _vec(3, DECIMALS_DEG) + "]}"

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


def _dumps(value: Any) -> str:
    return _json_compact(_jsonable(value))


def _finish(text: str) -> bytes:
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


# --------------------------------------------------------------------------- codecs (pure)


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
        wrench = _vec(len(values), DECIMALS_WRENCH) % tuple(values)
    else:
        wrench = ""
    return _finish(
        _FMT_WRENCH_BLOCK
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
    return _finish(
        _FMT_IMU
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
    return _finish(
        '{"mono_ns":%d,"sample_counter":%d,"time_code_ms":%d,"segments":[%s],"joints":[%s]}'  # noqa: UP031
        % (sample.host_ns, sample.sample_counter, sample.time_code_ms, segments, joints)
    )


def _encode_interaction_values(t_ns: int, values: list[float], missing: Sequence[str]) -> bytes:
    return _finish(_FMT_INTERACTION % (t_ns, *values, _dumps(list(missing))))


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
    return _encode_interaction_values(sample.t_ns, values, sample.missing)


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
    return _finish('{"transforms":[' + ",".join(items) + "]}")


# --------------------------------------------------------------------------- writer


class SessionWriter:
    """Write one session to an MCAP file; thread-safe; a context manager.

    path: the .mcap file (created/overwritten). metadata: the session metadata
    (pair, persona, task, subject {height_m, mass_kg, ...}, sensors, ...), any
    JSON-able values; written as MCAP metadata records "session" (flattened,
    readable in Foxglove) and "rhhi.session" (the exact JSON the reader uses).
    wall_minus_monotonic_ns: the fixed offset log time = monotonic + offset;
    default: measured now. Offline writers (hw_sim) pass their own so files are
    reproducible. chunk_interval_s: the longest span of a chunk, in log time
    and in real time (≤ 1 s keeps the loss of a killed writer under a second).
    tf_max_rate_hz: /tf is derived from q (recorded in full on /interaction) and
    only drives Foxglove's 3D panel, so write_tf drops calls closer together than
    this (None: keep every one).
    wrench_dividers: {sensor: (force_divider, torque_divider)} of sensors whose
    WrenchSample.wrench is exactly raw / divider (the RFT80 decoding): their
    samples with raw counts are written as counts only, the dividers go in the
    channel metadata and the reader divides. Saves ~180 MB/hour at full rate;
    without it both counts and N/N·m are written.
    wrench_block: RFT80 samples per /rft message (10 at 1000 Hz: one message
    per 10 ms). Per-message overhead (record header, message index) dominated
    the file at one message per sample; 1 gives one sample per message.
    Buffered samples are written on flush/close, so a kill loses ≤ 10 ms more.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: Mapping[str, Any] | None = None,
        *,
        wall_minus_monotonic_ns: int | None = None,
        chunk_interval_s: float = 1.0,
        chunk_size_bytes: int = 8 << 20,
        tf_max_rate_hz: float | None = 30.0,
        wrench_dividers: Mapping[str, tuple[float, float]] | None = None,
        wrench_block: int = 10,
    ) -> None:
        self.path = os.fspath(path)
        if not chunk_interval_s > 0:
            raise RecordingError(f"{self.path}: chunk_interval_s: expected > 0, got {chunk_interval_s!r}")
        if wall_minus_monotonic_ns is None:
            wall_minus_monotonic_ns = time.time_ns() - time.monotonic_ns()
        self.wall_minus_monotonic_ns = int(wall_minus_monotonic_ns)
        self._interval_ns = int(chunk_interval_s * 1e9)
        self._tf_min_step_ns = 0 if not tf_max_rate_hz else int(1e9 / tf_max_rate_hz)
        self._tf_due_ns: int | None = None
        self._dividers = {str(k): (float(v[0]), float(v[1])) for k, v in (wrench_dividers or {}).items()}
        if int(wrench_block) < 1:
            raise RecordingError(f"{self.path}: wrench_block: expected ≥ 1 samples, got {wrench_block!r}")
        self._wrench_block = int(wrench_block)
        self._wrench_buffers: dict[str, list[WrenchSample]] = {}
        self._lock = threading.RLock()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.message_counts: dict[str, int] = {}
        self._chunk_min_ns: int | None = None
        self._chunk_max_ns = 0
        self._chunk_opened_real_ns = 0
        self._closed = False
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            # All indexes: Foxglove's indexed reader refuses chunks without message indexes.
            self._writer = Writer(
                self._file, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD, index_types=IndexType.ALL
            )
            self._writer.start(profile=PROFILE, library=f"rhhi-daq.recording/{SESSION_FORMAT_VERSION}")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the session file: {exc.strerror or exc}") from exc
        meta = dict(metadata or {})
        start_wall_ns = time.monotonic_ns() + self.wall_minus_monotonic_ns
        self.write_metadata(
            "rhhi.time",
            {
                "wall_minus_monotonic_ns": str(self.wall_minus_monotonic_ns),
                "start_wall_ns": str(start_wall_ns),
                "start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(start_wall_ns / 1e9)),
                "format_version": SESSION_FORMAT_VERSION,
                "software_version": _software_version(),
            },
        )
        self.write_metadata("session", _flatten(meta))
        self.write_metadata("rhhi.session", {"json": _dumps(meta)})

    # -- lifecycle

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._emit_wrench_blocks()
            self._closed = True
            try:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            except OSError as exc:
                raise RecordingError(f"{self.path}: cannot finish the session file: {exc.strerror or exc}") from exc
            finally:
                self._file.close()

    def flush(self) -> None:
        """Close the open chunk now and hand it to the OS (survives SIGKILL of this process)."""
        with self._lock:
            self._check_open()
            self._emit_wrench_blocks()
            try:
                self._writer.flush()
            except OSError as exc:
                self._fail(exc)
            self._chunk_min_ns = None

    def flush_if_due(self, now_monotonic_ns: int | None = None) -> bool:
        """Flush if the open chunk is older than chunk_interval_s of real time (call from a timer)."""
        now = time.monotonic_ns() if now_monotonic_ns is None else now_monotonic_ns
        with self._lock:
            if self._chunk_min_ns is not None and now - self._chunk_opened_real_ns >= self._interval_ns:
                self.flush()
                return True
        return False

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: the session file is closed")

    def _fail(self, exc: OSError) -> None:
        # A full disk: stop, keep what is on disk (recover can finish it), say so in one line.
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass
        raise RecordingError(
            f"{self.path}: writing failed ({exc.strerror or exc}); recording stopped, "
            f"what was written can be saved with `rhhi recover {self.path} OUT`"
        ) from exc

    # -- channels

    def _channel(self, topic: str, schema_name: str, metadata: Mapping[str, str] | None = None) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema_id = self._schemas.get(schema_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(SCHEMAS[schema_name]).encode()
                )
                self._schemas[schema_name] = schema_id
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id, metadata=dict(metadata or {})
            )
            self._channels[topic] = channel_id
            self._sequence[channel_id] = 0
            self.message_counts[topic] = 0
        return channel_id

    def _add(
        self, topic: str, schema_name: str, mono_ns: int, payload: bytes, channel_meta: Mapping[str, str] | None = None
    ) -> None:
        log_ns = int(mono_ns) + self.wall_minus_monotonic_ns
        if log_ns < 0:
            raise RecordingError(f"{self.path}: {topic}: expected a monotonic time ≥ -offset, got {mono_ns}")
        with self._lock:
            self._check_open()
            try:
                channel_id = self._channel(topic, schema_name, channel_meta)
                lo = self._chunk_min_ns
                if lo is None:
                    self._chunk_min_ns = self._chunk_max_ns = log_ns
                    self._chunk_opened_real_ns = time.monotonic_ns()
                else:
                    hi = self._chunk_max_ns
                    if (
                        max(hi, log_ns) - min(lo, log_ns) >= self._interval_ns
                        or time.monotonic_ns() - self._chunk_opened_real_ns >= self._interval_ns
                    ):
                        self._writer.flush()
                        self._chunk_min_ns = self._chunk_max_ns = log_ns
                        self._chunk_opened_real_ns = time.monotonic_ns()
                    elif log_ns < lo:
                        self._chunk_min_ns = log_ns
                    elif log_ns > hi:
                        self._chunk_max_ns = log_ns
                sequence = self._sequence[channel_id] + 1
                self._sequence[channel_id] = sequence
                self._writer.add_message(
                    channel_id=channel_id, log_time=log_ns, data=payload, publish_time=log_ns, sequence=sequence
                )
                self.message_counts[topic] += 1
            except OSError as exc:
                self._fail(exc)

    # -- per-sample writes (the daemon's consumers)

    def write_wrench(self, sample: WrenchSample) -> None:
        """One RFT80 sample on /rft/<sensor>/wrench (buffered into blocks of wrench_block samples)."""
        with self._lock:
            self._check_open()
            buffer = self._wrench_buffers.setdefault(sample.sensor, [])
            if buffer and (buffer[0].raw is None) != (sample.raw is None):
                self._emit_wrench_block(sample.sensor)  # a block is all counts or all decoded
                buffer = self._wrench_buffers[sample.sensor]
            buffer.append(sample)
            if len(buffer) >= self._wrench_block:
                self._emit_wrench_block(sample.sensor)

    def _emit_wrench_block(self, sensor: str) -> None:
        samples = self._wrench_buffers.get(sensor)
        if not samples:
            return
        self._wrench_buffers[sensor] = []
        dividers = self._dividers.get(sensor)
        self._add(
            WRENCH_TOPIC.format(sensor),
            "rhhi.RftWrench",
            samples[0].host_ns,
            encode_wrench_block(samples, decoded=dividers is None),
            _divider_meta(dividers),
        )

    def _emit_wrench_blocks(self) -> None:
        for sensor in list(self._wrench_buffers):
            self._emit_wrench_block(sensor)

    def write_imu(self, sample: ImuSample) -> None:
        """One tracker orientation on /xsens/imu/<tracker>."""
        self._add(IMU_TOPIC.format(sample.tracker), "rhhi.XsensImu", sample.host_ns, encode_imu(sample))

    def write_pose(self, sample: PoseSample) -> None:
        """One MVN sample on /xsens/mvn/pose."""
        self._add(TOPIC_POSE, "rhhi.MvnPose", sample.host_ns, encode_pose(sample))

    def write_interaction(self, sample: InteractionSample) -> None:
        """One 100 Hz tick on /interaction (log time = the grid time)."""
        self._add(TOPIC_INTERACTION, "rhhi.Interaction", sample.t_ns, encode_interaction(sample))

    def write_prediction(self, learner: str, t_ns: int, tau_hat: np.ndarray, flags: Sequence[str] = ()) -> None:
        """τ̂ (10,) N·m of `learner` for grid time t_ns on /prediction/<learner>."""
        values = np.asarray(tau_hat, dtype=float).reshape(N_JOINTS).tolist()
        payload = _finish(_FMT_PREDICTION % (t_ns, *values, _dumps(list(flags))))
        self._add(PREDICTION_TOPIC.format(learner), "rhhi.Prediction", t_ns, payload)

    def write_ground_truth(self, t_ns: int, tau: np.ndarray) -> None:
        """The simulator's true therapist torques (10,) N·m at t_ns on /ground_truth/tau."""
        values = np.asarray(tau, dtype=float).reshape(N_JOINTS).tolist()
        self._add(TOPIC_GROUND_TRUTH, "rhhi.GroundTruthTau", t_ns, _finish(_FMT_GROUND_TRUTH % (t_ns, *values)))

    def write_event(self, kind: str, host_ns: int, /, **fields: Any) -> None:
        """An event on /events: kind (EVENT_* constants) at host monotonic ns, with JSON-able fields.

        trial.start takes variation=, repetition=; mark takes index= (the task point).
        """
        if "kind" in fields or "mono_ns" in fields:
            raise RecordingError(f"{self.path}: /events: 'kind' and 'mono_ns' are reserved field names")
        body = {"kind": str(kind), "mono_ns": int(host_ns), **fields}
        self._add(TOPIC_EVENTS, "rhhi.Event", host_ns, _dumps(body).encode())

    def write_diagnostics(self, host_ns: int, diagnostics: Mapping[str, Any]) -> None:
        """A free-form diagnostics dict (rates, drops, parse errors, overloads, latency) on /diagnostics."""
        body = {**diagnostics, "mono_ns": int(host_ns)}
        self._add(TOPIC_DIAGNOSTICS, "rhhi.Diagnostics", host_ns, _dumps(body).encode())

    def write_tf(self, host_ns: int, transforms: Iterable[Transform | tuple]) -> None:
        """Frame transforms (see `tf_from_poses`) as foxglove.FrameTransforms on /tf (rate-limited)."""
        host_ns = int(host_ns)
        with self._lock:
            step, due = self._tf_min_step_ns, self._tf_due_ns
            if step:
                if due is not None and due - step <= host_ns < due:
                    return
                # keep the average rate at tf_max_rate_hz: the next slot follows the last, not the last call
                due = host_ns + step if due is None or host_ns >= due + step or host_ns < due - step else due + step
                self._tf_due_ns = due
        payload = encode_tf(int(host_ns) + self.wall_minus_monotonic_ns, transforms)
        self._add(TOPIC_TF, "foxglove.FrameTransforms", host_ns, payload)

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (string values), e.g. sensor identities found at start-up."""
        with self._lock:
            self._check_open()
            try:
                self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
            except OSError as exc:
                self._fail(exc)

    def attach_calibration(self, toml_text: str | bytes, name: str = "calibration.toml") -> None:
        """Attach the calibration file (TOML text) as it was when the session ran."""
        data = toml_text.encode() if isinstance(toml_text, str) else bytes(toml_text)
        now = time.time_ns()
        with self._lock:
            self._check_open()
            try:
                self._writer.add_attachment(
                    create_time=now, log_time=now, name=name, media_type="application/toml", data=data
                )
            except OSError as exc:
                self._fail(exc)

    # -- bulk writes (offline writers: hw_sim cohort)

    def write_interaction_batch(
        self,
        t_ns: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
        tau: np.ndarray,
        wrenches: np.ndarray,
        missing: Sequence[Sequence[str]] | None = None,
    ) -> None:
        """N ticks at once. t_ns: (N,) monotonic ns; q, qdot, tau: (N, 10); wrenches: (N, 3, 6)."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        try:
            values = np.concatenate(
                [
                    np.asarray(q, dtype=float).reshape(n, N_JOINTS),
                    np.asarray(qdot, dtype=float).reshape(n, N_JOINTS),
                    np.asarray(tau, dtype=float).reshape(n, N_JOINTS),
                    np.asarray(wrenches, dtype=float).reshape(n, len(SENSOR_NAMES) * 6),
                ],
                axis=1,
            ).tolist()
        except ValueError as exc:
            raise RecordingError(f"{self.path}: /interaction batch: expected N={n} rows of q, qdot, tau (N, 10), "
                                 f"wrenches (N, 3, 6): {exc}") from exc
        for i, ti in enumerate(t.tolist()):
            self._add(
                TOPIC_INTERACTION,
                "rhhi.Interaction",
                ti,
                _encode_interaction_values(ti, values[i], missing[i] if missing is not None else ()),
            )

    def write_ground_truth_batch(self, t_ns: np.ndarray, tau: np.ndarray) -> None:
        """t_ns: (N,), tau: (N, 10) N·m."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        rows = _rows(self.path, TOPIC_GROUND_TRUTH, tau, t.shape[0], N_JOINTS)
        for ti, row in zip(t.tolist(), rows, strict=True):
            self._add(TOPIC_GROUND_TRUTH, "rhhi.GroundTruthTau", ti, _finish(_FMT_GROUND_TRUTH % (ti, *row)))

    def write_prediction_batch(self, learner: str, t_ns: np.ndarray, tau_hat: np.ndarray) -> None:
        """t_ns: (N,), tau_hat: (N, 10) N·m."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        topic = PREDICTION_TOPIC.format(learner)
        rows = _rows(self.path, topic, tau_hat, t.shape[0], N_JOINTS)
        for ti, row in zip(t.tolist(), rows, strict=True):
            self._add(topic, "rhhi.Prediction", ti, _finish(_FMT_PREDICTION % (ti, *row, "[]")))

    def write_wrench_batch(
        self,
        sensor: str,
        host_ns: np.ndarray,
        wrench: np.ndarray,
        raw: np.ndarray | None = None,
        overload: np.ndarray | None = None,
    ) -> None:
        """host_ns: (N,), wrench: (N, 6) N/N·m, raw: (N, 6) int counts, overload: (N,) int bits."""
        t = np.asarray(host_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        topic = WRENCH_TOPIC.format(sensor)
        rows = _rows(self.path, topic, wrench, n, 6)
        raws = []
        if raw is not None:
            raws = [",".join(map(str, r)) for r in np.asarray(raw).astype(np.int64).reshape(n, 6).tolist()]
        ovl = [0] * n if overload is None else np.asarray(overload).astype(np.int64).reshape(n).tolist()
        decoded = self._dividers.get(sensor) is None or raw is None
        meta = _divider_meta(self._dividers.get(sensor))
        with self._lock:
            self._emit_wrench_block(sensor)  # samples given one by one before this batch go first
        times = t.tolist()
        for lo in range(0, n, self._wrench_block):
            hi = min(n, lo + self._wrench_block)
            wrench_text = ""
            if decoded:
                values = [v for row in rows[lo:hi] for v in row]
                wrench_text = _vec(len(values), DECIMALS_WRENCH) % tuple(values)
            payload = _finish(
                _FMT_WRENCH_BLOCK
                % (
                    ",".join(map(str, times[lo:hi])),
                    ",".join(["null"] * (hi - lo)),
                    ",".join(raws[lo:hi]),
                    wrench_text,
                    ",".join(map(str, ovl[lo:hi])),
                )
            )
            self._add(topic, "rhhi.RftWrench", times[lo], payload, meta)

    def write_imu_batch(
        self,
        tracker: str,
        host_ns: np.ndarray,
        quaternion: np.ndarray,
        packet_counter: np.ndarray | None = None,
        sample_time_fine: np.ndarray | None = None,
    ) -> None:
        """host_ns: (N,), quaternion: (N, 4) [w, x, y, z], counters: (N,) ints."""
        t = np.asarray(host_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        topic = IMU_TOPIC.format(tracker)
        rows = _rows(self.path, topic, quaternion, n, 4)
        pc = (
            ["null"] * n
            if packet_counter is None
            else [str(v) for v in np.asarray(packet_counter).astype(np.int64).tolist()]
        )
        stf = (
            ["null"] * n
            if sample_time_fine is None
            else [str(v) for v in np.asarray(sample_time_fine).astype(np.int64).tolist()]
        )
        for i, ti in enumerate(t.tolist()):
            self._add(topic, "rhhi.XsensImu", ti, _finish(_FMT_IMU % (ti, *rows[i], pc[i], stf[i])))


def _divider_meta(dividers: tuple[float, float] | None) -> dict[str, str] | None:
    if dividers is None:
        return None
    return {"force_divider": repr(dividers[0]), "torque_divider": repr(dividers[1])}


def _rows(path: str, topic: str, values: np.ndarray, n: int, width: int) -> list[list[float]]:
    try:
        return np.asarray(values, dtype=float).reshape(n, width).tolist()
    except ValueError as exc:
        raise RecordingError(f"{path}: {topic} batch: expected ({n}, {width}) values: {exc}") from exc


def _software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"rhhi {version('rhhi')}, mcap {version('mcap')}"
    except PackageNotFoundError:
        return "rhhi (not installed)"


def _flatten(meta: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in meta.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "."))
        elif isinstance(value, str):
            out[name] = value
        else:
            out[name] = _dumps(value)
    return out


# --------------------------------------------------------------------------- reading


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
_PARSE_ERRORS = (
    McapError,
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


def _chunk_records(chunk: Chunk) -> list:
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
    plain = Chunk(
        compression="",
        data=data,
        message_start_time=chunk.message_start_time,
        message_end_time=chunk.message_end_time,
        uncompressed_crc=0,
        uncompressed_size=len(data),
    )
    return breakup_chunk(plain)


@dataclass
class _Scan:
    """What one pass of the stream reader over a file found."""

    header: Header | None = None
    records: list = field(default_factory=list)  # Metadata, Attachment, and ("chunk", [records]) in file order
    chunks: int = 0
    bad_chunks: int = 0
    good_end: int = 0  # offset just past the last complete record
    complete: bool = False  # footer + closing magic present
    statistics: Statistics | None = None
    error: str | None = None


def _scan(path: str, tolerate_damage: bool, sink: Callable[[Any], None] | None = None) -> _Scan:
    """Read the file record by record with mcap's StreamReader, handing each item to `sink` as it comes.

    Items, in file order: the Header, Metadata and Attachment records, and
    ("chunk", [Schema | Channel | Message records]) per chunk, so an hour-long
    file is never held in memory (default sink: collect into scan.records).
    tolerate_damage=False: the first problem raises RecordingError. True: a
    chunk that fails its checks is skipped and a torn tail ends the scan.
    """
    scan = _Scan()
    if sink is None:
        sink = scan.records.append
    try:
        f = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open the session file: {exc.strerror or exc}") from exc
    with f:
        size = os.fstat(f.fileno()).st_size
        bounded = _BoundedFile(f, size)
        reader = StreamReader(bounded, emit_chunks=True, record_size_limit=max(size, 1))
        records = reader.records
        in_summary = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                scan.complete = True
                break
            except _PARSE_ERRORS as exc:
                if bounded.pos == 0 or scan.header is None:
                    raise RecordingError(f"{path}: not an MCAP file ({_describe(exc)})") from exc
                scan.error = f"torn or corrupt record at byte {scan.good_end} ({_describe(exc)})"
                if not tolerate_damage:
                    raise RecordingError(_damage_message(path, scan.error)) from exc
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
                    contents = _chunk_records(record)
                except _PARSE_ERRORS as exc:
                    scan.bad_chunks += 1
                    if not tolerate_damage:
                        raise RecordingError(
                            _damage_message(path, f"chunk {scan.chunks} is corrupt ({_describe(exc)})")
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


def _describe(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _damage_message(path: str, what: str) -> str:
    return f"{path}: {what}; if the recorder was killed, run `rhhi recover {path} FIXED.mcap`"


@dataclass(frozen=True)
class Event:
    """One /events record: kind, host monotonic ns, and its fields."""

    kind: str
    t_ns: int
    fields: dict[str, Any]


@dataclass
class Trial:
    """One trial (trial.start .. trial.stop) of the /interaction stream.

    t_ns: (N,) monotonic ns; t: (N,) s since the trial's first sample; q, qdot,
    tau: (N, 10) rad, rad/s, N·m; wrenches: (N, 3, 6); tau_true: (N, 10) ground
    truth interpolated onto t_ns (simulated sessions) or None; task_points: (K,)
    sample indices of the marks, in the order marked; task_point_ids: (K,) the
    task point index each mark named.
    """

    index: int
    variation: Any
    repetition: Any
    start_ns: int
    stop_ns: int
    t_ns: np.ndarray
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    wrenches: np.ndarray
    tau_true: np.ndarray | None
    task_points: np.ndarray
    task_point_ids: np.ndarray
    missing: list[tuple[str, ...]]


@dataclass
class Session:
    """A session file read back. Times are host monotonic ns (wall = t + wall_minus_monotonic_ns).

    interaction: {"t_ns" (N,), "q", "qdot", "tau" (N, 10), "wrenches" (N, 3, 6)} plus .interaction_missing;
    wrench[sensor]: per sample {"t_ns" (M,), "wrench" (M, 6) N/N·m, "raw" (M, 6) counts (nan where the
    driver gave none), "overload" (M,), "bus_time_s" (M,) (nan where none)};
    imu[tracker]: {"t_ns", "quaternion" (M, 4), "packet_counter", "sample_time_fine"} (nan where absent);
    pose: {"t_ns", "sample_counter", "time_code_ms", "segment_ids" (S,), "positions" (M, S, 3),
    "quaternions" (M, S, 4), "joints" [(parent, child)], "joint_angles_deg" (M, J, 3)};
    predictions[learner]: {"t_ns", "tau_hat" (M, 10)}; ground_truth: {"t_ns", "tau"} or None.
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
    predictions: dict[str, dict[str, np.ndarray]]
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


def _arr(values: list, dtype: Any = float) -> np.ndarray:
    return np.array(values, dtype=dtype)


def _opt_arr(values: list) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def read_session(path: str | os.PathLike, raw: bool = True) -> Session:
    """Read a closed session file. raw=False skips the device topics, /tf and /diagnostics (faster).

    A truncated or corrupt file raises RecordingError naming the file and the damage.
    """
    path = os.fspath(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata_records: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    per_topic: dict[str, list[dict[str, Any]]] = {}
    counts: dict[int, int] = {}
    tf_count = 0

    def take(item: Any) -> None:
        # Decode as the stream goes by: only JSON bodies of the wanted topics stay in memory.
        nonlocal tf_count
        if isinstance(item, Metadata):
            metadata_records[item.name] = dict(item.metadata)
            return
        if isinstance(item, Attachment):
            attachments[item.name] = item.data
            return
        if isinstance(item, Header):
            return
        for record in item[1]:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.schema_id != 0 and record.schema_id not in schemas:
                    raise RecordingError(_damage_message(path, f"channel {record.topic!r} has no schema record"))
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise RecordingError(_damage_message(path, f"message on unknown channel {record.channel_id}"))
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                topic = channel.topic
                if topic == TOPIC_TF:
                    tf_count += 1
                    if not raw:
                        continue
                if not raw and (topic.startswith(("/rft/", "/xsens/")) or topic == TOPIC_DIAGNOSTICS):
                    continue
                if channel.message_encoding != "json":
                    continue
                body = json.loads(record.data)
                if not isinstance(body, dict):
                    raise RecordingError(_damage_message(path, f"{topic}: a message is not a JSON object"))
                per_topic.setdefault(topic, []).append(body)

    try:
        scan = _scan(path, tolerate_damage=False, sink=take)
    except _PARSE_ERRORS as exc:
        raise RecordingError(_damage_message(path, f"unexpected content ({_describe(exc)})")) from exc
    if not scan.complete or scan.statistics is None:
        raise RecordingError(
            _damage_message(path, f"no summary/footer after byte {scan.good_end} (the file was not closed)")
        )
    try:
        return _build_session(
            path, scan, schemas, channels, metadata_records, attachments, per_topic, counts, tf_count
        )
    except _PARSE_ERRORS as exc:
        raise RecordingError(_damage_message(path, f"unexpected content ({_describe(exc)})")) from exc


def _build_session(
    path: str,
    scan: _Scan,
    schemas: dict[int, Schema],
    channels: dict[int, Channel],
    metadata_records: dict[str, dict[str, str]],
    attachments: dict[str, bytes],
    per_topic: dict[str, list[dict[str, Any]]],
    counts: dict[int, int],
    tf_count: int,
) -> Session:
    """Turn the decoded bodies of one pass into a Session."""
    stats = scan.statistics
    if stats is not None and sum(counts.values()) != stats.message_count:
        raise RecordingError(
            _damage_message(path, f"{sum(counts.values())} messages read, the summary says {stats.message_count}")
        )

    offset_text = metadata_records.get("rhhi.time", {}).get("wall_minus_monotonic_ns", "0")
    try:
        offset = int(offset_text)
    except ValueError as exc:
        raise RecordingError(f"{path}: metadata rhhi.time.wall_minus_monotonic_ns: expected an integer") from exc
    meta_json = metadata_records.get("rhhi.session", {}).get("json")
    metadata = json.loads(meta_json) if meta_json is not None else dict(metadata_records.get("session", {}))
    if not isinstance(metadata, dict):
        raise RecordingError(f"{path}: metadata rhhi.session: expected a JSON object")

    def sorted_bodies(topic: str) -> list[dict[str, Any]]:
        bodies = per_topic.get(topic, [])
        bodies.sort(key=lambda b: int(b["mono_ns"]))
        return bodies

    inter = sorted_bodies(TOPIC_INTERACTION)
    interaction = {
        "t_ns": _arr([b["mono_ns"] for b in inter], np.int64),
        "q": _arr([b["q"] for b in inter]).reshape(-1, N_JOINTS),
        "qdot": _arr([b["qdot"] for b in inter]).reshape(-1, N_JOINTS),
        "tau": _arr([b["tau"] for b in inter]).reshape(-1, N_JOINTS),
        "wrenches": _arr([[b["wrenches"][s] for s in SENSOR_NAMES] for b in inter]).reshape(-1, len(SENSOR_NAMES), 6),
    }
    interaction_missing = [tuple(b.get("missing") or ()) for b in inter]

    topic_meta = {c.topic: c.metadata for c in channels.values()}
    wrench: dict[str, dict[str, np.ndarray]] = {}
    imu: dict[str, dict[str, np.ndarray]] = {}
    predictions: dict[str, dict[str, np.ndarray]] = {}
    for topic in sorted(per_topic):
        if topic.startswith("/rft/") and topic.endswith("/wrench"):
            wrench[topic[len("/rft/") : -len("/wrench")]] = _wrench_arrays(topic, per_topic[topic],
                                                                           topic_meta.get(topic, {}))
        elif topic.startswith("/xsens/imu/"):
            bodies = sorted_bodies(topic)
            imu[topic[len("/xsens/imu/") :]] = {
                "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
                "quaternion": _arr([b["quaternion"] for b in bodies]).reshape(-1, 4),
                "packet_counter": _opt_arr([b.get("packet_counter") for b in bodies]),
                "sample_time_fine": _opt_arr([b.get("sample_time_fine") for b in bodies]),
            }
        elif topic.startswith("/prediction/"):
            bodies = sorted_bodies(topic)
            predictions[topic[len("/prediction/") :]] = {
                "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
                "tau_hat": _arr([b["tau_hat"] for b in bodies]).reshape(-1, N_JOINTS),
            }

    pose = _pose_arrays(sorted_bodies(TOPIC_POSE)) if TOPIC_POSE in per_topic else None
    ground_truth = None
    if TOPIC_GROUND_TRUTH in per_topic:
        bodies = sorted_bodies(TOPIC_GROUND_TRUTH)
        ground_truth = {
            "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
            "tau": _arr([b["tau"] for b in bodies]).reshape(-1, N_JOINTS),
        }
    events = [
        Event(str(b["kind"]), int(b["mono_ns"]), {k: v for k, v in b.items() if k not in ("kind", "mono_ns")})
        for b in sorted_bodies(TOPIC_EVENTS)
    ]
    diagnostics = [
        (int(b["mono_ns"]), {k: v for k, v in b.items() if k != "mono_ns"}) for b in sorted_bodies(TOPIC_DIAGNOSTICS)
    ]
    message_counts = {channels[cid].topic: n for cid, n in counts.items()}
    for channel in channels.values():
        message_counts.setdefault(channel.topic, 0)
    topic_schemas = {
        c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "") for c in channels.values()
    }
    trials = split_trials(events, interaction, interaction_missing, ground_truth)
    return Session(
        path=path,
        metadata=metadata,
        metadata_records=metadata_records,
        wall_minus_monotonic_ns=offset,
        attachments=attachments,
        events=events,
        interaction=interaction,
        interaction_missing=interaction_missing,
        wrench=wrench,
        imu=imu,
        pose=pose,
        predictions=predictions,
        ground_truth=ground_truth,
        diagnostics=diagnostics,
        tf_count=tf_count,
        message_counts=message_counts,
        schemas=topic_schemas,
        trials=trials,
    )


def _wrench_arrays(topic: str, blocks: list[dict[str, Any]], meta: Mapping[str, str]) -> dict[str, np.ndarray]:
    """Unpack the /rft blocks of one sensor into per-sample arrays, sorted by reception time."""
    t_ns, bus, raw, decoded, overload = [], [], [], [], []
    scale = None
    if "force_divider" in meta:
        fd, td = float(meta["force_divider"]), float(meta["torque_divider"])
        scale = np.array([fd, fd, fd, td, td, td])
    for b in blocks:
        times = b["mono_ns"]
        n = len(times)
        counts = np.array(b.get("raw") or [np.nan] * (6 * n), dtype=float).reshape(n, 6)
        values = b.get("wrench") or []
        if values:
            values = np.array(values, dtype=float).reshape(n, 6)
        elif scale is not None:
            values = counts / scale
        else:
            raise RecordingError(f"{topic}: a block has neither wrench values nor counts with dividers")
        t_ns.extend(times)
        bus.extend(b.get("bus_time_s") or [None] * n)
        overload.extend(b.get("overload") or [0] * n)
        raw.append(counts)
        decoded.append(values)
    order = np.argsort(np.array(t_ns, dtype=np.int64), kind="stable")
    return {
        "t_ns": np.array(t_ns, dtype=np.int64)[order],
        "wrench": (np.concatenate(decoded) if decoded else np.zeros((0, 6)))[order],
        "raw": (np.concatenate(raw) if raw else np.zeros((0, 6)))[order],
        "overload": np.array(overload, dtype=np.int64).reshape(-1)[order],
        "bus_time_s": _opt_arr(bus)[order],
    }


def _pose_arrays(bodies: list[dict[str, Any]]) -> dict[str, Any]:
    segment_ids = sorted({int(s["id"]) for b in bodies for s in b.get("segments", [])})
    joints = sorted({(int(j["parent"]), int(j["child"])) for b in bodies for j in b.get("joints", [])})
    seg_index = {sid: i for i, sid in enumerate(segment_ids)}
    joint_index = {pc: i for i, pc in enumerate(joints)}
    m = len(bodies)
    positions = np.full((m, len(segment_ids), 3), np.nan)
    quaternions = np.full((m, len(segment_ids), 4), np.nan)
    angles = np.full((m, len(joints), 3), np.nan)
    for i, b in enumerate(bodies):
        for s in b.get("segments", []):
            k = seg_index[int(s["id"])]
            positions[i, k] = _opt_arr(s["position"])
            quaternions[i, k] = _opt_arr(s["quaternion"])
        for j in b.get("joints", []):
            angles[i, joint_index[(int(j["parent"]), int(j["child"]))]] = _opt_arr(j["angles_deg"])
    return {
        "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
        "sample_counter": _arr([b.get("sample_counter", -1) for b in bodies], np.int64),
        "time_code_ms": _arr([b.get("time_code_ms", -1) for b in bodies], np.int64),
        "segment_ids": np.array(segment_ids, dtype=np.int64),
        "positions": positions,
        "quaternions": quaternions,
        "joints": joints,
        "joint_angles_deg": angles,
    }


def split_trials(
    events: Sequence[Event],
    interaction: Mapping[str, np.ndarray],
    missing: Sequence[tuple[str, ...]] | None = None,
    ground_truth: Mapping[str, np.ndarray] | None = None,
) -> list[Trial]:
    """Cut /interaction into trials by trial.start / trial.stop events (a start without stop runs to the end).

    A sample belongs to a trial when start_ns ≤ t_ns ≤ stop_ns; a mark maps to
    the first sample at or after it.
    """
    t_all = interaction["t_ns"]
    trials: list[Trial] = []
    open_start: Event | None = None
    spans: list[tuple[Event, int]] = []
    for event in events:
        if event.kind == EVENT_TRIAL_START:
            if open_start is not None:  # a start without a stop: the new start ends it
                spans.append((open_start, event.t_ns - 1))
            open_start = event
        elif event.kind == EVENT_TRIAL_STOP and open_start is not None:
            spans.append((open_start, event.t_ns))
            open_start = None
    if open_start is not None:
        spans.append((open_start, int(t_all[-1]) if t_all.size else open_start.t_ns))
    marks = [e for e in events if e.kind == EVENT_MARK]
    for index, (start, stop_ns) in enumerate(spans):
        lo = int(np.searchsorted(t_all, start.t_ns, side="left"))
        hi = int(np.searchsorted(t_all, stop_ns, side="right"))
        t_ns = t_all[lo:hi]
        tau_true = None
        if ground_truth is not None and ground_truth["t_ns"].size:
            gt_t = ground_truth["t_ns"].astype(float)
            tau_true = np.stack(
                [np.interp(t_ns.astype(float), gt_t, ground_truth["tau"][:, j], left=np.nan, right=np.nan)
                 for j in range(N_JOINTS)],
                axis=1,
            ).reshape(-1, N_JOINTS)
        points, ids = [], []
        for mark in marks:
            if start.t_ns <= mark.t_ns <= stop_ns:
                k = int(np.searchsorted(t_ns, mark.t_ns, side="left"))
                if k < t_ns.size:
                    points.append(k)
                    raw_id = mark.fields.get("index", len(ids))
                    ids.append(int(raw_id) if isinstance(raw_id, int | float) else len(ids))
        trials.append(
            Trial(
                index=index,
                variation=start.fields.get("variation"),
                repetition=start.fields.get("repetition"),
                start_ns=start.t_ns,
                stop_ns=stop_ns,
                t_ns=t_ns,
                t=(t_ns - t_ns[0]) / 1e9 if t_ns.size else np.zeros(0),
                q=interaction["q"][lo:hi],
                qdot=interaction["qdot"][lo:hi],
                tau=interaction["tau"][lo:hi],
                wrenches=interaction["wrenches"][lo:hi],
                tau_true=tau_true,
                task_points=np.array(points, dtype=np.int64),
                task_point_ids=np.array(ids, dtype=np.int64),
                missing=list(missing[lo:hi]) if missing is not None else [],
            )
        )
    return trials


# --------------------------------------------------------------------------- recovery


def recover(in_path: str | os.PathLike, out_path: str | os.PathLike) -> dict[str, int]:
    """Rewrite a damaged session (killed writer: no summary/footer, torn last chunk) into a valid file.

    Every complete chunk that passes its checks is kept with its messages, as
    its own chunk; metadata and attachments are kept. Returns
    {"messages": kept, "chunks": kept, "chunks_dropped": corrupt ones,
    "bytes_dropped": bytes after the last complete record}.
    """
    in_path, out_path = os.fspath(in_path), os.fspath(out_path)
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise RecordingError(f"{out_path}: recover needs a different output file than its input")
    part_path = out_path + ".part"  # renamed over OUT only once complete
    try:
        out = open(part_path, "wb")  # noqa: SIM115
    except OSError as exc:
        raise RecordingError(f"{out_path}: cannot create: {exc.strerror or exc}") from exc
    counts = {"messages": 0, "chunks": 0}
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    schemas: dict[int, Schema] = {}
    writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=1 << 62)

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

    ok = False
    try:
        with out:
            scan = _scan(in_path, tolerate_damage=True, sink=copy)
            writer.finish()
        os.replace(part_path, out_path)
        ok = True
    except OSError as exc:
        raise RecordingError(f"{out_path}: writing the recovered file failed: {exc.strerror or exc}") from exc
    except _PARSE_ERRORS as exc:
        raise RecordingError(f"{in_path}: cannot be recovered ({_describe(exc)})") from exc
    finally:
        if not ok:
            with contextlib.suppress(OSError):
                os.remove(part_path)
    return {
        "messages": counts["messages"],
        "chunks": counts["chunks"],
        "chunks_dropped": scan.bad_chunks,
        "bytes_dropped": os.path.getsize(in_path) - scan.good_end,
    }


def iter_chunk_spans(path: str | os.PathLike) -> Iterator[tuple[int, int, int]]:
    """(message_start_time, message_end_time, message count) of each chunk of a file, in file order."""
    scan = _scan(os.fspath(path), tolerate_damage=False)
    for item in scan.records:
        if isinstance(item, tuple):  # chunk contents (Header, Metadata, Attachment records are not)
            msgs = [r for r in item[1] if isinstance(r, Message)]
            if msgs:
                yield min(m.log_time for m in msgs), max(m.log_time for m in msgs), len(msgs)
