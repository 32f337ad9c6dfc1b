"""Robotous RFT80-6A01 CAN codec (pure): command codes, request payloads, response and F/T decoding, tables.

No I/O here: the bus driver (daq.devices.rft80) feeds these functions the frames python-can delivers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from daq.errors import CanFrameError, DeviceError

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
    (
        CMD_READ_MODEL,
        CMD_READ_SERIAL,
        CMD_READ_FIRMWARE,
        CMD_SET_IDS,
        CMD_READ_IDS,
        CMD_SET_BAUD,
        CMD_READ_BAUD,
        CMD_SET_FILTER,
        CMD_READ_FILTER,
        CMD_READ_FT,
        CMD_START_FT,
        CMD_STOP_FT,
        CMD_SET_RATE,
        CMD_READ_RATE,
        CMD_BIAS,
        CMD_READ_OVERLOAD,
    )
)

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
"""Filter parameter (type 1, first-order low-pass) -> cut-off Hz; 0 = off."""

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
"""Output-rate parameter -> F/T pairs per second (0 is the 200 Hz default)."""

ERROR_CODES = {1: "unsupported command", 2: "parameter out of range", 3: "failed to set (EEPROM)"}

FACTORY_IDS = (0x64, 0x01, 0x02)
FORCE_DIVIDER = 50.0
TORQUE_DIVIDER = 1000.0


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
