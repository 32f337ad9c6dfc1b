"""Xsens MVN network-streaming receiver: reassembles each sample's UDP datagrams and emits `PoseSample`s.

The datagrams are parsed by the pure codec in daq.devices.mvn_codec.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from daq import clock
from daq.devices.base import Device
from daq.devices.mvn_codec import DEFAULT_PORT, TYPE_JOINT_ANGLES, TYPE_POSE_QUATERNION, MvnDatagram, parse_datagram
from daq.errors import DeviceError, MvnFormatError
from daq.samples import PoseSample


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
        assert sock is not None  # _start binds it before starting this thread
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


class MvnSampleJoiner:
    """One MVN sample's segment and joint-angle messages joined into one PoseSample.

    MVN sends a sample's segment poses and its joint angles as separate message types, and the
    receiver hands each on alone; /xsens/mvn/pose is one message per sample (docs/recording.md),
    as the cohort writer writes it. A part whose partner does not come (another sample counter
    arrives first, or only one type is streamed) is handed on alone, one sample later.
    """

    def __init__(self) -> None:
        self._held: PoseSample | None = None  # one message type waiting for its sample's other

    def join(self, sample: PoseSample) -> list[PoseSample]:
        """The whole samples to hand on now (none, one or two)."""
        held, self._held = self._held, None
        if (
            held is not None
            and held.sample_counter == sample.sample_counter
            and (
                (held.segments and not held.joints and sample.joints and not sample.segments)
                or (held.joints and not held.segments and sample.segments and not sample.joints)
            )
        ):
            return [
                PoseSample(
                    host_ns=held.host_ns,
                    sample_counter=held.sample_counter,
                    time_code_ms=held.time_code_ms,
                    segments=held.segments or sample.segments,
                    joints=held.joints or sample.joints,
                )
            ]
        out = [] if held is None else [held]
        if sample.segments and sample.joints:
            out.append(sample)
        else:
            self._held = sample
        return out
