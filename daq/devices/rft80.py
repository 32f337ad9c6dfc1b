"""Robotous RFT80-6A01 over CAN: the command/response codec (pure) and the per-bus driver."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq import clock
from daq.devices.base import Device
from daq.errors import CanFrameError, DeviceError, DeviceTimeout
from daq.samples import WrenchSample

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

COMMANDS = frozenset(
    (CMD_READ_MODEL, CMD_READ_SERIAL, CMD_READ_FIRMWARE, CMD_SET_IDS, CMD_READ_IDS, CMD_SET_BAUD, CMD_READ_BAUD,
     CMD_SET_FILTER, CMD_READ_FILTER, CMD_READ_FT, CMD_START_FT, CMD_STOP_FT, CMD_SET_RATE, CMD_READ_RATE,
     CMD_BIAS, CMD_READ_OVERLOAD)
)  # fmt: skip
NO_RESPONSE = frozenset((CMD_STOP_FT, CMD_BIAS))

FILTER_CUTOFFS_HZ: dict[int, float] = {
    1: 500.0, 2: 300.0, 3: 200.0, 4: 150.0, 5: 100.0, 6: 50.0, 7: 40.0,
    8: 30.0, 9: 20.0, 10: 10.0, 11: 5.0, 12: 3.0, 13: 2.0, 14: 1.0,
}  # fmt: skip
"""Filter parameter (type 1, first-order low-pass) -> cut-off Hz; 0 = off."""

OUTPUT_RATES_HZ: dict[int, float] = {
    0: 200.0, 1: 10.0, 2: 20.0, 3: 50.0, 4: 100.0, 5: 200.0, 6: 333.0, 7: 500.0, 8: 1000.0,
}  # fmt: skip
"""Output-rate parameter -> F/T pairs per second (0 is the 200 Hz default)."""

ERROR_CODES = {1: "unsupported command", 2: "parameter out of range", 3: "failed to set (EEPROM)"}

FACTORY_IDS = (0x64, 0x01, 0x02)
FORCE_DIVIDER = 50.0
TORQUE_DIVIDER = 1000.0


# --- codec (pure functions) -----------------------------------------------------------------------
def encode_command(cmd: int, *params: int) -> bytes:
    """Request payload: [cmd, params..., 0...] (8 bytes)."""
    if not 0 <= cmd <= 0xFF or len(params) > 7 or any(not 0 <= int(p) <= 0xFF for p in params):
        raise CanFrameError(
            f"RFT80 command 0x{cmd:02X}: expected a byte command and at most 7 byte parameters, got {params!r}"
        )
    return bytes((cmd, *params)) + bytes(7 - len(params))


def _check_frames(frame1: bytes, frame2: bytes) -> None:
    if len(frame1) != 8 or len(frame2) != 8:
        raise CanFrameError(f"RFT80 response: expected TX1 and TX2 of 8 bytes, got {len(frame1)} and {len(frame2)}")


def decode_ft_raw(frame1: bytes, frame2: bytes) -> tuple[np.ndarray, int]:
    """TX1, TX2 of an F/T response -> (raw (6,) int16 counts, OVL bits)."""
    _check_frames(frame1, frame2)
    if frame1[0] not in (CMD_READ_FT, CMD_START_FT):
        raise CanFrameError(f"RFT80 F/T response: TX1 byte 0 is 0x{frame1[0]:02X}, expected 0x0A or 0x0B")
    data = bytes(frame1[1:]) + bytes(frame2[:5])
    raw = np.frombuffer(data, dtype=">i2").astype(np.int64)
    return raw, frame2[5]


def decode_ft(
    frame1: bytes, frame2: bytes, force_divider: float = FORCE_DIVIDER, torque_divider: float = TORQUE_DIVIDER
) -> tuple[np.ndarray, int]:
    """TX1, TX2 -> (wrench (6,) float64 [Fx, Fy, Fz, Tx, Ty, Tz] N and N·m, overload bits)."""
    raw, ovl = decode_ft_raw(frame1, frame2)
    wrench = raw.astype(np.float64)
    wrench[:3] /= force_divider
    wrench[3:] /= torque_divider
    return wrench, ovl


@dataclass(frozen=True, slots=True)
class Rft80Response:
    """A reassembled response: the command it answers and R1..R15 (15 bytes)."""

    cmd: int
    data: bytes


def decode_response(frame1: bytes, frame2: bytes) -> Rft80Response:
    """TX1, TX2 -> Rft80Response (cmd from D1, data R1..R15)."""
    _check_frames(frame1, frame2)
    if frame1[0] not in COMMANDS:
        raise CanFrameError(f"RFT80 response: TX1 byte 0 is 0x{frame1[0]:02X}, not a known command")
    return Rft80Response(frame1[0], bytes(frame1[1:]) + bytes(frame2))


def _expect(resp: Rft80Response, cmd: int) -> bytes:
    if resp.cmd != cmd:
        raise CanFrameError(f"RFT80 response: answers command 0x{resp.cmd:02X}, expected 0x{cmd:02X}")
    return resp.data


def decode_text(resp: Rft80Response) -> str:
    """Model name / serial / firmware (0x01-0x03): R1-R15 ASCII, padding removed."""
    if resp.cmd not in (CMD_READ_MODEL, CMD_READ_SERIAL, CMD_READ_FIRMWARE):
        raise CanFrameError(f"RFT80 response 0x{resp.cmd:02X}: expected a text response (0x01-0x03)")
    return resp.data.split(b"\0", 1)[0].decode("ascii", errors="replace").strip()


def decode_set_result(resp: Rft80Response) -> tuple[bool, int]:
    """Set commands (0x04, 0x08, 0x0F): (ok, error code; 0 when ok)."""
    if resp.cmd not in (CMD_SET_IDS, CMD_SET_FILTER, CMD_SET_RATE, CMD_SET_BAUD):
        raise CanFrameError(f"RFT80 response 0x{resp.cmd:02X}: expected a set-command result")
    return resp.data[0] == 1, resp.data[1]


def decode_ids(resp: Rft80Response) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """0x05 -> (current (command, TX1, TX2), pending after reboot (command, TX1, TX2))."""
    d = _expect(resp, CMD_READ_IDS)
    return (d[0], d[1], d[2]), (d[3], d[4], d[5])


def decode_filter(resp: Rft80Response) -> tuple[int, int]:
    """0x09 -> (type: 0 none, 1 first-order low-pass; parameter, see FILTER_CUTOFFS_HZ)."""
    d = _expect(resp, CMD_READ_FILTER)
    return d[0], d[1]


def decode_rate(resp: Rft80Response) -> int:
    """0x10 -> output-rate parameter (see OUTPUT_RATES_HZ)."""
    return _expect(resp, CMD_READ_RATE)[0]


def decode_overload_counts(resp: Rft80Response) -> tuple[int, int, int, int, int, int]:
    """0x12 -> overload counts of Fx, Fy, Fz, Tx, Ty, Tz (saturating at 255)."""
    d = _expect(resp, CMD_READ_OVERLOAD)
    return (d[0], d[1], d[2], d[3], d[4], d[5])


def rate_parameter(rate_hz: float) -> int:
    """The output-rate parameter for a rate in Hz (1-8; 0 and 5 are both 200 Hz)."""
    for param, hz in OUTPUT_RATES_HZ.items():
        if param and hz == float(rate_hz):
            return param
    raise DeviceError(f"RFT80 output rate: expected one of {sorted(set(OUTPUT_RATES_HZ.values()))} Hz, got {rate_hz!r}")


def filter_parameter(cutoff_hz: float | None) -> tuple[int, int]:
    """(type, parameter) of the low-pass with this cut-off in Hz; None turns the filter off."""
    if cutoff_hz is None:
        return 0, 0
    for param, hz in FILTER_CUTOFFS_HZ.items():
        if hz == float(cutoff_hz):
            return 1, param
    raise DeviceError(
        f"RFT80 filter cut-off: expected None or one of {sorted(FILTER_CUTOFFS_HZ.values())} Hz, got {cutoff_hz!r}"
    )


# --- driver -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rft80Sensor:
    """How to reach one sensor on a bus and scale its counts."""

    name: str
    command_id: int = FACTORY_IDS[0]
    tx1_id: int = FACTORY_IDS[1]
    tx2_id: int = FACTORY_IDS[2]
    force_divider: float = FORCE_DIVIDER
    torque_divider: float = TORQUE_DIVIDER

    @classmethod
    def from_config(cls, cfg: Any) -> Rft80Sensor:
        """From any object with name, command_id, tx1_id, tx2_id, force_divider, torque_divider
        (e.g. daq.config.SensorConfig)."""
        return cls(
            cfg.name, cfg.command_id, cfg.tx1_id, cfg.tx2_id,
            float(getattr(cfg, "force_divider", FORCE_DIVIDER)), float(getattr(cfg, "torque_divider", TORQUE_DIVIDER)),
        )  # fmt: skip


class Rft80Driver(Device):
    """One sensor on an `Rft80Bus`: its requests (each with a timeout) and its TX1/TX2 reassembly.

    Dropped-frame reasons: wrong_dlc, repeated_tx1, tx2_without_tx1, pair_gap (TX2 too long after
    TX1, when `max_pair_gap_s` is set), bad_command, unsolicited_response.
    """

    kind = "rft80"

    def __init__(
        self,
        owner: Rft80Bus,
        sensor: Rft80Sensor,
        sink: Callable[[WrenchSample], None] | None = None,
        stale_timeout_s: float = 0.1,
        reply_timeout_s: float = 0.2,
        max_pair_gap_s: float | None = None,
    ) -> None:
        super().__init__(sensor.name, sink, stale_timeout_s)
        self.owner = owner
        self.sensor = sensor
        self.reply_timeout_s = reply_timeout_s
        self.max_pair_gap_s = max_pair_gap_s
        self.streaming_wanted = False
        self.stream_restarts = 0
        self._last_restart_ns = 0
        self._pending: tuple[bytes, float] | None = None
        self._waiting_cmd: int | None = None
        self._reply: Rft80Response | tuple[np.ndarray, int] | None = None
        self._reply_event = threading.Event()
        self._request_lock = threading.Lock()

    # -- frames in (called from the bus reader thread) ------------------------------------------
    def on_tx1(self, data: bytes, stamp_s: float) -> None:
        if len(data) != 8:
            self.drop("wrong_dlc")
            return
        if self._pending is not None:
            self.drop("repeated_tx1")
        self._pending = (data, stamp_s)

    def on_tx2(self, data: bytes, stamp_s: float, host_ns: int, bus_time_s: float | None) -> None:
        pending, self._pending = self._pending, None
        if len(data) != 8:
            self.drop("wrong_dlc")  # its TX1 (if any) goes with it: one fault, one count
            return
        if pending is None:
            self.drop("tx2_without_tx1")
            return
        tx1, t1 = pending
        if self.max_pair_gap_s is not None and stamp_s - t1 > self.max_pair_gap_s:
            self.drop("pair_gap")
            return
        cmd = tx1[0]
        if cmd == CMD_START_FT:
            raw, ovl = decode_ft_raw(tx1, data)
            s = self.sensor
            wrench = raw.astype(np.float64)
            wrench[:3] /= s.force_divider
            wrench[3:] /= s.torque_divider
            self._emit(WrenchSample(self.name, host_ns, wrench, ovl, raw, bus_time_s), host_ns)
            return
        if cmd not in COMMANDS:
            self.drop("bad_command")
            return
        if cmd != self._waiting_cmd:
            self.drop("unsolicited_response")
            return
        if cmd == CMD_READ_FT:
            raw, ovl = decode_ft_raw(tx1, data)
            self._reply = (raw, ovl)
        else:
            self._reply = Rft80Response(cmd, bytes(tx1[1:]) + bytes(data))
        self._waiting_cmd = None
        self._reply_event.set()

    # -- requests ------------------------------------------------------------------------------
    def _send(self, cmd: int, *params: int) -> None:
        self.owner.send(self.sensor.command_id, encode_command(cmd, *params))

    def request(self, cmd: int, *params: int, timeout_s: float | None = None) -> Any:
        """Send a command and wait for its two-frame response (Rft80Response, or (raw, ovl) for 0x0A)."""
        if self.streaming_wanted:
            raise DeviceError(
                f"RFT80 {self.name}: command 0x{cmd:02X} while streaming; the sensor accepts only stop and bias"
            )
        timeout = self.reply_timeout_s if timeout_s is None else timeout_s
        with self._request_lock:
            self._reply_event.clear()
            self._reply = None
            self._waiting_cmd = cmd
            self._send(cmd, *params)
            if not self._reply_event.wait(timeout):
                self._waiting_cmd = None
                raise DeviceTimeout(
                    f"RFT80 {self.name} (command ID 0x{self.sensor.command_id:02X}): no answer to command "
                    f"0x{cmd:02X} within {timeout} s"
                )
            return self._reply

    def _set(self, cmd: int, *params: int) -> None:
        ok, error = decode_set_result(self.request(cmd, *params))
        if not ok:
            raise DeviceError(
                f"RFT80 {self.name}: command 0x{cmd:02X}{params!r} refused: "
                f"{ERROR_CODES.get(error, f'error code {error}')}"
            )

    def read_model_name(self) -> str:
        return decode_text(self.request(CMD_READ_MODEL))

    def read_serial_number(self) -> str:
        return decode_text(self.request(CMD_READ_SERIAL))

    def read_firmware_version(self) -> str:
        return decode_text(self.request(CMD_READ_FIRMWARE))

    def identity(self) -> dict[str, str]:
        return {
            "model": self.read_model_name(),
            "serial": self.read_serial_number(),
            "firmware": self.read_firmware_version(),
        }

    def read_ids(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """(current, pending after the next power cycle) as (command, TX1, TX2)."""
        return decode_ids(self.request(CMD_READ_IDS))

    def set_ids(self, command_id: int, tx1_id: int, tx2_id: int) -> None:
        """Re-address the sensor (alone on the bus); takes effect after a power cycle."""
        ids = (command_id, tx1_id, tx2_id)
        if len(set(ids)) != 3 or not all(1 <= i <= 255 for i in ids):
            raise DeviceError(f"RFT80 {self.name}: set_ids: expected three distinct IDs 1-255, got {ids}")
        self._set(CMD_SET_IDS, *ids)

    def read_filter(self) -> tuple[int, int]:
        return decode_filter(self.request(CMD_READ_FILTER))

    def set_filter(self, cutoff_hz: float | None) -> None:
        self._set(CMD_SET_FILTER, *filter_parameter(cutoff_hz))

    def read_filter_cutoff_hz(self) -> float | None:
        ftype, param = self.read_filter()
        return FILTER_CUTOFFS_HZ.get(param) if ftype == 1 else None

    def read_rate_hz(self) -> float:
        param = decode_rate(self.request(CMD_READ_RATE))
        if param not in OUTPUT_RATES_HZ:
            raise DeviceError(f"RFT80 {self.name}: output-rate parameter {param} is not in the protocol table")
        return OUTPUT_RATES_HZ[param]

    def set_rate_hz(self, rate_hz: float) -> None:
        self._set(CMD_SET_RATE, rate_parameter(rate_hz))

    def apply_settings(self, output_rate_hz: float, filter_hz: float | None) -> None:
        """Set the output rate and built-in filter, then read both back (settings live in EEPROM,
        so a sensor already set is only written when it differs)."""
        if self.read_rate_hz() != float(output_rate_hz):
            self.set_rate_hz(output_rate_hz)
        if self.read_filter_cutoff_hz() != (None if filter_hz is None else float(filter_hz)):
            self.set_filter(filter_hz)
        rate, cutoff = self.read_rate_hz(), self.read_filter_cutoff_hz()
        if rate != float(output_rate_hz) or cutoff != (None if filter_hz is None else float(filter_hz)):
            raise DeviceError(
                f"RFT80 {self.name}: reads back {rate} Hz / filter {cutoff}, expected {output_rate_hz} Hz / {filter_hz}"
            )

    def read_overload_counts(self) -> tuple[int, int, int, int, int, int]:
        return decode_overload_counts(self.request(CMD_READ_OVERLOAD))

    def read_ft_once(self) -> tuple[np.ndarray, int]:
        """One F/T sample on request: (wrench (6,) N and N·m, OVL bits)."""
        raw, ovl = self.request(CMD_READ_FT)
        s = self.sensor
        wrench = raw.astype(np.float64)
        wrench[:3] /= s.force_divider
        wrench[3:] /= s.torque_divider
        return wrench, ovl

    def set_bias(self) -> None:
        """The sensor zeroes its current reading (no response; lost at power-off)."""
        self._send(CMD_BIAS, 1)

    def clear_bias(self) -> None:
        self._send(CMD_BIAS, 0)

    def start_streaming(self) -> None:
        self._pending = None
        self.streaming_wanted = True
        self.watch.reset(clock.monotonic_ns())
        self._send(CMD_START_FT)

    def stop_streaming(self) -> None:
        self.streaming_wanted = False
        self._send(CMD_STOP_FT)
        self._pending = None

    # Device lifecycle = streaming on/off
    def _start(self) -> None:
        self.start_streaming()

    def _stop(self) -> None:
        self.stop_streaming()

    def supervise(self, now_ns: int, restart_interval_ns: int) -> None:
        """Stale check; a silent streaming sensor is sent start again (it ignores it if it still streams)."""
        if not self.streaming_wanted:
            return
        self.watch.check(now_ns)
        if self.watch.stale and now_ns - self._last_restart_ns >= restart_interval_ns:
            self._last_restart_ns = now_ns
            self.stream_restarts += 1
            try:
                self._send(CMD_START_FT)
            except DeviceError as exc:
                self.note_error(str(exc))

    def counters(self) -> dict[str, Any]:
        out = super().counters()
        out.update(stream_restarts=self.stream_restarts, streaming=self.streaming_wanted)
        return out


class Rft80Bus(Device):
    """Several RFT80 sensors on one python-can bus: one reader thread routes frames by ID.

    sensors: Rft80Sensor entries with distinct IDs. `sink(WrenchSample)` receives every sensor's samples.
    Bus-level drops: unknown_id, error_frame. `stale_timeout_s` applies per sensor; a stale streaming
    sensor is sent start again every `restart_interval_s` (after a reboot it is idle).
    """

    kind = "rft80_bus"

    def __init__(
        self,
        bus: Any,
        sensors: Sequence[Rft80Sensor],
        sink: Callable[[WrenchSample], None] | None = None,
        stale_timeout_s: float = 0.1,
        restart_interval_s: float = 0.5,
        reply_timeout_s: float = 0.2,
        max_pair_gap_s: float | None = None,
        set_filters: bool = True,
    ) -> None:
        super().__init__("rft80_bus", sink, stale_timeout_s)
        ids = [i for s in sensors for i in (s.command_id, s.tx1_id, s.tx2_id)]
        if not sensors or len(set(ids)) != len(ids) or len({s.name for s in sensors}) != len(sensors):
            raise DeviceError(f"RFT80 bus: sensors need distinct names and IDs, got {list(sensors)}")
        self.bus = bus
        self.restart_interval_ns = int(restart_interval_s * 1e9)
        self.drivers: dict[str, Rft80Driver] = {}
        self._tx1: dict[int, Rft80Driver] = {}
        self._tx2: dict[int, Rft80Driver] = {}
        for s in sensors:
            d = Rft80Driver(self, s, sink, stale_timeout_s, reply_timeout_s, max_pair_gap_s)
            self.drivers[s.name] = d
            self._tx1[s.tx1_id] = d
            self._tx2[s.tx2_id] = d
        self.frames = 0
        self.dropped: Counter[str] = Counter()
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        if set_filters:
            # interfaces that filter in hardware/kernel do so; python-can filters the rest in software
            filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in (*self._tx1, *self._tx2)]
            try:
                bus.set_filters(filters)
            except Exception as exc:  # noqa: BLE001 - an interface without filters still works unfiltered
                self.note_error(f"bus filters not set: {exc}")

    def __getitem__(self, name: str) -> Rft80Driver:
        return self.drivers[name]

    def send(self, arbitration_id: int, data: bytes) -> None:
        import can

        try:
            self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
        except can.CanError as exc:
            raise DeviceError(f"RFT80 bus: cannot send to ID 0x{arbitration_id:02X}: {exc}") from exc

    def on_message(self, msg: Any, host_ns: int) -> None:
        """Route one received frame (also usable as a python-can Notifier listener body)."""
        self.frames += 1
        if msg.is_error_frame or msg.is_remote_frame:
            self.dropped["error_frame" if msg.is_error_frame else "remote_frame"] += 1
            return
        arb = msg.arbitration_id
        if msg.is_extended_id:
            self.dropped["unknown_id"] += 1
            return
        d = self._tx1.get(arb)
        stamp = msg.timestamp or host_ns / 1e9
        if d is not None:
            d.on_tx1(bytes(msg.data[: msg.dlc]), stamp)
            return
        d = self._tx2.get(arb)
        if d is not None:
            d.on_tx2(bytes(msg.data[: msg.dlc]), stamp, host_ns, msg.timestamp or None)
            return
        self.dropped["unknown_id"] += 1

    def listener(self) -> Any:
        """A python-can Listener that routes frames here, for a `can.Notifier` the caller owns.

        With a Notifier, do not `start()` this object's own reader; call `supervise()` periodically
        (e.g. from the daemon's 100 Hz tick) for stale detection and stream restarts.
        """
        import can

        owner = self

        class _Rft80Listener(can.Listener):
            def on_message_received(self, msg: can.Message) -> None:
                try:
                    owner.on_message(msg, clock.monotonic_ns())
                except Exception as exc:  # noqa: BLE001 - a sink error must not stop the notifier
                    owner.dropped["handler_error"] += 1
                    owner.note_error(f"RFT80 frame handling: {type(exc).__name__}: {exc}")

            def on_error(self, exc: Exception) -> None:
                owner.dropped["receive_error"] += 1
                owner.note_error(f"RFT80 bus receive: {exc}")

        return _Rft80Listener()

    def supervise(self, now_ns: int | None = None) -> None:
        """Stale checks and stream restarts of every sensor (the reader thread calls it every 5 ms)."""
        now = clock.monotonic_ns() if now_ns is None else now_ns
        for d in self.drivers.values():
            d.supervise(now, self.restart_interval_ns)

    def _run(self) -> None:
        import can

        recv = self.bus.recv
        last_check = 0
        while not self._stop_event.is_set():
            try:
                msg = recv(0.01)
            except (can.CanError, OSError, ValueError) as exc:
                self.note_error(f"RFT80 bus receive: {exc}")
                self.dropped["receive_error"] += 1
                self._stop_event.wait(0.05)
                continue
            now = clock.monotonic_ns()
            if msg is not None:
                try:
                    self.on_message(msg, now)
                except Exception as exc:  # noqa: BLE001 - a sink error must not stop acquisition
                    self.dropped["handler_error"] += 1
                    self.note_error(f"RFT80 frame handling: {type(exc).__name__}: {exc}")
            if now - last_check > 5_000_000:
                last_check = now
                self.supervise(now)

    def _start(self) -> None:
        """Start the reader (streaming is started per sensor, or by `start_streaming()`)."""
        self._stop_event.clear()
        self._thread = threading.Thread(target=self._run, name="rft80-bus", daemon=True)
        self._thread.start()

    def _stop(self) -> None:
        for d in self.drivers.values():
            if d.streaming_wanted:
                try:
                    d.stop_streaming()
                except DeviceError as exc:
                    self.note_error(str(exc))
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def start_streaming(self) -> None:
        for d in self.drivers.values():
            d.start_streaming()

    def stop_streaming(self) -> None:
        for d in self.drivers.values():
            d.stop_streaming()

    @property
    def stale(self) -> bool:
        return any(d.stale for d in self.drivers.values())

    def counters(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "frames": self.frames,
            "dropped": dict(self.dropped),
            "last_error": self.errors[-1] if self.errors else None,
            "sensors": {name: d.counters() for name, d in self.drivers.items()},
        }


def open_bus(**config: Any) -> Any:
    """A python-can bus from keyword config (interface, channel, bitrate...) or python-can's own config."""
    import can

    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise DeviceError(f"CAN bus {config or '(python-can configuration)'}: cannot open: {exc}") from exc
