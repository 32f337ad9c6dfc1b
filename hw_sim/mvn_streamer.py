"""Simulated Xsens MVN: streams segment poses (type 02) and joint angles (type 20) as MXTP datagrams over UDP.

Its datagrams come from its own encoder below, written from the protocol document, never from daq's codec:
a decoder bug cannot hide behind the same bug in an encoder.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from hw_sim.clock import SimClock
from hw_sim.errors import SimError
from hw_sim.faults import MvnFaults
from hw_sim.threads import GuardedThreadMixin

MAX_LAG_REAL_S = 0.25
"""A starved simulator thread catches up with a burst up to this real delay, then skips."""

MVN_SEGMENT_COUNT = 23
MVN_RATES_HZ = (60, 100, 240)
MVN_DEFAULT_PORT = 9763

MVN_STANDARD_JOINTS: tuple[tuple[str, int, int], ...] = (
    ("jL5S1", 0x0102, 0x0201),
    ("jL4L3", 0x0202, 0x0301),
    ("jL1T12", 0x0302, 0x0401),
    ("jT9T8", 0x0402, 0x0501),
    ("jT1C7", 0x0502, 0x0601),
    ("jC1Head", 0x0602, 0x0701),
    ("jRightT4Shoulder", 0x0503, 0x0801),
    ("jRightShoulder", 0x0802, 0x0901),
    ("jRightElbow", 0x0902, 0x0A01),
    ("jRightWrist", 0x0A02, 0x0B01),
    ("jLeftT4Shoulder", 0x0504, 0x0C01),
    ("jLeftShoulder", 0x0C02, 0x0D01),
    ("jLeftElbow", 0x0D02, 0x0E01),
    ("jLeftWrist", 0x0E02, 0x0F01),
    ("jRightHip", 0x0103, 0x1001),
    ("jRightKnee", 0x1002, 0x1101),
    ("jRightAnkle", 0x1102, 0x1201),
    ("jRightBallFoot", 0x1202, 0x1301),
    ("jLeftHip", 0x0104, 0x1401),
    ("jLeftKnee", 0x1402, 0x1501),
    ("jLeftAnkle", 0x1502, 0x1601),
    ("jLeftBallFoot", 0x1602, 0x1701),
)
"""MVN's 22 joints in stream order: (name, parent point ID, child point ID)."""

MVN_ERGONOMIC_JOINTS: tuple[tuple[str, int, int], ...] = (
    ("T8_Head", 0x0500, 0x0700),
    ("T8_LeftUpperArm", 0x0500, 0x0D00),
    ("T8_RightUpperArm", 0x0500, 0x0900),
    ("Pelvis_T8", 0x0100, 0x0500),
    ("Vertical_Pelvis", 0x0000, 0x0100),
    ("Vertical_T8", 0x0000, 0x0500),
)
"""Ergonomic joints real streams append (point 0 = segment origin, segment 0 = the vertical)."""

PoseSource = Callable[
    [float],
    tuple[Mapping[int, np.ndarray], Mapping[int, np.ndarray], Mapping[tuple[int, int], np.ndarray]],
]


def mxtp_header(
    message_type: str,
    sample_counter: int,
    datagram_index: int,
    last: bool,
    n_items: int,
    time_code_ms: int,
    payload_size: int,
    character_id: int = 0,
    n_segments: int = MVN_SEGMENT_COUNT,
    n_props: int = 0,
    n_fingers: int = 0,
) -> bytes:
    """The 24-byte MXTP header."""
    return struct.pack(
        ">6sIBBIBBBBHH",
        b"MXTP" + message_type.encode("ascii"),
        sample_counter & 0xFFFFFFFF,
        (datagram_index & 0x7F) | (0x80 if last else 0),
        n_items & 0xFF,
        time_code_ms & 0xFFFFFFFF,
        character_id & 0xFF,
        n_segments,
        n_props,
        n_fingers,
        0,
        payload_size,
    )


def zxy_euler_deg(q: np.ndarray) -> np.ndarray:
    """(4,) or (N, 4) w-x-y-z -> (3,) or (N, 3) degrees [Z, X, Y] of R = Rz(a) Rx(b) Ry(c)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r01 = 2 * (x * y - w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r21 = 2 * (y * z + w * x)
    r20 = 2 * (x * z - w * y)
    r22 = 1 - 2 * (x * x + y * y)
    a = np.arctan2(-r01, r11)
    b = np.arcsin(np.minimum(np.maximum(r21, -1.0), 1.0))
    c = np.arctan2(-r20, r22)
    return np.degrees(np.stack([a, b, c], axis=-1))


def _relative_zxy_deg(qp: Sequence[float], qc: Sequence[float]) -> tuple[float, float, float]:
    """ZXY degrees of conj(qp) * qc, in plain floats: a few of these per sample, where numpy's
    per-call cost would dominate."""
    pw, px, py, pz = qp[0], -qp[1], -qp[2], -qp[3]
    cw, cx, cy, cz = qc
    w = pw * cw - px * cx - py * cy - pz * cz
    x = pw * cx + px * cw + py * cz - pz * cy
    y = pw * cy - px * cz + py * cw + pz * cx
    z = pw * cz + px * cy - py * cx + pz * cw
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    a = math.atan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z))
    b = math.asin(min(1.0, max(-1.0, 2 * (y * z + w * x))))
    c = math.atan2(-2 * (x * z - w * y), 1 - 2 * (x * x + y * y))
    return math.degrees(a), math.degrees(b), math.degrees(c)


def _conj(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


_SEGMENT_DTYPE = np.dtype([("id", ">i4"), ("pos", ">f4", (3,)), ("q", ">f4", (4,))])
_JOINT_DTYPE = np.dtype([("parent", ">u4"), ("child", ">u4"), ("angles", ">f4", (3,))])
_STANDARD_PAIRS = tuple((p, c) for _n, p, c in MVN_STANDARD_JOINTS)
_STANDARD_INDEX = {pc: i for i, pc in enumerate(_STANDARD_PAIRS)}


class MvnStreamer(GuardedThreadMixin):
    """Sends MVN network-streaming datagrams (`02` segment poses, `20` joint angles) over UDP.

    pose_source(t_sim) -> (segment quaternions {segment ID: (4,) w-x-y-z},
      segment positions {segment ID: (3,) m}, joint angles {(parent point, child point): (3,) deg}).
      Segments it leaves out are sent at the origin with identity orientation; standard joints
      it leaves out are sent as zero. Ergonomic joints are added from the segment orientations.
    """

    def __init__(
        self,
        pose_source: PoseSource,
        host: str = "127.0.0.1",
        port: int = MVN_DEFAULT_PORT,
        rate_hz: int = 100,
        clock: SimClock | None = None,
        faults: MvnFaults | None = None,
        character_id: int = 0,
        message_types: Sequence[str] = ("02", "20"),
        joint_angle_errors: Mapping[tuple[int, int], tuple[Sequence[float], Sequence[float]]] | None = None,
    ) -> None:
        """joint_angle_errors: {(parent, child): (signs (3,), offsets (3,) deg)} applied to that joint's
        type-20 angles (x, y, z) only, as an MVN export of another sign convention or zero would: the
        segment poses stay right, so a daemon's cross-check (daq.mvn_check) must find the difference."""
        if rate_hz not in MVN_RATES_HZ:
            raise SimError(f"MvnStreamer: rate_hz: expected one of {MVN_RATES_HZ}, got {rate_hz!r}")
        for mt in message_types:
            if mt not in ("02", "20"):
                raise SimError(f"MvnStreamer: message_types: expected '02' or '20', got {mt!r}")
        self.pose_source = pose_source
        self.address = (host, int(port))
        self.rate_hz = int(rate_hz)
        self.clock = clock if clock is not None else SimClock()
        self.faults = faults if faults is not None else MvnFaults()
        self.character_id = int(character_id)
        self.message_types = tuple(message_types)
        self.joint_angle_errors = {
            tuple(pc): (np.asarray(sg, float).reshape(3), np.asarray(off, float).reshape(3))
            for pc, (sg, off) in (joint_angle_errors or {}).items()
        }
        self._rng = self.faults.rng()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._held: bytes | None = None
        self._joint_templates: dict[tuple, tuple[np.ndarray, dict]] = {}
        self.start_time: float | None = None
        """Simulated time (s) of the first sample; time codes count from it."""
        self.samples_sent = 0
        self.samples_skipped = 0  # given up by a starved streamer (a host that did not let it run)
        self.datagrams_sent = 0
        self.datagrams_dropped = 0
        self.datagrams_truncated = 0
        self.datagrams_late = 0
        self.send_errors = 0

    def datagrams(self, t: float, sample_counter: int, time_code_ms: int) -> list[bytes]:
        """The datagrams of one sample at simulated time t (before faults)."""
        quats, positions, joints = self.pose_source(t)
        out: list[bytes] = []
        for mt in self.message_types:
            items = self._segment_items(quats, positions) if mt == "02" else self._joint_items(quats, joints)
            parts = min(self.faults.split_into, len(items))
            bounds = [round(i * len(items) / parts) for i in range(parts + 1)]
            last = parts - 1
            for index in range(last + 1):
                chunk = items[bounds[index] : bounds[index + 1]]
                payload = chunk.tobytes()
                header = mxtp_header(
                    mt,
                    sample_counter,
                    index,
                    index == last,
                    len(chunk),
                    time_code_ms,
                    len(payload),
                    self.character_id,
                )
                out.append(header + payload)
        return out

    def _segment_items(self, quats: Mapping[int, np.ndarray], positions: Mapping[int, np.ndarray]) -> np.ndarray:
        items = np.zeros(MVN_SEGMENT_COUNT, dtype=_SEGMENT_DTYPE)
        items["id"] = np.arange(1, MVN_SEGMENT_COUNT + 1)
        items["q"][:, 0] = 1.0
        for sid, q in quats.items():
            if 1 <= sid <= MVN_SEGMENT_COUNT:
                items["q"][sid - 1] = np.asarray(q, float).reshape(4)
        for sid, p in positions.items():
            if 1 <= sid <= MVN_SEGMENT_COUNT:
                items["pos"][sid - 1] = np.asarray(p, float).reshape(3)
        return items

    def _joint_items(self, quats: Mapping[int, np.ndarray], joints: Mapping[tuple[int, int], np.ndarray]) -> np.ndarray:
        extra = tuple(pc for pc in joints if pc not in _STANDARD_INDEX)
        cached = self._joint_templates.get(extra)
        if cached is None:
            pairs = list(_STANDARD_PAIRS) + list(extra) + [(p, c) for _n, p, c in MVN_ERGONOMIC_JOINTS]
            template = np.zeros(len(pairs), dtype=_JOINT_DTYPE)
            template["parent"] = [p for p, _ in pairs]
            template["child"] = [c for _, c in pairs]
            cached = (template, {pc: i for i, pc in enumerate(pairs)})
            self._joint_templates[extra] = cached
        template, index = cached
        angles = np.zeros((len(template), 3))
        for pc, value in joints.items():
            angles[index[pc]] = value
        for pc, (signs, offsets) in self.joint_angle_errors.items():
            if pc in index:
                angles[index[pc]] = angles[index[pc]] * signs + offsets
        identity = (1.0, 0.0, 0.0, 0.0)
        first = len(template) - len(MVN_ERGONOMIC_JOINTS)
        for k, (_name, parent, child) in enumerate(MVN_ERGONOMIC_JOINTS):
            qp = [float(v) for v in quats.get(parent >> 8, identity)] if parent else identity
            qc = [float(v) for v in quats.get(child >> 8, identity)]
            angles[first + k] = _relative_zxy_deg(qp, qc)
        items = template.copy()
        items["angles"] = angles
        return items

    def _emit(self, datagram: bytes) -> None:
        fault = self.faults.decide(self._rng, len(datagram))
        if fault.drop:
            self.datagrams_dropped += 1
            return
        if fault.truncate_to is not None:
            datagram = datagram[: fault.truncate_to]
            self.datagrams_truncated += 1
        if fault.late and self._held is None:
            self._held = datagram
            self.datagrams_late += 1
            return
        self._sendto(datagram)
        if self._held is not None:
            held, self._held = self._held, None
            self._sendto(held)

    def _sendto(self, datagram: bytes) -> None:
        try:
            self._sock.sendto(datagram, self.address)
            self.datagrams_sent += 1
        except OSError:
            self.send_errors += 1

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self.start_time = self.clock.now()
        self._start_thread("MvnStreamer")

    def stop(self) -> None:
        self._join_thread()

    def close(self) -> None:
        try:
            self.stop()
        finally:
            self._sock.close()

    def __enter__(self) -> MvnStreamer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        t0 = self.start_time if self.start_time is not None else self.clock.now()
        self.stream_t0 = t0  # sample k is the scenario at t0 + k / rate_hz (simulated seconds)
        k = 0
        max_lag = MAX_LAG_REAL_S * self.clock.speed
        while not self._stop.is_set():
            now = self.clock.now()
            if now - (t0 + k * period) > max_lag:
                # Samples the host starved are lost; their fault draws are used up all the
                # same, so the fault pattern stays a function of the sample counter.
                skipped = int((now - t0) / period) - k
                per_sample = len(self.message_types) * self.faults.split_into
                self._rng.random((skipped * per_sample, 4))
                k += skipped
                self.samples_skipped += skipped
            while t0 + k * period <= now:
                t = t0 + k * period
                for datagram in self.datagrams(t, k, int(round(k * period * 1000))):
                    self._emit(datagram)
                self.samples_sent += 1
                k += 1
            self.clock.sleep_until(t0 + k * period, self._stop)
