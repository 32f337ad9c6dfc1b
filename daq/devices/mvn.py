"""Xsens MVN network streaming: the datagram codec (pure) and a UDP receiver reassembling samples."""

from __future__ import annotations

import socket
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq import clock
from daq.devices.base import Device
from daq.errors import DeviceError, MvnFormatError
from daq.samples import PoseSample

DEFAULT_PORT = 9763
HEADER = struct.Struct(">6sIBBIBBBBHH")
HEADER_SIZE = HEADER.size  # 24
SEGMENT_ITEM = struct.Struct(">i7f")  # ID, position (3) m, quaternion w x y z
JOINT_ITEM = struct.Struct(">II3f")  # parent point, child point, angles (3) deg
TYPE_POSE_QUATERNION = "02"
TYPE_JOINT_ANGLES = "20"


@dataclass(slots=True)  # not frozen: frozen __init__ costs µs per message
class MvnDatagram:
    """One parsed datagram.

    Type 02: segment_ids (N,), positions (N, 3) m, quaternions (N, 4) w-x-y-z; `segments` gives them as
    {ID: (position (3,), quaternion (4,))}. Type 20: joint_points (N, 2) parent/child point IDs,
    angles_deg (N, 3); `joints` gives {(parent, child): angles (3,) deg}. Other types keep `payload`.
    """

    message_type: str
    sample_counter: int
    datagram_index: int
    is_last: bool
    item_count: int
    time_code_ms: int
    character_id: int
    n_segments: int
    n_props: int
    n_fingers: int
    payload_size: int
    segment_ids: tuple[int, ...] = ()
    positions: np.ndarray | None = None
    quaternions: np.ndarray | None = None
    joint_points: tuple[tuple[int, int], ...] = ()
    angles_deg: np.ndarray | None = None
    payload: bytes = b""

    @property
    def segments(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        if self.positions is None:
            return {}
        return dict(zip(self.segment_ids, zip(list(self.positions), list(self.quaternions), strict=True), strict=True))

    @property
    def joints(self) -> dict[tuple[int, int], np.ndarray]:
        if self.angles_deg is None:
            return {}
        return dict(zip(self.joint_points, list(self.angles_deg), strict=True))


def parse_datagram(data: bytes) -> MvnDatagram:
    """Bytes of one UDP datagram -> MvnDatagram. Raises MvnFormatError for anything malformed."""
    n = len(data)
    if n < HEADER_SIZE:
        raise MvnFormatError(f"MVN datagram: {n} bytes, expected at least the {HEADER_SIZE}-byte header")
    magic, counter, dgram, items, tc, char, nseg, nprop, nfing, _res, size = HEADER.unpack_from(data)
    if magic[:4] != b"MXTP":
        raise MvnFormatError(f"MVN datagram: starts with {magic[:4]!r}, expected b'MXTP'")
    try:
        mtype = magic[4:].decode("ascii")
    except UnicodeDecodeError:
        raise MvnFormatError(f"MVN datagram: message type {magic[4:]!r} is not ASCII") from None
    if HEADER_SIZE + size > n:
        raise MvnFormatError(
            f"MVN datagram type {mtype} sample {counter}: payload size {size} but only {n - HEADER_SIZE} bytes follow"
        )
    payload = bytes(data[HEADER_SIZE : HEADER_SIZE + size])
    ids: tuple[int, ...] = ()
    pos = quat = angles = None
    points: tuple[tuple[int, int], ...] = ()
    if mtype == TYPE_POSE_QUATERNION:
        if size % SEGMENT_ITEM.size:
            raise MvnFormatError(f"MVN datagram type 02: payload {size} bytes is not a multiple of 32 (segment items)")
        values = np.frombuffer(payload, dtype=">f4").reshape(-1, 8).astype(np.float64)
        ids = tuple(np.frombuffer(payload, dtype=">i4")[::8].tolist())
        pos, quat = values[:, 1:4], values[:, 4:8]
    elif mtype == TYPE_JOINT_ANGLES:
        if size % JOINT_ITEM.size:
            raise MvnFormatError(f"MVN datagram type 20: payload {size} bytes is not a multiple of 20 (joint items)")
        words = np.frombuffer(payload, dtype=">u4").reshape(-1, 5)
        pts = words[:, :2].tolist()
        points = tuple((a, b) for a, b in pts)
        angles = words[:, 2:].copy().view(">f4").astype(np.float64)
    return MvnDatagram(
        mtype, counter, dgram & 0x7F, bool(dgram & 0x80), items, tc, char, nseg, nprop, nfing, size,
        ids, pos, quat, points, angles,
        payload if mtype not in (TYPE_POSE_QUATERNION, TYPE_JOINT_ANGLES) else b"",
    )  # fmt: skip


def build_header(
    message_type: str,
    sample_counter: int,
    datagram_index: int,
    is_last: bool,
    item_count: int,
    time_code_ms: int,
    character_id: int,
    payload_size: int,
    n_segments: int = 23,
    n_props: int = 0,
    n_fingers: int = 0,
) -> bytes:
    """The 24-byte header (for tests and tools; the simulator has its own encoder)."""
    return HEADER.pack(
        b"MXTP" + message_type.encode("ascii"), sample_counter, (datagram_index & 0x7F) | (0x80 if is_last else 0),
        item_count, time_code_ms, character_id, n_segments, n_props, n_fingers, 0, payload_size,
    )  # fmt: skip


class MvnReceiver(Device):
    """UDP receiver of MVN streaming: reassembles each sample's datagrams and emits `PoseSample`s.

    Keeps the newest complete sample per message type (`latest(type)`). Counts: lost_samples (gaps in
    completed sample counters), dropped late (older than the newest complete sample), malformed,
    other_character, duplicate, other_type (message types not asked for), incomplete (datagrams of
    samples overtaken before they completed).
    """

    kind = "mvn"

    def __init__(
        self,
        sink: Callable[[PoseSample], None] | None = None,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        character_id: int | None = 0,
        message_types: tuple[str, ...] = (TYPE_POSE_QUATERNION, TYPE_JOINT_ANGLES),
        stale_timeout_s: float = 0.5,
        name: str = "mvn",
        max_pending_samples: int = 4,
    ) -> None:
        super().__init__(name, sink, stale_timeout_s)
        self.host = host
        self.port = port
        self.character_id = character_id
        self.message_types = tuple(message_types)
        self.max_pending_samples = max_pending_samples
        self.lost_samples = 0
        self.datagrams = 0
        self._latest: dict[str, PoseSample] = {}
        self._newest: dict[str, int] = {}
        self._partial: dict[str, dict[int, dict[int, MvnDatagram]]] = {t: {} for t in self.message_types}
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._latest_lock = threading.Lock()

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port); with port 0 the port the OS chose."""
        if self._sock is None:
            return (self.host, self.port)
        return self._sock.getsockname()[:2]

    def latest(self, message_type: str = TYPE_POSE_QUATERNION) -> PoseSample | None:
        with self._latest_lock:
            return self._latest.get(message_type)

    # -- reassembly (no I/O; also fed directly in tests) ----------------------------------------
    def feed(self, data: bytes, host_ns: int) -> PoseSample | None:
        """One datagram in; the PoseSample it completes (also sent to the sink), if any."""
        self.datagrams += 1
        try:
            d = parse_datagram(data)
        except MvnFormatError as exc:
            self.drop("malformed")
            self.note_error(str(exc))
            return None
        if d.message_type not in self._partial:
            self.drop("other_type")
            return None
        if self.character_id is not None and d.character_id != self.character_id:
            self.drop("other_character")
            return None
        newest = self._newest.get(d.message_type)
        if newest is not None and d.sample_counter <= newest:
            self.drop("late")
            return None
        pending = self._partial[d.message_type]
        parts = pending.setdefault(d.sample_counter, {})
        if d.datagram_index in parts:
            self.drop("duplicate")
            return None
        parts[d.datagram_index] = d
        if len(pending) > self.max_pending_samples:
            oldest = min(pending)
            self.drop("incomplete", len(pending.pop(oldest)))
        last = next((p.datagram_index for p in parts.values() if p.is_last), None)
        if last is None or len(parts) != last + 1 or any(i not in parts for i in range(last + 1)):
            return None
        del pending[d.sample_counter]
        for sc in [sc for sc in pending if sc < d.sample_counter]:
            self.drop("incomplete", len(pending.pop(sc)))
        if newest is not None:
            self.lost_samples += max(0, d.sample_counter - newest - 1)
        self._newest[d.message_type] = d.sample_counter
        segments: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        joints: dict[tuple[int, int], np.ndarray] = {}
        for i in range(last + 1):
            segments.update(parts[i].segments)
            joints.update(parts[i].joints)
        sample = PoseSample(host_ns, d.sample_counter, parts[0].time_code_ms, segments, joints)
        with self._latest_lock:
            self._latest[d.message_type] = sample
        self._emit(sample, host_ns)
        return sample

    # -- I/O -----------------------------------------------------------------------------------------
    def _start(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            self._running = False
            raise DeviceError(f"MVN receiver: cannot bind UDP {self.host}:{self.port}: {exc}") from exc
        sock.settimeout(0.05)
        self._sock = sock
        self._stop_event.clear()
        self._thread = threading.Thread(target=self._run, name=f"mvn-{self.name}", daemon=True)
        self._thread.start()

    def _stop(self) -> None:
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _run(self) -> None:
        sock = self._sock
        while not self._stop_event.is_set():
            try:
                data = sock.recv(65535)
            except TimeoutError:
                self.watch.check(clock.monotonic_ns())
                continue
            except OSError as exc:
                self.note_error(f"MVN receiver: {exc}")
                self._stop_event.wait(0.05)
                continue
            now = clock.monotonic_ns()
            try:
                self.feed(data, now)
            except Exception as exc:  # noqa: BLE001 - a sink error must not stop acquisition
                self.drop("handler_error")
                self.note_error(f"MVN sample handling: {type(exc).__name__}: {exc}")
            self.watch.check(now)

    def counters(self) -> dict[str, Any]:
        out = super().counters()
        out.update(lost_samples=self.lost_samples, datagrams=self.datagrams, address=list(self.address))
        return out
