"""Prediction outputs for a robot controller: the fixed binary UDP datagram (codec), its sender, an optional LSL outlet.

The datagram (docs/prediction.md), little-endian, 116 bytes::

    offset size type         field
    0      4    char[4]      magic b"RHTP" (rhhi torque prediction)
    4      2    uint16       version (1)
    6      2    uint16       n_joints (10)
    8      8    uint64       sequence: +1 per datagram, from 0 at daemon start
    16     8    int64        t_ns: the tick's grid time, host monotonic ns (as /interaction mono_ns)
    24     8    int64        sent_ns: host monotonic ns just before the datagram was sent
    32     80   float64[10]  tau_hat N·m, joint order of daq.body (0 where a flag says "not valid")
    112    4    uint32       flags (FLAG_* bits below)

`encode_datagram` / `decode_datagram` are pure; `UdpPredictionSender` owns the
socket; `LslOutlets` pushes /interaction and the predictions to Lab Streaming
Layer when pylsl (the optional extra ``lsl``) is installed.
"""

from __future__ import annotations

import json
import socket
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.errors import ProtocolError

MAGIC = b"RHTP"
VERSION = 1
N_JOINTS = 10
DATAGRAM = struct.Struct("<4sHHQqq10dI")
DATAGRAM_SIZE = DATAGRAM.size  # 116

# flag bits: why τ̂ is what it is
FLAG_CLAMPED = 1 << 0  # at least one joint was clipped to its configured limit
FLAG_DISABLED = 1 << 1  # prediction is in a safety stop (τ̂ = 0) until `prediction.enable`
FLAG_NAN = 1 << 2  # the learner returned NaN/inf (latched while disabled)
FLAG_OVERRUN = 1 << 3  # the learner's step took longer than its budget (τ̂ = 0; latched while disabled)
FLAG_NO_MODEL = 1 << 4  # no model is loaded (τ̂ = 0)
FLAG_ERROR = 1 << 5  # the learner's step raised (latched while disabled)
FLAG_IDLE = 1 << 6  # a model is loaded but no trial is running (τ̂ = 0)
FLAG_NO_FRAMES = 1 << 7  # a trial is running but its variation has no task frames (τ̂ = 0)
FLAG_BAD_INPUT = 1 << 8  # the tick's q or q̇ was not finite (τ̂ = 0 for this tick only)
FLAG_STREAM_MISSING = 1 << 9  # the tick was emitted with a stream missing (τ̂ computed as usual)
FLAG_RATE_LIMITED = 1 << 10  # at least one joint's τ̂ was held to the configured rate limit (a ramp, not a step)

FLAG_NAMES: dict[int, str] = {
    FLAG_CLAMPED: "clamped",
    FLAG_DISABLED: "disabled",
    FLAG_NAN: "nan",
    FLAG_OVERRUN: "overrun",
    FLAG_NO_MODEL: "no_model",
    FLAG_ERROR: "error",
    FLAG_IDLE: "idle",
    FLAG_NO_FRAMES: "no_frames",
    FLAG_BAD_INPUT: "bad_input",
    FLAG_STREAM_MISSING: "stream_missing",
    FLAG_RATE_LIMITED: "rate_limited",
}
KNOWN_FLAGS = 0
for _bit in FLAG_NAMES:
    KNOWN_FLAGS |= _bit
# τ̂ is the learner's (possibly clamped) output only when none of these is set (else it is 0)
INVALID_FLAGS = (
    FLAG_DISABLED | FLAG_NAN | FLAG_OVERRUN | FLAG_NO_MODEL | FLAG_ERROR | FLAG_IDLE | FLAG_NO_FRAMES | FLAG_BAD_INPUT
)


def flag_names(flags: int) -> list[str]:
    """The names of the bits set in `flags`, lowest bit first (unknown bits as "bit<N>")."""
    names = []
    for bit in range(32):
        if flags & (1 << bit):
            names.append(FLAG_NAMES.get(1 << bit, f"bit{bit}"))
    return names


@dataclass(frozen=True)
class PredictionDatagram:
    """One decoded datagram. tau_hat: (10,) N·m; flags: FLAG_* bits."""

    sequence: int
    t_ns: int
    sent_ns: int
    tau_hat: np.ndarray
    flags: int
    version: int = VERSION

    @property
    def valid(self) -> bool:
        """True when tau_hat is the learner's output (possibly clamped), not a zeroed placeholder."""
        return not self.flags & INVALID_FLAGS

    @property
    def flag_names(self) -> list[str]:
        return flag_names(self.flags)


def encode_datagram(sequence: int, t_ns: int, sent_ns: int, tau_hat: Sequence[float] | np.ndarray, flags: int) -> bytes:
    """The 116-byte datagram; tau_hat (10,) N·m. Raises ProtocolError for values that do not fit."""
    values = np.asarray(tau_hat, dtype=np.float64).reshape(-1)
    if values.shape != (N_JOINTS,):
        raise ProtocolError(f"prediction datagram: tau_hat: expected {N_JOINTS} values, got {values.size}")
    try:
        return DATAGRAM.pack(MAGIC, VERSION, N_JOINTS, sequence, t_ns, sent_ns, *values.tolist(), flags)
    except struct.error as exc:
        raise ProtocolError(f"prediction datagram: a field does not fit its type ({exc})") from None


def decode_datagram(data: bytes) -> PredictionDatagram:
    """Decode one datagram (what a robot controller runs); raises ProtocolError naming the field."""
    if len(data) != DATAGRAM_SIZE:
        raise ProtocolError(f"prediction datagram: expected {DATAGRAM_SIZE} bytes, got {len(data)}")
    magic, version, n_joints, sequence, t_ns, sent_ns, *rest = DATAGRAM.unpack(data)
    if magic != MAGIC:
        raise ProtocolError(f"prediction datagram: magic: expected {MAGIC!r}, got {magic!r}")
    if version != VERSION:
        raise ProtocolError(f"prediction datagram: version: expected {VERSION}, got {version}")
    if n_joints != N_JOINTS:
        raise ProtocolError(f"prediction datagram: n_joints: expected {N_JOINTS}, got {n_joints}")
    flags = rest[-1]
    if flags & ~KNOWN_FLAGS:
        raise ProtocolError(f"prediction datagram: flags: unknown bits 0x{flags & ~KNOWN_FLAGS:08x}")
    return PredictionDatagram(
        sequence=sequence,
        t_ns=t_ns,
        sent_ns=sent_ns,
        tau_hat=np.array(rest[:-1], dtype=np.float64),
        flags=flags,
        version=version,
    )


class UdpPredictionSender:
    """Send each tick's datagram to (host, port); the socket never blocks the processing thread.

    A send that fails (no route, buffer full) is counted in `errors`, never raised:
    the robot controller's loss must not stop acquisition.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 9764) -> None:
        self.address = (host, int(port))
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0
        self.errors = 0
        self.last_error = ""

    def send(self, datagram: bytes) -> bool:
        try:
            self._sock.sendto(datagram, self.address)
        except OSError as exc:
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self._sock.close()

    def counters(self) -> dict[str, Any]:
        return {"address": f"{self.address[0]}:{self.address[1]}", "sent": self.sent, "errors": self.errors}


def lsl_available() -> bool:
    """True when pylsl (the optional extra ``lsl``) can be imported with its liblsl."""
    try:
        import pylsl  # noqa: F401
    except Exception:  # ImportError, or RuntimeError when liblsl is missing
        return False
    return True


class LslOutlets:
    """Lab Streaming Layer outlets for LabRecorder: interaction, each learner's τ̂, and the session's events.

    ``rhhi.interaction`` (30 channels: q rad, q̇ rad/s, τ N·m per joint, labelled in the stream's XML
    description), ``rhhi.prediction.<learner>`` (τ̂ N·m per joint and the flags) and ``rhhi.events``
    (an irregular string marker stream: one JSON object {"kind", ...fields} per event). Each sample is
    stamped with its own time — the grid time of its tick, the host time of its event — on LSL's clock
    (`pylsl.local_clock`, the host's monotonic clock), so LabRecorder aligns it with EMG/EEG and it
    matches the session file's log time. Raises PredictionError when pylsl is missing.
    """

    def __init__(self, source_id: str = "rhhi", rate_hz: float = 100.0) -> None:
        from daq.errors import PredictionError

        try:
            import pylsl
        except Exception as exc:
            raise PredictionError(
                f"LSL output: pylsl is not available ({exc}); install the extra: pip install 'rhhi[lsl]'"
            ) from None
        self._pylsl = pylsl
        self.source_id = source_id
        self.rate_hz = rate_hz
        joints = _joint_names()
        info = pylsl.StreamInfo(
            "rhhi.interaction", "Kinematics", 3 * N_JOINTS, rate_hz, "double64", f"{source_id}.interaction"
        )
        channels = info.desc().append_child("channels")
        for kind, unit in (("q", "rad"), ("qdot", "rad/s"), ("tau", "N.m")):
            for name in joints:
                ch = channels.append_child("channel")
                ch.append_child_value("label", f"{kind}.{name}")
                ch.append_child_value("unit", unit)
                ch.append_child_value("type", {"q": "Angle", "qdot": "AngularVelocity", "tau": "Torque"}[kind])
        self.interaction = pylsl.StreamOutlet(info)
        events = pylsl.StreamInfo("rhhi.events", "Markers", 1, pylsl.IRREGULAR_RATE, "string", f"{source_id}.events")
        events.desc().append_child_value("format", "one JSON object per marker: {kind, ...its fields}")
        self.events = pylsl.StreamOutlet(events)
        self.predictions: dict[str, Any] = {}
        self.pushed = 0

    def lsl_time(self, t_ns: int) -> float:
        """A daq clock time (ns) on LSL's clock.

        On the host's clock it is the same time: liblsl's `local_clock` is the monotonic clock
        (std::chrono::steady_clock) that daq stamps with. Under a simulated clock, its age now is
        subtracted from `pylsl.local_clock()`.
        """
        from daq import clock

        if clock.is_host_clock():
            return t_ns * 1e-9
        return float(self._pylsl.local_clock() - (clock.monotonic_ns() - t_ns) * 1e-9)

    def _prediction_outlet(self, learner: str) -> Any:
        outlet = self.predictions.get(learner)
        if outlet is None:
            pylsl = self._pylsl
            info = pylsl.StreamInfo(
                f"rhhi.prediction.{learner}",
                "Torque",
                N_JOINTS + 1,
                self.rate_hz,
                "double64",
                f"{self.source_id}.prediction.{learner}",
            )
            channels = info.desc().append_child("channels")
            for name in _joint_names():
                ch = channels.append_child("channel")
                ch.append_child_value("label", f"tau_hat.{name}")
                ch.append_child_value("unit", "N.m")
            ch = channels.append_child("channel")
            ch.append_child_value("label", "flags")
            ch.append_child_value("unit", "bits (docs/prediction.md)")
            outlet = pylsl.StreamOutlet(info)
            self.predictions[learner] = outlet
        return outlet

    def push_interaction(self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray, t_ns: int | None = None) -> None:
        stamp = 0.0 if t_ns is None else self.lsl_time(t_ns)  # 0.0: pylsl stamps it now
        self.interaction.push_sample(np.concatenate([q, qdot, tau]).tolist(), stamp)
        self.pushed += 1

    def push_prediction(self, learner: str, tau_hat: np.ndarray, flags: int, t_ns: int | None = None) -> None:
        stamp = 0.0 if t_ns is None else self.lsl_time(t_ns)
        self._prediction_outlet(learner).push_sample([*np.asarray(tau_hat, dtype=float).tolist(), float(flags)], stamp)
        self.pushed += 1

    def push_event(self, kind: str, host_ns: int, fields: Mapping[str, Any]) -> None:
        marker = json.dumps({"kind": kind, **fields}, default=str, separators=(",", ":"))
        self.events.push_sample([marker], self.lsl_time(host_ns))
        self.pushed += 1

    def close(self) -> None:
        self.interaction = None
        self.events = None
        self.predictions.clear()


def _joint_names() -> tuple[str, ...]:
    from daq.body import JOINT_NAMES

    return tuple(JOINT_NAMES)


__all__ = [
    "DATAGRAM_SIZE",
    "FLAG_BAD_INPUT",
    "FLAG_CLAMPED",
    "FLAG_DISABLED",
    "FLAG_ERROR",
    "FLAG_IDLE",
    "FLAG_NAMES",
    "FLAG_NAN",
    "FLAG_NO_FRAMES",
    "FLAG_NO_MODEL",
    "FLAG_OVERRUN",
    "FLAG_RATE_LIMITED",
    "FLAG_STREAM_MISSING",
    "INVALID_FLAGS",
    "LslOutlets",
    "MAGIC",
    "PredictionDatagram",
    "UdpPredictionSender",
    "VERSION",
    "decode_datagram",
    "encode_datagram",
    "flag_names",
    "lsl_available",
]
