"""Xsens Xbus serial tracker driver: configures one tracker and streams its orientation as `ImuSample`s.

The bytes are framed and decoded by the pure codec in daq.devices.xbus_codec.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from daq import clock
from daq.devices.base import Device
from daq.devices.xbus_codec import (
    BID_MASTER,
    MID_DEVICE_ID,
    MID_ERROR,
    MID_GOTO_CONFIG,
    MID_GOTO_CONFIG_ACK,
    MID_GOTO_MEASUREMENT,
    MID_GOTO_MEASUREMENT_ACK,
    MID_MTDATA2,
    MID_REQ_DID,
    MID_SET_OUTPUT_CONFIGURATION,
    MID_SET_OUTPUT_CONFIGURATION_ACK,
    MID_WAKEUP,
    MID_WAKEUP_ACK,
    RATE_MAX,
    XDI_PACKET_COUNTER,
    XDI_SAMPLE_TIME_FINE,
    XbusMessage,
    XbusParser,
    build_message,
    decode_error,
    decode_mtdata2,
    decode_output_configuration,
    encode_output_configuration,
    quaternion_xdi,
)
from daq.errors import DeviceError, DeviceTimeout, XbusFormatError
from daq.samples import ImuSample

# a unit quaternion, give or take a fixed-point format's rounding; outside (NaN, inf, zero) it is no orientation
QUATERNION_NORM_RANGE = (0.5, 2.0)

if TYPE_CHECKING:
    import serial


class XbusTrackerDriver(Device):
    """One Xsens tracker on a serial port (pyserial URL or device path), streaming `ImuSample`s.

    Start-up: WakeUpAck if the device announces itself, GoToConfig, ReqDID, SetOutputConfiguration
    (Quaternion + PacketCounter + SampleTimeFine at `rate_hz`), GoToMeasurement. A reader thread then
    decodes MTData2; PacketCounter gaps are counted as `lost`; a port error is recorded, the port
    closed and reopened every `reopen_interval_s` until it comes back, then configured again; a port
    that stays open but silent for `reconfigure_after_s` is configured again.
    """

    kind = "xsens_tracker"

    def __init__(
        self,
        port: str,
        name: str = "tracker",
        sink: Callable[[ImuSample], None] | None = None,
        rate_hz: int = 100,
        baudrate: int = 115200,
        stale_timeout_s: float = 0.5,
        reply_timeout_s: float = 1.0,
        reopen_interval_s: float = 0.5,
        number_format: int = 0,
        frame: int = 0,
        reconfigure_after_s: float = 2.0,
    ) -> None:
        super().__init__(name, sink, stale_timeout_s)
        self.port = port
        self.rate_hz = int(rate_hz)
        self.baudrate = baudrate
        self.reply_timeout_s = reply_timeout_s
        self.reopen_interval_s = reopen_interval_s
        self.reconfigure_after_ns = int(reconfigure_after_s * 1e9)
        self.quaternion_xdi = quaternion_xdi(number_format, frame)
        self.parser = XbusParser(bids={BID_MASTER})
        self.device_id: int | None = None
        self.lost = 0
        self.configured = 0
        self.port_errors = 0
        self.connected = False
        self._serial: serial.SerialBase | None = None
        self._last_counter: int | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()

    def output_configuration(self) -> list[tuple[int, int]]:
        return [
            (self.quaternion_xdi, self.rate_hz),
            (XDI_PACKET_COUNTER, RATE_MAX),
            (XDI_SAMPLE_TIME_FINE, RATE_MAX),
        ]

    # -- lifecycle -------------------------------------------------------------------------------
    def _start(self) -> None:
        self._stop_event.clear()
        self._thread = threading.Thread(target=self._run, name=f"xbus-{self.name}", daemon=True)
        self._thread.start()

    def _stop(self) -> None:
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close()

    def _open(self) -> None:
        import serial  # pyserial; imported here so the codecs work without it

        self._serial = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=0.02)
        self.parser.clear()
        self._last_counter = None

    def _close(self) -> None:
        ser, self._serial = self._serial, None
        self.connected = False
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001 - a vanished port may fail to close; nothing to save
                pass

    def _read(self) -> bytes:
        ser = self._serial
        assert ser is not None  # _run opens the port before it reads
        waiting = ser.in_waiting
        return ser.read(waiting if waiting else 1)

    def _write(self, frame: bytes) -> None:
        ser = self._serial
        assert ser is not None  # _run opens the port before it writes
        ser.write(frame)
        ser.flush()

    # -- configuration ---------------------------------------------------------------------------
    def _request(self, mid: int, data: bytes, ack_mid: int, also_ack: int | None = None) -> XbusMessage:
        """Send one request and wait for its acknowledgement (retried once on silence).

        also_ack: a MID that proves the request took effect when its ack was lost on the line
        (MTData2 after GoToMeasurement: resending it would be refused in measurement mode)."""
        for _attempt in range(2):
            self._write(build_message(mid, data))
            deadline = time.monotonic() + self.reply_timeout_s
            while time.monotonic() < deadline and not self._stop_event.is_set():
                for msg in self.parser.feed(self._read()):
                    if msg.mid == ack_mid or msg.mid == also_ack:
                        return msg
                    if msg.mid == MID_WAKEUP:
                        self._write(build_message(MID_WAKEUP_ACK))
                    elif msg.mid == MID_ERROR:
                        raise DeviceError(
                            f"tracker {self.name} on {self.port}: request MID 0x{mid:02X} answered with "
                            f"Error ({decode_error(msg.data)})"
                        )
        raise DeviceTimeout(
            f"tracker {self.name} on {self.port}: no acknowledgement (MID 0x{ack_mid:02X}) to MID 0x{mid:02X} "
            f"within {self.reply_timeout_s} s"
        )

    def configure(self) -> None:
        """The go-to-config handshake, device ID, output configuration and go-to-measurement."""
        self._request(MID_GOTO_CONFIG, b"", MID_GOTO_CONFIG_ACK)
        did = self._request(MID_REQ_DID, b"", MID_DEVICE_ID)
        if len(did.data) < 4:
            raise DeviceError(f"tracker {self.name}: DeviceID reply has {len(did.data)} bytes, expected 4")
        self.device_id = int.from_bytes(did.data[:4], "big")
        ack = self._request(
            MID_SET_OUTPUT_CONFIGURATION,
            encode_output_configuration(self.output_configuration()),
            MID_SET_OUTPUT_CONFIGURATION_ACK,
        )
        if ack.data and decode_output_configuration(ack.data)[:1] != self.output_configuration()[:1]:
            raise DeviceError(
                f"tracker {self.name}: device acknowledged output configuration "
                f"{decode_output_configuration(ack.data)}, expected {self.output_configuration()}"
            )
        self._request(MID_GOTO_MEASUREMENT, b"", MID_GOTO_MEASUREMENT_ACK, also_ack=MID_MTDATA2)
        self._last_counter = None
        self.configured += 1

    # -- streaming -------------------------------------------------------------------------------
    def handle_message(self, msg: XbusMessage, host_ns: int) -> None:
        """Turn one framed message into an ImuSample (or a counted drop)."""
        if msg.mid == MID_WAKEUP:
            raise _Reconfigure()  # the tracker rebooted: it waits in config mode
        if msg.mid == MID_ERROR:
            self.drop("device_error")
            self.note_error(f"tracker {self.name}: Error message ({decode_error(msg.data)})")
            return
        if msg.mid != MID_MTDATA2:
            self.drop("unexpected_message")
            return
        try:
            values = decode_mtdata2(msg.data)
        except XbusFormatError as exc:
            self.drop("malformed")
            self.note_error(str(exc))
            return
        quat = values.get("Quaternion")
        if quat is None:
            self.drop("no_quaternion")
            return
        counter = values.get("PacketCounter")
        if counter is not None and self._last_counter is not None:
            step = (counter - self._last_counter) & 0xFFFF
            if step == 0:
                self.drop("duplicate")
                return
            if step >= 0x8000:
                self.drop("out_of_order")
                return
            self.lost += step - 1
        if counter is not None:
            self._last_counter = counter
        norm = math.sqrt(sum(float(v) * float(v) for v in quat))
        if not QUATERNION_NORM_RANGE[0] <= norm <= QUATERNION_NORM_RANGE[1]:  # NaN fails too
            self.drop("bad_quaternion")  # NaN, inf or zero norm: never handed to the kinematics
            return
        sample = ImuSample(self.name, host_ns, quat, counter, values.get("SampleTimeFine"))
        self._emit(sample, host_ns)

    def _run(self) -> None:
        while not self._stop_event.is_set():
            try:
                if self._serial is None:
                    self._open()
                    self.configure()
                    self.connected = True
                    self.watch.reset(clock.monotonic_ns())
                data = self._read()
                now = clock.monotonic_ns()
                for msg in self.parser.feed(data):
                    self.handle_message(msg, now)
                self.watch.check(now)
                ref = self.watch.last_ns if self.watch.last_ns is not None else self.watch.started_ns
                if now - ref > self.reconfigure_after_ns:
                    # port open but no data for long: the tracker left measurement mode; start it again
                    self.drop("silent_reconfigure")
                    self.configure()
                    self.watch.reset(clock.monotonic_ns())
            except _Reconfigure:
                self.drop("device_reset")
                try:
                    self._write(build_message(MID_WAKEUP_ACK))
                    self.configure()
                except (DeviceError, OSError) as exc:
                    self._port_failed(exc)
            except DeviceError as exc:
                self._port_failed(exc)
            except Exception as exc:  # noqa: BLE001 - pyserial raises SerialException/OSError/TypeError on a vanished port
                self._port_failed(exc)

    def _port_failed(self, exc: BaseException) -> None:
        self.port_errors += 1
        self.note_error(f"tracker {self.name} on {self.port}: {type(exc).__name__}: {exc}")
        self._close()
        self.watch.check(clock.monotonic_ns())
        self._stop_event.wait(self.reopen_interval_s)

    def counters(self) -> dict[str, Any]:
        out = super().counters()
        out.update(
            lost=self.lost,
            bad_checksums=self.parser.bad_checksums,
            skipped_bytes=self.parser.skipped_bytes,
            port_errors=self.port_errors,
            configured=self.configured,
            connected=self.connected,
            device_id=self.device_id,
        )
        return out


class _Reconfigure(Exception):
    """Internal: the tracker announced a reboot (WakeUp) while streaming."""
