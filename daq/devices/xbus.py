"""Xsens Xbus: message framing, MTData2 decoding (pure codecs) and a serial tracker driver."""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq import clock
from daq.devices.base import Device
from daq.errors import DeviceError, DeviceTimeout, XbusFormatError
from daq.samples import ImuSample

PREAMBLE = 0xFA
BID_MASTER = 0xFF
EXTENDED_LEN = 0xFF

MID_REQ_DID = 0x00
MID_DEVICE_ID = 0x01
MID_GOTO_MEASUREMENT = 0x10
MID_GOTO_MEASUREMENT_ACK = 0x11
MID_GOTO_CONFIG = 0x30
MID_GOTO_CONFIG_ACK = 0x31
MID_MTDATA2 = 0x36
MID_WAKEUP = 0x3E
MID_WAKEUP_ACK = 0x3F
MID_RESET = 0x40
MID_RESET_ACK = 0x41
MID_ERROR = 0x42
MID_WARNING = 0x43
MID_SET_OUTPUT_CONFIGURATION = 0xC0
MID_SET_OUTPUT_CONFIGURATION_ACK = 0xC1

ERROR_CODES = {
    0x03: "invalid period",
    0x04: "invalid message",
    0x1E: "timer overflow",
    0x20: "invalid baud rate",
    0x21: "invalid parameter",
    0x28: "device error",
}

# XDI low bits
FORMAT_MASK = 0x0003
FRAME_MASK = 0x000C
KIND_MASK = 0xFFF0
FORMAT_NAMES = ("Float32", "FP1220", "FP1632", "Float64")
FORMAT_SIZES = (4, 4, 6, 8)
FRAME_NAMES = {0x0: "EastNorthUp", 0x4: "NorthEastDown", 0x8: "NorthWestUp"}

XDI_PACKET_COUNTER = 0x1020
XDI_SAMPLE_TIME_FINE = 0x1060
XDI_QUATERNION = 0x2010
RATE_MAX = 0xFFFF  # "as fast as the data is produced" (counters, time stamps)

# Kinds whose values are real numbers in one of the four number formats: name, number of values,
# and whether the frame bits apply (they print as "EastNorthUp" etc.).
_FLOAT_KINDS: dict[int, tuple[str, int, bool]] = {
    0x0810: ("Temperature", 1, False),
    0x2010: ("Quaternion", 4, True),
    0x2020: ("RotationMatrix", 9, True),
    0x2030: ("EulerAngles", 3, True),
    0x4010: ("DeltaV", 3, False),
    0x4020: ("Acceleration", 3, False),
    0x4030: ("FreeAcceleration", 3, False),
    0x4040: ("AccelerationHR", 3, False),
    0x5010: ("AltitudeMsl", 1, False),
    0x5020: ("AltitudeEllipsoid", 1, False),
    0x5030: ("PositionEcef", 3, False),
    0x5040: ("LatLon", 2, False),
    0x8020: ("RateOfTurn", 3, False),
    0x8030: ("DeltaQ", 4, False),
    0x8040: ("RateOfTurnHR", 3, False),
    0xC020: ("MagneticField", 3, False),
    0xD010: ("VelocityXYZ", 3, True),
}

# Kinds with a fixed integer layout: name, struct format (big-endian).
_INT_KINDS: dict[int, tuple[str, struct.Struct]] = {
    0x1020: ("PacketCounter", struct.Struct(">H")),
    0x1030: ("PacketCounter8", struct.Struct(">B")),
    0x1060: ("SampleTimeFine", struct.Struct(">I")),
    0x1070: ("SampleTimeCoarse", struct.Struct(">I")),
    0x3010: ("BaroPressure", struct.Struct(">I")),
    0xE010: ("StatusByte", struct.Struct(">B")),
    0xE020: ("StatusWord", struct.Struct(">I")),
}

_GNSS_PVT_FIELDS = (
    "ITOW", "Year", "Month", "Day", "Hour", "Min", "Sec", "Valid", "TAcc", "Nano", "FixType",
    "Flags", "NumSV", "Reserved1", "Lon", "Lat", "Height", "HMSL", "HAcc", "VAcc", "VelN", "VelE",
    "VelD", "GSpeed", "HeadMot", "SAcc", "HeadAcc", "HeadVeh", "GDOP", "PDOP", "TDOP", "VDOP",
    "HDOP", "NDOP", "EDOP",
)  # fmt: skip
_GNSS_PVT = struct.Struct(">IHBBBBBBIiBBBBiiiiIIiiiiiIIi7H")
_UTC_TIME = struct.Struct(">IHBBBBBB")
_SAT_INFO_HEAD = struct.Struct(">IBBBB")

KIND_NAMES: dict[int, str] = {
    **{k: v[0] for k, v in _FLOAT_KINDS.items()},
    **{k: v[0] for k, v in _INT_KINDS.items()},
    0x1010: "UtcTime",
    0x7010: "GnssPvtData",
    0x7020: "GnssSatInfo",
}


@dataclass(slots=True)  # not frozen: frozen __init__ costs µs per message
class XbusMessage:
    """One framed Xbus message. raw: the whole frame as received (preamble to checksum)."""

    bid: int
    mid: int
    data: bytes
    raw: bytes = b""


@dataclass(frozen=True, slots=True)
class UtcTime:
    """MTData2 UtcTime (12 bytes): nanoseconds within the second and the calendar fields, UTC."""

    ns: int
    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    flags: int

    def isoformat(self) -> str:
        """RFC 3339 text with the fraction trimmed of trailing zeros (as Go's RFC3339Nano)."""
        frac = f"{self.ns:09d}".rstrip("0")
        frac = f".{frac}" if frac else ""
        return (
            f"{self.year:04d}-{self.month:02d}-{self.day:02d}T"
            f"{self.hour:02d}:{self.minute:02d}:{self.second:02d}{frac}Z"
        )


@dataclass(slots=True)  # not frozen: frozen __init__ costs µs per message
class MtPacket:
    """One MTData2 data packet: its XDI, Xsens name, number format and frame (or None), value."""

    xdi: int
    name: str
    number_format: str | None
    frame: str | None
    value: Any


def checksum(body: bytes) -> int:
    """The checksum byte that makes BID + MID + LEN (+EXTLEN) + DATA + CS ≡ 0 (mod 256)."""
    return (-sum(body)) & 0xFF


def build_message(mid: int, data: bytes = b"", bid: int = BID_MASTER) -> bytes:
    """Frame one Xbus message (extended length when the data has 255 bytes or more)."""
    if not 0 <= mid <= 0xFF or not 0 <= bid <= 0xFF:
        raise XbusFormatError(f"Xbus message: MID and BID must be bytes, got MID={mid!r} BID={bid!r}")
    n = len(data)
    if n > 0xFFFF:
        raise XbusFormatError(f"Xbus message MID 0x{mid:02X}: data of {n} bytes exceeds 65535")
    head = bytes((bid, mid, n)) if n < EXTENDED_LEN else bytes((bid, mid, EXTENDED_LEN, n >> 8, n & 0xFF))
    body = head + bytes(data)
    return bytes((PREAMBLE,)) + body + bytes((checksum(body),))


class XbusParser:
    """Incremental Xbus framer: `feed(bytes)` returns the complete messages found so far.

    Resynchronises on the next preamble after garbage or a bad checksum. Counters:
    `messages`, `skipped_bytes` (bytes that were not part of a good message), `bad_checksums`,
    `oversized` (announced lengths above `max_data_len`, treated as garbage), `foreign_bids`.

    A checksum is one byte, so a preamble inside garbage frames a false message once in 256 tries;
    `bids` (e.g. {0xFF} for one device talking to the host) rejects most such candidates early.
    """

    def __init__(self, max_data_len: int = 4096, bids: set[int] | frozenset[int] | None = None) -> None:
        self.max_data_len = max_data_len
        self.bids = None if bids is None else frozenset(bids)
        self.foreign_bids = 0
        self._buf = bytearray()
        self.messages = 0
        self.skipped_bytes = 0
        self.bad_checksums = 0
        self.oversized = 0

    def feed(self, data: bytes) -> list[XbusMessage]:
        buf = self._buf
        buf += data
        out: list[XbusMessage] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(PREAMBLE, pos)
            if start < 0:
                self.skipped_bytes += n - pos
                pos = n
                break
            self.skipped_bytes += start - pos
            pos = start
            if n - pos < 4:
                if self.bids is not None and n - pos >= 2 and buf[pos + 1] not in self.bids:
                    self.foreign_bids += 1
                    self.skipped_bytes += 1
                    pos += 1
                    continue
                break
            if self.bids is not None and buf[pos + 1] not in self.bids:
                self.foreign_bids += 1
                self.skipped_bytes += 1
                pos += 1
                continue
            length = buf[pos + 3]
            head = 4
            if length == EXTENDED_LEN:
                if n - pos < 6:
                    break
                length = (buf[pos + 4] << 8) | buf[pos + 5]
                head = 6
            if length > self.max_data_len:
                self.oversized += 1
                self.skipped_bytes += 1
                pos += 1
                continue
            end = pos + head + length + 1
            if end > n:
                break
            if sum(buf[pos + 1 : end]) & 0xFF:
                self.bad_checksums += 1
                self.skipped_bytes += 1
                pos += 1
                continue
            out.append(XbusMessage(buf[pos + 1], buf[pos + 2], bytes(buf[pos + head : end - 1]), bytes(buf[pos:end])))
            self.messages += 1
            pos = end
        del buf[:pos]
        return out

    def clear(self) -> None:
        """Forget buffered bytes (after reopening a port); the counters keep counting."""
        self._buf.clear()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a message."""
        return len(self._buf)


_REAL_STRUCTS: dict[tuple[int, int], struct.Struct] = {}


def _real_struct(fmt: int, count: int) -> struct.Struct:
    key = (fmt, count)
    st = _REAL_STRUCTS.get(key)
    if st is None:
        code = ("f", "i", "Ih", "d")[fmt] * count
        st = _REAL_STRUCTS[key] = struct.Struct(">" + code)
    return st


def _decode_reals(payload: bytes, fmt: int, count: int) -> list[float] | tuple[float, ...]:
    values = _real_struct(fmt, count).unpack(payload)
    if fmt == 0 or fmt == 3:
        return values
    if fmt == 1:
        return [v / 1048576.0 for v in values]
    # 16.32: 32-bit fraction then signed 16-bit integer part, value = signed 48-bit / 2^32
    return [((values[2 * i + 1] << 32) | values[2 * i]) / 4294967296.0 for i in range(count)]


def _decode_value(xdi: int, payload: bytes) -> tuple[str, str | None, str | None, Any] | None:
    """(name, number format, frame, value) of one packet, None for an unknown XDI."""
    kind = xdi & KIND_MASK
    size = len(payload)
    spec = _FLOAT_KINDS.get(kind)
    if spec is not None:
        name, count, has_frame = spec
        fmt = xdi & FORMAT_MASK
        expected = count * FORMAT_SIZES[fmt]
        if size != expected:
            raise XbusFormatError(f"MTData2 {name} (XDI 0x{xdi:04X}): expected {expected} bytes, got {size}")
        values = _decode_reals(payload, fmt, count)
        frame = FRAME_NAMES.get(xdi & FRAME_MASK, f"frame{(xdi & FRAME_MASK) >> 2}") if has_frame else None
        if count == 1:
            value: Any = values[0]
        elif count == 9:
            # sent column by column (a, b, c is the first column): R[i, j] = values[3 j + i]
            value = np.array(values, dtype=np.float64).reshape(3, 3).T
        else:
            value = np.array(values, dtype=np.float64)
        return name, FORMAT_NAMES[fmt], frame, value
    ispec = _INT_KINDS.get(kind)
    if ispec is not None:
        name, st = ispec
        if size != st.size:
            raise XbusFormatError(f"MTData2 {name} (XDI 0x{xdi:04X}): expected {st.size} bytes, got {size}")
        return name, None, None, st.unpack(payload)[0]
    if kind == 0x1010:
        if size != _UTC_TIME.size:
            raise XbusFormatError(f"MTData2 UtcTime (XDI 0x{xdi:04X}): expected 12 bytes, got {size}")
        return "UtcTime", None, None, UtcTime(*_UTC_TIME.unpack(payload))
    if kind == 0x7010:
        if size != _GNSS_PVT.size:
            raise XbusFormatError(f"MTData2 GnssPvtData (XDI 0x{xdi:04X}): expected {_GNSS_PVT.size} bytes, got {size}")
        return "GnssPvtData", None, None, dict(zip(_GNSS_PVT_FIELDS, _GNSS_PVT.unpack(payload), strict=True))
    if kind == 0x7020:
        if size < _SAT_INFO_HEAD.size:
            raise XbusFormatError(f"MTData2 GnssSatInfo (XDI 0x{xdi:04X}): {size} bytes, expected at least 8")
        itow, num, r1, r2, r3 = _SAT_INFO_HEAD.unpack_from(payload)
        if size != 8 + 4 * num:
            raise XbusFormatError(
                f"MTData2 GnssSatInfo (XDI 0x{xdi:04X}): {num} satellites need {8 + 4 * num} bytes, got {size}"
            )
        sats = [tuple(payload[8 + 4 * i : 12 + 4 * i]) for i in range(num)]
        info = {"ITOW": itow, "NumSVS": num, "Res1": r1, "Res2": r2, "Res3": r3, "Satellites": sats}
        return "GnssSatInfo", None, None, info
    return None


def decode_packet(xdi: int, payload: bytes) -> MtPacket | None:
    """Decode one MTData2 packet; None for an XDI this decoder does not know (skip it).

    Raises XbusFormatError when a known XDI has the wrong payload size.
    """
    decoded = _decode_value(xdi, payload)
    return None if decoded is None else MtPacket(xdi, *decoded)


def iter_packets(data: bytes) -> list[tuple[int, bytes]]:
    """Split an MTData2 payload into (XDI, payload) pairs. Raises XbusFormatError if truncated."""
    out = []
    pos = 0
    n = len(data)
    while pos < n:
        if n - pos < 3:
            raise XbusFormatError(f"MTData2: {n - pos} stray bytes at offset {pos}, expected a 3-byte packet header")
        xdi = (data[pos] << 8) | data[pos + 1]
        end = pos + 3 + data[pos + 2]
        if end > n:
            raise XbusFormatError(
                f"MTData2: packet XDI 0x{xdi:04X} at offset {pos} announces {data[pos + 2]} bytes, "
                f"only {n - pos - 3} left"
            )
        out.append((xdi, data[pos + 3 : end]))
        pos = end
    return out


def decode_mtdata2_packets(data: bytes) -> list[MtPacket]:
    """Every known packet of an MTData2 payload, in order (unknown XDIs skipped by size)."""
    out = []
    for xdi, payload in iter_packets(bytes(data)):
        packet = decode_packet(xdi, payload)
        if packet is not None:
            out.append(packet)
    return out


def decode_mtdata2(data: bytes) -> dict[str, Any]:
    """MTData2 payload -> {Xsens name: value}.

    Vectors are float64 arrays (Quaternion (4,) w-x-y-z, RotationMatrix (3, 3), EulerAngles (3,)
    roll-pitch-yaw degrees, Acceleration (3,) m/s², RateOfTurn (3,) rad/s, ...); counters, time stamps,
    status and pressure (Pa) are ints; Temperature (°C) is a float; UtcTime a `UtcTime`.
    """
    out: dict[str, Any] = {}
    for xdi, payload in iter_packets(bytes(data)):
        decoded = _decode_value(xdi, payload)
        if decoded is not None:
            out[decoded[0]] = decoded[3]
    return out


def encode_output_configuration(entries: list[tuple[int, int]]) -> bytes:
    """SetOutputConfiguration payload from [(XDI, rate Hz or RATE_MAX)]."""
    try:
        return b"".join(struct.pack(">HH", xdi, rate) for xdi, rate in entries)
    except struct.error as exc:
        raise XbusFormatError(f"output configuration: XDI and rate must be uint16 ({exc})") from None


def decode_output_configuration(data: bytes) -> list[tuple[int, int]]:
    """SetOutputConfiguration (or its ack) payload -> [(XDI, rate)]."""
    if len(data) % 4:
        raise XbusFormatError(f"output configuration: {len(data)} bytes is not a multiple of 4 (XDI, rate)")
    return [struct.unpack_from(">HH", data, i) for i in range(0, len(data), 4)]


def decode_error(data: bytes) -> str:
    """Error (MID 0x42) payload -> its meaning."""
    if not data:
        return "error without a code"
    return ERROR_CODES.get(data[0], f"error code 0x{data[0]:02X}")


def quaternion_xdi(number_format: int = 0, frame: int = 0) -> int:
    """The Quaternion XDI for a number format (0-3) and frame bits (0 ENU, 4 NED, 8 NWU)."""
    return XDI_QUATERNION | (frame & FRAME_MASK) | (number_format & FORMAT_MASK)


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
        self._serial = None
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
        waiting = ser.in_waiting
        return ser.read(waiting if waiting else 1)

    def _write(self, frame: bytes) -> None:
        self._serial.write(frame)
        self._serial.flush()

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
