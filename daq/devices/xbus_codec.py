"""Xsens Xbus codec (pure): message framing and parsing, MTData2 decoding, output-configuration payloads.

No I/O here: the serial tracker driver (daq.devices.xbus) feeds these functions the bytes it reads.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.errors import XbusFormatError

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
    "ITOW",
    "Year",
    "Month",
    "Day",
    "Hour",
    "Min",
    "Sec",
    "Valid",
    "TAcc",
    "Nano",
    "FixType",
    "Flags",
    "NumSV",
    "Reserved1",
    "Lon",
    "Lat",
    "Height",
    "HMSL",
    "HAcc",
    "VAcc",
    "VelN",
    "VelE",
    "VelD",
    "GSpeed",
    "HeadMot",
    "SAcc",
    "HeadAcc",
    "HeadVeh",
    "GDOP",
    "PDOP",
    "TDOP",
    "VDOP",
    "HDOP",
    "NDOP",
    "EDOP",
)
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
