"""Message decoders (pure): the JSON bodies of each topic -> numpy arrays (the inverse of `encode`).

Each function takes the bodies of one topic, in mono_ns order unless it says
otherwise, and returns the arrays a `Session` holds; JSON null reads back as NaN.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from daq.errors import RecordingError
from daq.recording.trials import Event
from daq.samples import N_JOINTS, SENSOR_NAMES


def _arr(values: list, dtype: Any = float) -> np.ndarray:
    return np.array(values, dtype=dtype)


def _opt_arr(values: list) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def decode_interaction(bodies: list[dict[str, Any]]) -> tuple[dict[str, np.ndarray], list[tuple[str, ...]]]:
    """/interaction -> {"t_ns" (N,), "q", "qdot", "tau" (N, 10), "wrenches" (N, 3, 6)}, and each tick's late streams."""
    interaction = {
        "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
        "q": _arr([b["q"] for b in bodies]).reshape(-1, N_JOINTS),
        "qdot": _arr([b["qdot"] for b in bodies]).reshape(-1, N_JOINTS),
        "tau": _arr([b["tau"] for b in bodies]).reshape(-1, N_JOINTS),
        "wrenches": _arr([[b["wrenches"][s] for s in SENSOR_NAMES] for b in bodies]).reshape(-1, len(SENSOR_NAMES), 6),
    }
    missing = [tuple(b.get("missing") or ()) for b in bodies]
    return interaction, missing


def decode_wrench_blocks(topic: str, blocks: list[dict[str, Any]], meta: Mapping[str, str]) -> dict[str, np.ndarray]:
    """Unpack the /rft blocks of one sensor (any order) into per-sample arrays, sorted by reception time."""
    t_ns, raw, decoded = [], [], []
    bus: list[float | None] = []
    overload: list[int] = []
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


def decode_imu(bodies: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """/xsens/imu/<tracker> -> {"t_ns", "quaternion" (M, 4), "packet_counter", "sample_time_fine" (M,) (nan: none)}."""
    return {
        "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
        "quaternion": _arr([b["quaternion"] for b in bodies]).reshape(-1, 4),
        "packet_counter": _opt_arr([b.get("packet_counter") for b in bodies]),
        "sample_time_fine": _opt_arr([b.get("sample_time_fine") for b in bodies]),
    }


def decode_prediction(bodies: list[dict[str, Any]]) -> dict[str, Any]:
    """/prediction/<learner> -> {"t_ns" (M,), "tau_hat" (M, 10) N·m, "flags" [M tuples of flag names]}."""
    return {
        "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
        "tau_hat": _arr([b["tau_hat"] for b in bodies]).reshape(-1, N_JOINTS),
        "flags": [tuple(str(f) for f in b.get("flags", ())) for b in bodies],
    }


def decode_pose(bodies: list[dict[str, Any]]) -> dict[str, Any]:
    """/xsens/mvn/pose -> per-sample arrays over every segment and joint seen (nan where a sample lacks one)."""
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


def decode_ground_truth(bodies: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """/ground_truth/tau -> {"t_ns" (M,), "tau" (M, 10) N·m}."""
    return {
        "t_ns": _arr([b["mono_ns"] for b in bodies], np.int64),
        "tau": _arr([b["tau"] for b in bodies]).reshape(-1, N_JOINTS),
    }


def decode_events(bodies: list[dict[str, Any]]) -> list[Event]:
    """/events -> Events (kind, mono_ns, every other field)."""
    return [
        Event(str(b["kind"]), int(b["mono_ns"]), {k: v for k, v in b.items() if k not in ("kind", "mono_ns")})
        for b in bodies
    ]


def decode_diagnostics(bodies: list[dict[str, Any]]) -> list[tuple[int, dict[str, Any]]]:
    """/diagnostics -> (mono_ns, every other field) per record."""
    return [(int(b["mono_ns"]), {k: v for k, v in b.items() if k != "mono_ns"}) for b in bodies]
