"""Xsens MVN network-streaming receiver: reassembles each sample's UDP datagrams and emits `PoseSample`s.

The datagrams are parsed by the pure codec in daq.devices.mvn_codec.
"""

from __future__ import annotations

import socket
import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from daq import clock
from daq.devices.base import Device
from daq.devices.mvn_codec import DEFAULT_PORT, TYPE_JOINT_ANGLES, TYPE_POSE_QUATERNION, MvnDatagram, parse_datagram
from daq.errors import DeviceError, MvnFormatError
from daq.samples import PoseSample

COUNTER_MODULUS = 1 << 32  # the sample counter is a uint32
REORDER_WINDOW = 64  # samples: a counter at most this far behind the newest is a late datagram, not a restart
MAX_FORWARD_JUMP = 1 << 20  # samples (over an hour at 240 Hz): further ahead is another stream, not a loss


class MvnReceiver(Device):
    """UDP receiver of MVN streaming: reassembles each sample's datagrams and emits `PoseSample`s.

    Keeps the newest complete sample per message type (`latest(type)`). Counts: lost_samples (gaps in
    completed sample counters), dropped late (up to REORDER_WINDOW samples older than the newest
    complete sample), malformed, other_character, other_source, duplicate, other_type (message types not
    asked for), incomplete (datagrams of samples overtaken before they completed), restarts.

    A counter further back than the reordering window (MVN restarted, counter back to 0) or implausibly
    far ahead (a stray datagram) starts a new stream: the old one is forgotten and samples are accepted
    again, with an ``on_notice("restart", ...)``. The first sender is the stream: datagrams from another
    address are refused (other_source) unless the first has been silent for the stale timeout (then
    ``on_notice("source", ...)``). Datagrams arriving while every one is refused for `reject_warn_s`
    give ``on_notice("rejecting", ...)`` once, and ``on_notice("accepting", ...)`` when one is accepted.
    `on_notice(kind, fields)` runs on the receiver's thread, before the sample that follows it.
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
        on_notice: Callable[[str, dict[str, Any]], None] | None = None,
        reject_warn_s: float = 1.0,
    ) -> None:
        super().__init__(name, sink, stale_timeout_s)
        self.host = host
        self.port = port
        self.character_id = character_id
        self.message_types = tuple(message_types)
        self.max_pending_samples = max_pending_samples
        self.lost_samples = 0
        self.datagrams = 0
        self.restarts = 0
        self.on_notice = on_notice
        self.reject_warn_ns = int(reject_warn_s * 1e9)
        self._source: Any = None  # the sender's address, once one sent a datagram of ours
        self._source_ns = 0
        self._rejecting_since_ns: int | None = None  # first refusal since the last accepted sample
        self._rejecting_reported = False
        self._rejected_by: Counter[str] = Counter()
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
    def feed(self, data: bytes, host_ns: int, source: Any = None) -> PoseSample | None:
        """One datagram in (from `source`, the sender's address); the PoseSample it completes, if any.

        The completed sample also goes to the sink. Never raises for anything in the datagram.
        """
        self.datagrams += 1
        sample = self._reassemble(data, host_ns, source)
        if sample is None:
            self._watch_rejections(host_ns)
        return sample

    def _reassemble(self, data: bytes, host_ns: int, source: Any) -> PoseSample | None:
        try:
            d = parse_datagram(data)
        except MvnFormatError as exc:
            self._refuse("malformed", host_ns)
            self.note_error(str(exc))
            return None
        if d.message_type not in self._partial:
            self.drop("other_type")  # not asked for: not a refusal of the stream
            return None
        if self.character_id is not None and d.character_id != self.character_id:
            self._refuse("other_character", host_ns)
            return None
        if not self._from_our_source(source, host_ns):
            self._refuse("other_source", host_ns)
            return None
        mtype = d.message_type
        newest = self._newest.get(mtype)
        if newest is not None:
            ahead = (d.sample_counter - newest) % COUNTER_MODULUS
            behind = (newest - d.sample_counter) % COUNTER_MODULUS
            if behind <= REORDER_WINDOW:  # the newest itself, or a reordered/late datagram
                self._refuse("late", host_ns)
                return None
            if ahead > MAX_FORWARD_JUMP:  # back by more than the window, or far ahead: another stream
                self._new_stream(mtype, newest, d.sample_counter, host_ns)
                newest = None
        pending = self._partial[mtype]
        parts = pending.setdefault(d.sample_counter, {})
        if d.datagram_index in parts:
            self._refuse("duplicate", host_ns)
            return None
        parts[d.datagram_index] = d
        last = next((p.datagram_index for p in parts.values() if p.is_last), None)
        if last is None or len(parts) != last + 1 or any(i not in parts for i in range(last + 1)):
            if len(pending) > self.max_pending_samples:  # the oldest waits no longer (may be this one)
                ref = min(pending) if newest is None else newest + 1
                oldest = min(pending, key=lambda sc: (sc - ref) % COUNTER_MODULUS)
                self.drop("incomplete", len(pending.pop(oldest)))
            return None
        del pending[d.sample_counter]
        for sc in [sc for sc in pending if 0 < (d.sample_counter - sc) % COUNTER_MODULUS <= MAX_FORWARD_JUMP]:
            self.drop("incomplete", len(pending.pop(sc)))  # older samples overtaken by this one
        if newest is not None:
            self.lost_samples += (d.sample_counter - newest) % COUNTER_MODULUS - 1
        self._newest[mtype] = d.sample_counter
        segments: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        joints: dict[tuple[int, int], np.ndarray] = {}
        for i in range(last + 1):
            segments.update(parts[i].segments)
            joints.update(parts[i].joints)
        sample = PoseSample(host_ns, d.sample_counter, parts[0].time_code_ms, segments, joints)
        with self._latest_lock:
            self._latest[mtype] = sample
        since = self._rejecting_since_ns
        if self._rejecting_reported and since is not None:
            self._notice("accepting", {"after_s": (host_ns - since) / 1e9})
        self._rejecting_since_ns = None
        self._rejecting_reported = False
        self._rejected_by = Counter()
        self._emit(sample, host_ns)
        return sample

    def _refuse(self, reason: str, host_ns: int) -> None:
        """A datagram of the stream refused: counted, and watched (all refused for long is a warning)."""
        self.drop(reason)
        self._rejected_by[reason] += 1
        if self._rejecting_since_ns is None:
            self._rejecting_since_ns = host_ns

    def _watch_rejections(self, host_ns: int) -> None:
        since = self._rejecting_since_ns
        if since is None or self._rejecting_reported or host_ns - since < self.reject_warn_ns:
            return
        self._rejecting_reported = True
        reasons = ", ".join(f"{k} {n}" for k, n in sorted(self._rejected_by.items()))
        self._notice(
            "rejecting",
            {"seconds": round((host_ns - since) / 1e9, 3), "refused": dict(self._rejected_by), "text": reasons},
        )

    def _from_our_source(self, source: Any, host_ns: int) -> bool:
        """The first sender is the stream; another is refused, unless ours fell silent (then it takes over)."""
        if source is None:
            return True
        if self._source is None or source == self._source:
            self._source, self._source_ns = source, host_ns
            return True
        if host_ns - self._source_ns > self.watch.timeout_ns:
            self._notice("source", {"from": list(self._source), "to": list(source)})
            self._source, self._source_ns = source, host_ns
            for mtype, newest in list(self._newest.items()):
                self._new_stream(mtype, newest, None, host_ns, notice=False)
            return True
        return False

    def _new_stream(self, mtype: str, old: int, new: int | None, host_ns: int, notice: bool = True) -> None:
        """MVN restarted (counter back to 0), or another stream: forget the old one and accept this one."""
        self.restarts += 1
        self._newest.pop(mtype, None)
        pending = self._partial[mtype]
        for sc in list(pending):
            self.drop("incomplete", len(pending.pop(sc)))
        if notice:
            self._notice("restart", {"message_type": mtype, "from_counter": old, "to_counter": new})

    def _notice(self, kind: str, fields: dict[str, Any]) -> None:
        if self.on_notice is not None:
            self.on_notice(kind, fields)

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
        # The kernel's default receive buffer (~0.45 s of MVN at 100 Hz) on purpose: a deeper one (1-4 MB was
        # tried) turns a receiver that cannot keep up into one that runs a steady ~2 s behind, so q was missing
        # on every tick of a loaded host's session instead of on the ticks of the datagrams lost.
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
                data, source = sock.recvfrom(65535)
            except TimeoutError:
                self.watch.check(clock.monotonic_ns())
                continue
            except OSError as exc:
                self.note_error(f"MVN receiver: {exc}")
                self._stop_event.wait(0.05)
                continue
            now = clock.monotonic_ns()
            try:
                self.feed(data, now, source)
            except Exception as exc:  # noqa: BLE001 - a sink error must not stop acquisition
                self.drop("handler_error")
                self.note_error(f"MVN sample handling: {type(exc).__name__}: {exc}")
            self.watch.check(now)

    def counters(self) -> dict[str, Any]:
        out = super().counters()
        out.update(
            lost_samples=self.lost_samples,
            datagrams=self.datagrams,
            restarts=self.restarts,
            address=list(self.address),
            source=None if self._source is None else list(self._source),
        )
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
