"""Robotous RFT80-6A01 drivers: `Rft80Bus` routes one python-can bus's frames to an `Rft80Driver` per sensor.

Payloads are encoded and decoded by the pure codec in daq.devices.rft80_codec.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from daq import clock
from daq.devices.base import Device
from daq.devices.rft80_codec import (
    CMD_BIAS,
    CMD_READ_FILTER,
    CMD_READ_FIRMWARE,
    CMD_READ_FT,
    CMD_READ_IDS,
    CMD_READ_MODEL,
    CMD_READ_OVERLOAD,
    CMD_READ_RATE,
    CMD_READ_SERIAL,
    CMD_SET_FILTER,
    CMD_SET_IDS,
    CMD_SET_RATE,
    CMD_START_FT,
    CMD_STOP_FT,
    COMMANDS,
    ERROR_CODES,
    FACTORY_IDS,
    FILTER_CUTOFFS_HZ,
    FORCE_DIVIDER,
    OUTPUT_RATES_HZ,
    TORQUE_DIVIDER,
    Rft80Response,
    decode_filter,
    decode_ft_raw,
    decode_ids,
    decode_overload_counts,
    decode_rate,
    decode_set_result,
    decode_text,
    encode_command,
    filter_parameter,
    rate_parameter,
)
from daq.errors import DeviceError, DeviceTimeout
from daq.samples import WrenchSample

if TYPE_CHECKING:
    import can  # imported where it is used, so that the codecs work without python-can

BATCH_FRAMES = 256  # frames the reader takes from the bus per wake-up at most (~40 ms of the lab's 6000/s)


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
            cfg.name,
            cfg.command_id,
            cfg.tx1_id,
            cfg.tx2_id,
            float(getattr(cfg, "force_divider", FORCE_DIVIDER)),
            float(getattr(cfg, "torque_divider", TORQUE_DIVIDER)),
        )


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
        self._dividers = np.array([sensor.force_divider] * 3 + [sensor.torque_divider] * 3, dtype=np.float64)

    # -- frames in (called from the bus reader thread) ------------------------------------------
    def on_tx1(self, data: bytes, stamp_s: float) -> None:
        if len(data) != 8:
            self.drop("wrong_dlc")
            return
        if self._pending is not None:
            self.drop("repeated_tx1")
        self._pending = (data, stamp_s)

    def on_tx2(self, data: bytes, stamp_s: float, host_ns: int, bus_time_s: float | None) -> None:
        pair = self.pair_tx2(data, stamp_s, bus_time_s)
        if pair is not None:
            self.emit_block([pair], host_ns)

    def pair_tx2(self, data: bytes, stamp_s: float, bus_time_s: float | None) -> tuple[bytes, bytes, Any] | None:
        """Reassemble a TX2 with its pending TX1: (TX1, TX2, bus time) of a streamed F/T sample for
        `emit_block`, None for a dropped frame or a command response (handed to its request here)."""
        pending, self._pending = self._pending, None
        if len(data) != 8:
            self.drop("wrong_dlc")  # its TX1 (if any) goes with it: one fault, one count
            return None
        if pending is None:
            self.drop("tx2_without_tx1")
            return None
        tx1, t1 = pending
        if self.max_pair_gap_s is not None and stamp_s - t1 > self.max_pair_gap_s:
            self.drop("pair_gap")
            return None
        cmd = tx1[0]
        if cmd == CMD_START_FT:
            return tx1, data, bus_time_s
        if cmd not in COMMANDS:
            self.drop("bad_command")
            return None
        if cmd != self._waiting_cmd:
            self.drop("unsolicited_response")
            return None
        if cmd == CMD_READ_FT:
            raw, ovl = decode_ft_raw(tx1, data)
            self._reply = (raw, ovl)
        else:
            self._reply = Rft80Response(cmd, bytes(tx1[1:]) + bytes(data))
        self._waiting_cmd = None
        self._reply_event.set()
        return None

    def emit_block(self, pairs: Sequence[tuple[bytes, bytes, Any]], host_ns: int) -> None:
        """Decode reassembled F/T pairs as one block (one numpy pass) and hand each sample to the sink."""
        _emit_pairs([(self, *p) for p in pairs], host_ns)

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
        # the pending TX1 stays: its TX2 may still be on the wire (sent before the sensor saw the stop);
        # start_streaming() clears it, so it never pairs with a later sample
        self.streaming_wanted = False
        self._send(CMD_STOP_FT)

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


def _emit_pairs(pairs: Sequence[tuple[Rft80Driver, bytes, bytes, Any]], host_ns: int) -> None:
    """Decode (driver, TX1, TX2, bus time) F/T pairs in one numpy pass; emit them in order, each by its driver."""
    n = len(pairs)
    # R1..R12: TX1 bytes 1-7 and TX2 bytes 0-4, big-endian int16 Fx, Fy, Fz, Tx, Ty, Tz
    raw = np.frombuffer(b"".join([p[1][1:] + p[2][:5] for p in pairs]), dtype=">i2").reshape(n, 6).astype(np.int64)
    first = pairs[0][0]
    if all(p[0] is first for p in pairs):
        wrench = raw / first._dividers  # each count divided as decode_ft does
    else:
        wrench = raw / np.stack([p[0]._dividers for p in pairs])
    for i, (d, _, tx2, bus_time_s) in enumerate(pairs):
        d._emit(WrenchSample(d.name, host_ns, wrench[i], tx2[5], raw[i], bus_time_s), host_ns)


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

    def on_message(self, msg: can.Message, host_ns: int) -> None:
        """Route one received frame (also usable as a python-can Notifier listener body)."""
        self.on_messages((msg,), host_ns)

    def on_messages(self, msgs: Sequence[can.Message], host_ns: int) -> None:
        """Route a batch of received frames in order; their F/T samples are then decoded as one block."""
        pairs: list[tuple[Rft80Driver, bytes, bytes, Any]] = []
        tx1, tx2, dropped = self._tx1, self._tx2, self.dropped
        for msg in msgs:
            self.frames += 1
            if msg.is_error_frame or msg.is_remote_frame:
                dropped["error_frame" if msg.is_error_frame else "remote_frame"] += 1
                continue
            arb = msg.arbitration_id
            if msg.is_extended_id:
                dropped["unknown_id"] += 1
                continue
            d = tx1.get(arb)
            stamp = msg.timestamp or host_ns / 1e9
            if d is not None:
                d.on_tx1(bytes(msg.data[: msg.dlc]), stamp)
                continue
            d = tx2.get(arb)
            if d is not None:
                pair = d.pair_tx2(bytes(msg.data[: msg.dlc]), stamp, msg.timestamp or None)
                if pair is not None:
                    pairs.append((d, *pair))
                continue
            dropped["unknown_id"] += 1
        if pairs:
            _emit_pairs(pairs, host_ns)

    def listener(self) -> can.Listener:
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
            if msg is not None:
                # what else is queued already, handled as one batch (one decode per sensor)
                batch = [msg]
                try:
                    while len(batch) < BATCH_FRAMES:
                        more = recv(0.0)
                        if more is None:
                            break
                        batch.append(more)
                except (can.CanError, OSError, ValueError) as exc:
                    self.note_error(f"RFT80 bus receive: {exc}")
                    self.dropped["receive_error"] += 1
            now = clock.monotonic_ns()  # after the batch: never before any of its frames arrived
            if msg is not None:
                try:
                    self.on_messages(batch, now)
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
