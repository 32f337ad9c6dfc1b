"""The session file's vocabulary: profile, topic names, decimals written, JSON Schemas, channel metadata.

Everything here describes the file and nothing does I/O: the writer, the
reader and other MCAP tools agree through these names (docs/recording.md has
the full field list).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from daq.samples import N_JOINTS, SENSOR_NAMES

PROFILE = "rhhi"
SESSION_FORMAT_VERSION = "1"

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


def divider_metadata(dividers: tuple[float, float] | None) -> dict[str, str] | None:
    """The /rft channel metadata of a sensor written as counts only: its (force, torque) dividers; None if decoded."""
    if dividers is None:
        return None
    return {"force_divider": repr(dividers[0]), "torque_divider": repr(dividers[1])}
