"""Simulated Robotous RFT80-6A01 force/torque sensors on a python-can bus (the device, not the physics)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
import numpy as np

from hw_sim.clock import SimClock
from hw_sim.errors import SimError
from hw_sim.faults import Rft80Faults, interval_index
from hw_sim.threads import GuardedThreadMixin

# Protocol constants, written from /work/shared/protocols/rft80-can.md (not imported from daq,
# so that a mistake on the daemon side cannot hide behind the same mistake here).
CMD_READ_MODEL = 0x01
CMD_READ_SERIAL = 0x02
CMD_READ_FIRMWARE = 0x03
CMD_SET_IDS = 0x04
CMD_READ_IDS = 0x05
CMD_SET_BAUD = 0x06
CMD_READ_BAUD = 0x07
CMD_SET_FILTER = 0x08
CMD_READ_FILTER = 0x09
CMD_READ_FT = 0x0A
CMD_START_FT = 0x0B
CMD_STOP_FT = 0x0C
CMD_SET_RATE = 0x0F
CMD_READ_RATE = 0x10
CMD_BIAS = 0x11
CMD_READ_OVERLOAD = 0x12

ERR_UNSUPPORTED = 1
ERR_OUT_OF_RANGE = 2
ERR_SET_FAILED = 3

FILTER_CUTOFFS_HZ: dict[int, float] = {
    1: 500.0,
    2: 300.0,
    3: 200.0,
    4: 150.0,
    5: 100.0,
    6: 50.0,
    7: 40.0,
    8: 30.0,
    9: 20.0,
    10: 10.0,
    11: 5.0,
    12: 3.0,
    13: 2.0,
    14: 1.0,
}
"""Filter parameter -> first-order low-pass cut-off (Hz); parameter 0 is off."""

OUTPUT_RATES_HZ: dict[int, float] = {
    0: 200.0,
    1: 10.0,
    2: 20.0,
    3: 50.0,
    4: 100.0,
    5: 200.0,
    6: 333.0,
    7: 500.0,
    8: 1000.0,
}
"""Output-rate parameter -> F/T frame-pair rate (Hz)."""

RATED_FORCE_N = 400.0
RATED_TORQUE_NM = 20.0
OVERLOAD_FRACTION = 1.2

LAB_IDS: tuple[tuple[int, int, int], ...] = ((0xF0, 0xF1, 0xF2), (0xF8, 0xF9, 0xFA), (0xE6, 0xE7, 0xE8))
"""A convenient (command, TX1, TX2) addressing of three sensors on one bus."""

WrenchSource = Callable[[float], "np.ndarray | Sequence[float]"]


# --- the encoder (pure functions) -------------------------------------------------------------


def quantise_wrench(wrench: np.ndarray, force_divider: float = 50.0, torque_divider: float = 1000.0) -> np.ndarray:
    """(6,) N / N·m -> (6,) int counts, rounded and saturated to int16."""
    w = np.asarray(wrench, dtype=float).reshape(6)
    scaled = np.concatenate([w[:3] * force_divider, w[3:] * torque_divider])
    scaled = np.nan_to_num(scaled, nan=0.0, posinf=32767.0, neginf=-32768.0)
    return np.clip(np.rint(scaled), -32768, 32767).astype(np.int64)


def overload_bits(
    wrench: np.ndarray, rated_force_n: float = RATED_FORCE_N, rated_torque_nm: float = RATED_TORQUE_NM
) -> int:
    """OVL byte of a (6,) load: bit5 Fx ... bit0 Tz set above 120 % of the rated load."""
    w = np.abs(np.asarray(wrench, dtype=float).reshape(6))
    limits = OVERLOAD_FRACTION * np.array([rated_force_n] * 3 + [rated_torque_nm] * 3)
    bits = 0
    for axis in range(6):
        if w[axis] > limits[axis]:
            bits |= 1 << (5 - axis)
    return bits


def ft_frames(cmd: int, raw: Sequence[int], overload: int) -> tuple[bytes, bytes]:
    """The TX1/TX2 data of one F/T sample: six big-endian int16 counts, Tx split over the frames."""
    body = b"".join(int(v).to_bytes(2, "big", signed=True) for v in raw)
    payload = bytes([cmd & 0xFF]) + body + bytes([overload & 0xFF, 0, 0])
    return payload[:8], payload[8:16]


def response_frames(cmd: int, data: bytes = b"") -> tuple[bytes, bytes]:
    """A two-frame response: D1 = cmd, D2..D16 = `data` (at most 15 bytes) zero-padded."""
    if len(data) > 15:
        raise SimError(f"RFT80 response 0x{cmd:02X}: expected at most 15 data bytes, got {len(data)}")
    payload = bytes([cmd & 0xFF]) + data + bytes(15 - len(data))
    return payload[:8], payload[8:16]


def ascii_field(name: str, text: str) -> bytes:
    """A 15-byte ASCII identity field (model, serial, firmware), space-padded."""
    try:
        raw = text.encode("ascii")
    except UnicodeEncodeError:
        raise SimError(f"SimulatedRft80: {name}: expected ASCII text, got {text!r}") from None
    if len(raw) > 15:
        raise SimError(f"SimulatedRft80: {name}: expected at most 15 characters, got {text!r}")
    return raw.ljust(15, b" ")


# --- the device -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rft80Ids:
    """The three CAN identifiers of a sensor."""

    command: int
    tx1: int
    tx2: int

    def valid(self) -> bool:
        values = (self.command, self.tx1, self.tx2)
        return all(1 <= v <= 255 for v in values) and len(set(values)) == 3


@dataclass
class Rft80Stats:
    """What a simulated sensor did (for tests and diagnostics)."""

    samples: int = 0
    clean_samples: int = 0  # samples whose two frames went out whole and in order (no fault drawn)
    frames_sent: int = 0
    frames_dropped: int = 0
    frames_swapped: int = 0
    frames_wrong_dlc: int = 0
    orphan_tx2: int = 0
    requests: int = 0
    ignored_while_streaming: int = 0
    ignored_while_silent: int = 0
    missed_ticks: int = 0
    power_cycles: int = 0


Frame = tuple[int, bytes]


class SimulatedRft80:
    """One RFT80-6A01 on a CAN bus.

    bus: the sensor's own python-can bus (e.g. `can.Bus(interface="virtual", channel=...)`), or
      None when the sensor is run by a `SimulatedRft80Bus` with others.
    wrench_source(t_sim) -> (6,) [Fx, Fy, Fz, Tx, Ty, Tz] N and N·m: the load on the sensor at
      simulated time t (the scenario's physics; zero load if None).
    Settings (IDs, filter, rate) survive `power_cycle()`; streaming and bias do not; IDs set
    with 0x04 take effect only at the next power cycle.
    """

    def __init__(
        self,
        bus: can.BusABC | None = None,
        command_id: int = 0x64,
        tx1_id: int = 0x01,
        tx2_id: int = 0x02,
        wrench_source: WrenchSource | None = None,
        clock: SimClock | None = None,
        faults: Rft80Faults | None = None,
        model_name: str = "RFT80-6A01",
        serial: str = "SIM00001",
        firmware: str = "v1.8.2",
        force_divider: float = 50.0,
        torque_divider: float = 1000.0,
        rated_force_n: float = RATED_FORCE_N,
        rated_torque_nm: float = RATED_TORQUE_NM,
    ) -> None:
        ids = Rft80Ids(int(command_id), int(tx1_id), int(tx2_id))
        if not ids.valid():
            raise SimError(f"SimulatedRft80: command_id/tx1_id/tx2_id: expected three distinct values 1-255, got {ids}")
        self.bus = bus
        self.clock = clock if clock is not None else SimClock()
        self.faults = faults if faults is not None else Rft80Faults()
        self.wrench_source = wrench_source
        self._model = ascii_field("model_name", model_name)
        self._serial = ascii_field("serial", serial)
        self._firmware = ascii_field("firmware", firmware)
        self.force_divider = float(force_divider)
        self.torque_divider = float(torque_divider)
        self.rated_force_n = float(rated_force_n)
        self.rated_torque_nm = float(rated_torque_nm)
        self._lock = threading.RLock()
        self._rng = self.faults.rng()
        self.stats = Rft80Stats()
        # Settings that survive a power cycle.
        self._ids = ids
        self._pending_ids = ids
        self._filter_type = 0
        self._filter_param = 0
        self._rate_param = 0
        self._overload_counts = [0] * 6
        self._runner: _BusRunner | None = None
        self._owner: SimulatedRft80Bus | None = None
        # Silences already over when the sensor is made do not reboot it.
        now = self.clock.now()
        self._silence_done = {i for i, (start, duration) in enumerate(self.faults.silences) if now >= start + duration}
        self._reset_volatile()

    # -- lifecycle --

    def _reset_volatile(self) -> None:
        self._streaming = False
        self._next_tick_t: float | None = None
        self._tick_period = 0.0
        self._bias = np.zeros(6)
        self._filtered: np.ndarray | None = None
        self._filter_t: float | None = None
        self._last_ovl = 0

    def start(self) -> None:
        """Power the sensor on and serve its bus in a background thread."""
        if self._owner is not None:
            raise SimError("SimulatedRft80.start: this sensor is run by a SimulatedRft80Bus; start that")
        if self.bus is None:
            raise SimError("SimulatedRft80.start: bus: expected a python-can bus, got None")
        if self._runner is None:
            self._runner = _BusRunner(self.bus, [self], self.clock)
            self._runner.start()

    def stop(self) -> None:
        """Stop serving the bus (the bus itself stays open: it belongs to the caller)."""
        if self._runner is not None:
            self._runner.stop()
            self._runner = None

    def __enter__(self) -> SimulatedRft80:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def power_cycle(self) -> None:
        """Simulate a power loss and restart: pending IDs apply; streaming and bias are gone."""
        with self._lock:
            self._ids = self._pending_ids
            self._reset_volatile()
            self.stats.power_cycles += 1

    # -- state, for tests and for the scenario --

    @property
    def ids(self) -> Rft80Ids:
        return self._ids

    @property
    def pending_ids(self) -> Rft80Ids:
        return self._pending_ids

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def rate_hz(self) -> float:
        return OUTPUT_RATES_HZ[self._rate_param]

    @property
    def filter_cutoff_hz(self) -> float | None:
        if self._filter_type == 1 and self._filter_param in FILTER_CUTOFFS_HZ:
            return FILTER_CUTOFFS_HZ[self._filter_param]
        return None

    @property
    def overload_counts(self) -> tuple[int, ...]:
        return tuple(self._overload_counts)

    # -- measurement --

    def _load(self, t: float) -> np.ndarray:
        if self.wrench_source is None:
            load = np.zeros(6)
        else:
            load = np.asarray(self.wrench_source(t), dtype=float).reshape(6).copy()
        if interval_index(t, self.faults.overloads) is not None:
            rated = np.array([self.rated_force_n] * 3 + [self.rated_torque_nm] * 3)
            for axis in range(6):
                if self.faults.overload_axes & (1 << (5 - axis)):
                    load[axis] = 1.5 * rated[axis]
        return load

    def _measure(self, t: float) -> tuple[np.ndarray, int]:
        """Filtered, bias-removed counts and OVL bits at simulated time t."""
        load = self._load(t)
        cutoff = self.filter_cutoff_hz
        if cutoff is None or self._filtered is None or self._filter_t is None:
            self._filtered = load
        else:
            dt = max(0.0, t - self._filter_t)
            alpha = 1.0 - np.exp(-2.0 * np.pi * cutoff * dt)
            self._filtered = self._filtered + alpha * (load - self._filtered)
        self._filter_t = t
        ovl = overload_bits(load, self.rated_force_n, self.rated_torque_nm)
        rising = ovl & ~self._last_ovl
        for axis in range(6):
            if rising & (1 << (5 - axis)):
                self._overload_counts[axis] = min(255, self._overload_counts[axis] + 1)
        self._last_ovl = ovl
        raw = quantise_wrench(self._filtered - self._bias, self.force_divider, self.torque_divider)
        return raw, ovl

    def _ft_sample(self, cmd: int, t: float) -> list[Frame]:
        raw, ovl = self._measure(t)
        tx1, tx2 = ft_frames(cmd, raw, ovl)
        self.stats.samples += 1
        fault = self.faults.decide(self._rng)
        frames: list[Frame] = [(self._ids.tx1, tx1), (self._ids.tx2, tx2)]
        if fault.wrong_dlc_frame is not None:
            i = fault.wrong_dlc_frame - 1
            frames[i] = (frames[i][0], frames[i][1][: fault.wrong_dlc])
            self.stats.frames_wrong_dlc += 1
        if fault.swap:
            frames.reverse()
            self.stats.frames_swapped += 1
        kept = []
        for arb_id, data in frames:
            is_tx1 = arb_id == self._ids.tx1
            if is_tx1 and fault.orphan_tx2:
                self.stats.orphan_tx2 += 1
                continue
            if fault.drop_tx1 if is_tx1 else fault.drop_tx2:
                self.stats.frames_dropped += 1
                continue
            kept.append((arb_id, data))
        if len(kept) == 2 and kept == [(self._ids.tx1, tx1), (self._ids.tx2, tx2)]:
            self.stats.clean_samples += 1
        return kept

    # -- the protocol --

    def _silent(self, t: float) -> bool:
        """True while a silence fault holds; a silence that has ended since the last look
        (however short) applies its reboot once."""
        for i, (start, duration) in enumerate(self.faults.silences):
            if i not in self._silence_done and t >= start + duration:
                self._silence_done.add(i)
                # A rebooted sensor comes back idle, without bias, with its pending IDs.
                if self.faults.reboot_after_silence:
                    self.power_cycle()
        return interval_index(t, self.faults.silences) is not None

    def accepts(self, arbitration_id: int) -> bool:
        return arbitration_id == self._ids.command

    def handle_request(self, data: bytes, t: float) -> list[Frame]:
        """Answer one request frame sent to the command ID at simulated time t."""
        with self._lock:
            if self._silent(t):
                self.stats.ignored_while_silent += 1
                return []
            if len(data) < 1:
                return []
            self.stats.requests += 1
            cmd = data[0]
            params = bytes(data[1:]) + bytes(7)
            if self._streaming and cmd not in (CMD_STOP_FT, CMD_BIAS):
                self.stats.ignored_while_streaming += 1
                return []
            return self._answer(cmd, params, t)

    def _reply(self, cmd: int, data: bytes = b"") -> list[Frame]:
        tx1, tx2 = response_frames(cmd, data)
        return [(self._ids.tx1, tx1), (self._ids.tx2, tx2)]

    def _set_result(self, cmd: int, error: int) -> list[Frame]:
        return self._reply(cmd, bytes([0 if error else 1, error]))

    def _answer(self, cmd: int, p: bytes, t: float) -> list[Frame]:
        if cmd == CMD_READ_MODEL:
            return self._reply(cmd, self._model)
        if cmd == CMD_READ_SERIAL:
            return self._reply(cmd, self._serial)
        if cmd == CMD_READ_FIRMWARE:
            return self._reply(cmd, self._firmware)
        if cmd == CMD_SET_IDS:
            new = Rft80Ids(p[0], p[1], p[2])
            if not new.valid():
                return self._set_result(cmd, ERR_OUT_OF_RANGE)
            if self.faults.eeprom_failure:
                return self._set_result(cmd, ERR_SET_FAILED)
            self._pending_ids = new
            return self._set_result(cmd, 0)
        if cmd == CMD_READ_IDS:
            cur, pend = self._ids, self._pending_ids
            return self._reply(cmd, bytes([cur.command, cur.tx1, cur.tx2, pend.command, pend.tx1, pend.tx2]))
        if cmd == CMD_SET_FILTER:
            ftype, fparam = p[0], p[1]
            if ftype > 1 or (ftype == 1 and fparam > 14):
                return self._set_result(cmd, ERR_OUT_OF_RANGE)
            if self.faults.eeprom_failure:
                return self._set_result(cmd, ERR_SET_FAILED)
            self._filter_type, self._filter_param = ftype, (fparam if ftype == 1 else 0)
            return self._set_result(cmd, 0)
        if cmd == CMD_READ_FILTER:
            return self._reply(cmd, bytes([self._filter_type, self._filter_param]))
        if cmd == CMD_READ_FT:
            return self._ft_sample(cmd, t)
        if cmd == CMD_START_FT:
            self._streaming = True
            self._tick_period = 1.0 / self.rate_hz
            self._next_tick_t = t
            return [frame for _, frame in self._stream_due(t)]
        if cmd == CMD_STOP_FT:
            self._streaming = False
            self._next_tick_t = None
            return []
        if cmd == CMD_SET_RATE:
            if p[0] not in OUTPUT_RATES_HZ:
                return self._set_result(cmd, ERR_OUT_OF_RANGE)
            if self.faults.eeprom_failure:
                return self._set_result(cmd, ERR_SET_FAILED)
            self._rate_param = p[0]
            return self._set_result(cmd, 0)
        if cmd == CMD_READ_RATE:
            return self._reply(cmd, bytes([self._rate_param]))
        if cmd == CMD_BIAS:
            if p[0] == 1:
                # The sensor zeroes its current reading (filtered, as it would output it).
                self._bias = np.zeros(6)
                self._measure(t)
                assert self._filtered is not None
                self._bias = self._filtered.copy()
            elif p[0] == 0:
                self._bias = np.zeros(6)
            return []
        if cmd == CMD_READ_OVERLOAD:
            return self._reply(cmd, bytes(self._overload_counts))
        # 0x06 / 0x07 (baud rate) exist on the UART variant only; everything else is unknown.
        return self._set_result(cmd, ERR_UNSUPPORTED)

    def _stream_due(self, now: float, max_lag_s: float = float("inf")) -> list[tuple[float, Frame]]:
        """(sample time, frame) of every streamed frame due by `now`."""
        frames: list[tuple[float, Frame]] = []
        if not self._streaming or self._next_tick_t is None:
            return frames
        if now - self._next_tick_t > max_lag_s:
            # The host starved the simulator: the device sampled on, the samples are lost.
            missed = int((now - self._next_tick_t) / self._tick_period)
            self._skip_ticks(missed)
            self.stats.missed_ticks += missed
        while self._streaming and self._next_tick_t is not None and self._next_tick_t <= now:
            if interval_index(self._next_tick_t, self.faults.silences) is None:
                t = self._next_tick_t
                frames.extend((t, f) for f in self._ft_sample(CMD_START_FT, t))
            else:
                self._skip_ticks(1)
                continue
            self._next_tick_t += self._tick_period
        return frames

    def _skip_ticks(self, n: int) -> None:
        """Give up n stream samples; their fault draws are used up all the same, so the
        fault pattern stays a function of the sample index alone."""
        assert self._next_tick_t is not None
        self._next_tick_t += n * self._tick_period
        for _ in range(n):
            self.faults.decide(self._rng)

    def poll(self, now: float, max_lag_s: float = float("inf")) -> list[Frame]:
        """Frames due by simulated time `now` (streamed samples), honouring silences."""
        return [frame for _, frame in self.poll_timed(now, max_lag_s)]

    def poll_timed(self, now: float, max_lag_s: float = float("inf")) -> list[tuple[float, Frame]]:
        """As `poll`, each frame with the simulated time its sample was taken."""
        with self._lock:
            # In a silence too: a thread starved past the silence's start still owes the samples taken
            # before it (they were skipped uncounted before); _stream_due skips the silence's own ticks.
            self._silent(now)  # an ended silence applies its reboot first
            return self._stream_due(now, max_lag_s)

    def next_deadline(self) -> float | None:
        """Simulated time of the next thing this sensor does on its own, if any."""
        with self._lock:
            deadlines = []
            if self._streaming and self._next_tick_t is not None:
                deadlines.append(self._next_tick_t)
            for i, (start, duration) in enumerate(self.faults.silences):
                if i not in self._silence_done:
                    deadlines.append(start + duration)
            return min(deadlines) if deadlines else None


class _BusRunner(GuardedThreadMixin):
    """The thread that serves one bus for one or more sensors: requests in, frames out."""

    MAX_WAIT_REAL_S = 0.02
    # A starved thread catches up with a burst up to this real delay, then gives the samples up
    # (a real sensor samples on whether or not the host listens).
    MAX_LAG_REAL_S = 0.25

    def __init__(self, bus: can.BusABC, sensors: Sequence[SimulatedRft80], clock: SimClock) -> None:
        self.bus = bus
        self.sensors = list(sensors)
        self.clock = clock
        self._stop = threading.Event()
        self.send_errors = 0

    def start(self) -> None:
        self._start_thread("SimulatedRft80")

    def stop(self) -> None:
        self._join_thread()

    def _send(self, frames: list[tuple[float, Frame]]) -> None:
        """Send frames, each stamped with its sample's simulated time (seconds): what a CAN interface
        that timestamps on the wire would give, and what a bus opened with preserve_timestamps keeps."""
        for t, (arb_id, data) in frames:
            msg = can.Message(timestamp=t, arbitration_id=arb_id, data=data, is_extended_id=False, dlc=len(data))
            try:
                self.bus.send(msg)
            except can.CanError:
                self.send_errors += 1
                continue
            for s in self.sensors:
                if arb_id in (s.ids.tx1, s.ids.tx2):
                    s.stats.frames_sent += 1
                    break

    def _run(self) -> None:
        max_lag = self.MAX_LAG_REAL_S * self.clock.speed
        while not self._stop.is_set():
            now = self.clock.now()
            for sensor in self.sensors:
                self._send(sensor.poll_timed(now, max_lag))
            deadlines = [d for d in (s.next_deadline() for s in self.sensors) if d is not None]
            wait = self.MAX_WAIT_REAL_S
            if deadlines:
                wait = min(wait, self.clock.real_seconds(min(deadlines) - self.clock.now()))
            try:
                msg = self.bus.recv(timeout=wait)
            except can.CanError:
                continue
            while msg is not None:
                if not msg.is_extended_id and not msg.is_remote_frame and not msg.is_error_frame:
                    t = self.clock.now()
                    for sensor in self.sensors:
                        if sensor.accepts(msg.arbitration_id):
                            self._send([(t, f) for f in sensor.handle_request(bytes(msg.data), t)])
                try:
                    msg = self.bus.recv(timeout=0.0)
                except can.CanError:
                    msg = None


class SimulatedRft80Bus:
    """Several simulated sensors sharing one bus (as the lab's three cuffs do), one thread.

    sensors: SimulatedRft80 built with bus=None (their own bus argument is ignored).
    """

    def __init__(self, bus: can.BusABC, sensors: Sequence[SimulatedRft80], clock: SimClock | None = None) -> None:
        if not sensors:
            raise SimError("SimulatedRft80Bus: sensors: expected at least one SimulatedRft80")
        commands = [s.ids.command for s in sensors]
        if len(set(commands)) != len(commands):
            raise SimError(f"SimulatedRft80Bus: sensors: expected distinct command IDs, got {commands}")
        self.bus = bus
        self.sensors = list(sensors)
        self.clock = clock if clock is not None else sensors[0].clock
        for s in self.sensors:
            s._owner = self
        self._runner: _BusRunner | None = None

    @classmethod
    def lab(
        cls,
        bus: can.BusABC,
        wrench_sources: Sequence[WrenchSource | None],
        clock: SimClock | None = None,
        faults: Sequence[Rft80Faults | None] | None = None,
        ids: Sequence[tuple[int, int, int]] = LAB_IDS,
    ) -> SimulatedRft80Bus:
        """Sensors addressed as `ids` (default LAB_IDS), one per wrench source."""
        clock = clock if clock is not None else SimClock()
        if len(ids) < len(wrench_sources):
            raise SimError(f"SimulatedRft80Bus.lab: ids: expected {len(wrench_sources)} ID triples, got {len(ids)}")
        faults = list(faults) if faults is not None else [None] * len(wrench_sources)
        sensors = [
            SimulatedRft80(
                None,
                *ids[i],
                wrench_source=src,
                clock=clock,
                faults=faults[i],
                serial=f"SIM{i + 1:05d}",
            )
            for i, src in enumerate(wrench_sources)
        ]
        return cls(bus, sensors, clock)

    def start(self) -> None:
        if self._runner is None:
            self._runner = _BusRunner(self.bus, self.sensors, self.clock)
            self._runner.start()

    def stop(self) -> None:
        if self._runner is not None:
            self._runner.stop()
            self._runner = None

    def __enter__(self) -> SimulatedRft80Bus:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


UDP_MULTICAST_CHANNEL = "239.74.163.2"
UDP_MULTICAST_PORT = 43113


def open_udp_multicast_bus(channel: str = UDP_MULTICAST_CHANNEL, port: int = UDP_MULTICAST_PORT) -> can.BusABC:
    """A python-can `udp_multicast` bus, for running simulated sensors in another process.

    Only for a private network namespace (`unshare -n`, `ip link set lo up`,
    `ip route add 224.0.0.0/4 dev lo`): multicast must never reach a real network.
    The daemon opens the same channel and port.
    """
    try:
        return can.Bus(interface="udp_multicast", channel=channel, port=port, hop_limit=0)
    except (OSError, can.CanError) as exc:
        raise SimError(
            f"udp_multicast bus {channel}:{port}: cannot open ({exc}); expected a network "
            "namespace with lo up and a route for 224.0.0.0/4"
        ) from exc


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m hw_sim.rft80`: three zero-load lab sensors on a udp_multicast bus, for a daemon
    in another process (inside a private network namespace only)."""
    import argparse
    import time

    parser = argparse.ArgumentParser(
        prog="python -m hw_sim.rft80",
        description="Serve three simulated RFT80 sensors (LAB_IDS) on a python-can udp_multicast "
        "bus. Only inside a private network namespace: unshare -n, ip link set lo up, "
        "ip route add 224.0.0.0/4 dev lo.",
    )
    parser.add_argument("--channel", default=UDP_MULTICAST_CHANNEL, help="multicast group")
    parser.add_argument("--port", type=int, default=UDP_MULTICAST_PORT, help="UDP port")
    parser.add_argument("--seconds", type=float, default=10.0, help="real seconds to serve")
    parser.add_argument("--speed", type=float, default=1.0, help="simulated s per real s")
    args = parser.parse_args(argv)
    bus = open_udp_multicast_bus(args.channel, args.port)
    try:
        with SimulatedRft80Bus.lab(bus, [None, None, None], SimClock(speed=args.speed)):
            print("ready", flush=True)
            time.sleep(args.seconds)
    finally:
        bus.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
