"""Simulated Xsens cuff tracker: speaks Xbus on a pseudo-terminal like a USB serial MTi, with fault knobs.

Its frames come from its own encoder below, written from the protocol document, never from daq's codec:
a decoder bug cannot hide behind the same bug in an encoder.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import struct
import tempfile
import threading
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hw_sim.clock import SimClock
from hw_sim.errors import SimError
from hw_sim.faults import XbusFaults, interval_index
from hw_sim.threads import GuardedThreadMixin

# Xbus protocol constants, written from /work/shared/protocols/xsens.md (not imported from daq).
PREAMBLE = 0xFA
BID_MASTER = 0xFF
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
MID_SET_OUTPUT_CONFIGURATION = 0xC0
MID_SET_OUTPUT_CONFIGURATION_ACK = 0xC1

ERROR_INVALID_PERIOD = 0x03
ERROR_INVALID_MESSAGE = 0x04
ERROR_INVALID_PARAMETER = 0x21

XDI_PACKET_COUNTER = 0x1020
XDI_SAMPLE_TIME_FINE = 0x1060
XDI_SAMPLE_TIME_COARSE = 0x1070
XDI_QUATERNION = 0x2010
XDI_STATUS_WORD = 0xE020

FORMAT_FLOAT32 = 0
FORMAT_FP1220 = 1
FORMAT_FP1632 = 2
FORMAT_FLOAT64 = 3
FRAME_ENU = 0x0
FRAME_NED = 0x4
FRAME_NWU = 0x8

MAX_RATE_HZ = 400
"""Highest MTData2 rate; a requested rate must divide it."""

MAX_LAG_REAL_S = 0.25
"""A starved simulator thread catches up with a burst up to this real delay, then skips."""

MAX_REQUEST_LEN = 4096
"""Longest host request the tracker's parser waits for; a longer length is a false preamble."""

WAKEUP_WINDOW_S = 0.5
"""After WakeUp, a WakeUpAck within this time keeps the device in config mode."""

_SQRT_HALF = float(np.sqrt(0.5))
# world(ENU) -> reported frame, as (w, x, y, z): v_frame = R v_enu, q_frame = q_c * q_enu.
_FRAME_ROTATIONS = {
    FRAME_ENU: np.array([1.0, 0.0, 0.0, 0.0]),
    FRAME_NED: np.array([0.0, _SQRT_HALF, _SQRT_HALF, 0.0]),
    FRAME_NWU: np.array([_SQRT_HALF, 0.0, 0.0, -_SQRT_HALF]),
}


# --- the Xbus encoder and request parser (pure) -----------------------------------------------


def xbus_checksum(body: bytes) -> int:
    """The checksum byte that makes BID + MID + LEN (+ EXTLEN) + DATA + CS ≡ 0 (mod 256)."""
    return (-sum(body)) & 0xFF


def xbus_message(mid: int, data: bytes = b"", bid: int = BID_MASTER) -> bytes:
    """One Xbus frame: FA BID MID LEN [EXTLEN] DATA CS."""
    if len(data) < 255:
        body = bytes([bid & 0xFF, mid & 0xFF, len(data)]) + data
    elif len(data) <= 0xFFFF:
        body = bytes([bid & 0xFF, mid & 0xFF, 0xFF]) + len(data).to_bytes(2, "big") + data
    else:
        raise SimError(f"Xbus message 0x{mid:02X}: expected at most 65535 data bytes, got {len(data)}")
    return bytes([PREAMBLE]) + body + bytes([xbus_checksum(body)])


@dataclass(frozen=True)
class XbusRequest:
    bid: int
    mid: int
    data: bytes


class XbusRequestParser:
    """Splits the host's byte stream into Xbus messages; bad checksums are skipped (counted)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_checksums = 0
        self.skipped_bytes = 0

    def feed(self, chunk: bytes) -> list[XbusRequest]:
        self._buf.extend(chunk)
        out: list[XbusRequest] = []
        buf = self._buf
        while True:
            start = buf.find(PREAMBLE)
            if start < 0:
                self.skipped_bytes += len(buf)
                buf.clear()
                return out
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 5:
                return out
            length, header = buf[3], 4
            if length == 0xFF:
                if len(buf) < 7:
                    return out
                length, header = int.from_bytes(buf[4:6], "big"), 6
                if length > MAX_REQUEST_LEN:
                    self.skipped_bytes += 1
                    del buf[:1]
                    continue
            total = header + length + 1
            if len(buf) < total:
                return out
            if sum(buf[1:total]) & 0xFF:
                self.bad_checksums += 1
                del buf[:1]
                continue
            out.append(XbusRequest(buf[1], buf[2], bytes(buf[header : header + length])))
            del buf[:total]


def encode_values(values: Sequence[float], number_format: int) -> bytes:
    """Values in an MTData2 number format: float32, fixed 12.20, fixed 16.32 or float64."""
    v = np.asarray(values, dtype=float)
    if number_format == FORMAT_FLOAT32:
        return struct.pack(f">{v.size}f", *v)
    if number_format == FORMAT_FLOAT64:
        return struct.pack(f">{v.size}d", *v)
    if number_format == FORMAT_FP1220:
        n = np.clip(np.rint(v * (1 << 20)), -(1 << 31), (1 << 31) - 1).astype(np.int64)
        return b"".join(int(x).to_bytes(4, "big", signed=True) for x in n)
    if number_format == FORMAT_FP1632:
        out = bytearray()
        for x in v:
            n = int(np.clip(np.rint(x * 2.0**32), -(2.0**47), 2.0**47 - 1))
            out += (n & 0xFFFFFFFF).to_bytes(4, "big") + ((n >> 32) & 0xFFFF).to_bytes(2, "big")
        return bytes(out)
    raise SimError(f"MTData2 number format: expected 0-3, got {number_format!r}")


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of w-x-y-z quaternions: (4,) or (N, 4) each."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def mtdata2_packet(xdi: int, payload: bytes) -> bytes:
    return xdi.to_bytes(2, "big") + bytes([len(payload)]) + payload


# --- the tracker ------------------------------------------------------------------------------

_KNOWN_KINDS = (
    XDI_PACKET_COUNTER,
    XDI_SAMPLE_TIME_FINE,
    XDI_SAMPLE_TIME_COARSE,
    XDI_QUATERNION,
    XDI_STATUS_WORD,
)
_VALID_RATES = tuple(r for r in range(1, MAX_RATE_HZ + 1) if MAX_RATE_HZ % r == 0)


def accept_output_configuration(
    requested: Sequence[tuple[int, int]], default_rate_hz: int
) -> tuple[list[tuple[int, int]], int]:
    """What the device makes of a requested output configuration.

    Unknown data kinds are left out; counters and time (rate 0 or 0xFFFF) ride on every
    packet; explicit rates are rounded to the nearest divisor of MAX_RATE_HZ, and every
    data item is sent at the highest of them (default_rate_hz if none is given).
    Returns the accepted [(XDI, rate)] and the packet rate (Hz).
    """
    explicit = [rate for xdi, rate in requested if xdi & 0xFFF0 in _KNOWN_KINDS and rate not in (0, 0xFFFF)]
    if explicit:
        rate_hz = max(min(_VALID_RATES, key=lambda r: abs(r - rate)) for rate in explicit)
    else:
        rate_hz = default_rate_hz
    accepted = []
    for xdi, rate in requested:
        kind = xdi & 0xFFF0
        if kind not in _KNOWN_KINDS:
            continue
        if kind != XDI_QUATERNION:
            xdi = kind  # format and frame bits mean nothing for integers
        accepted.append((xdi, 0xFFFF if rate in (0, 0xFFFF) else rate_hz))
    return accepted, rate_hz


class SimulatedXbusTracker(GuardedThreadMixin):
    """One Xsens tracker on a pseudo-terminal, speaking Xbus like a USB serial device.

    orientation_source(t_sim) -> (4,) w-x-y-z, world(ENU)<-sensor: the scenario's physics
      (identity if None). `.port` is the path to open with pyserial; it stays the same when a
      `vanishes` fault closes the port and brings it back.
    At start (power-up) and after Reset the device sends WakeUp; a WakeUpAck within
    `wakeup_window_s` (simulated, default WAKEUP_WINDOW_S) keeps it in config mode, otherwise
    it starts measuring.
    Sending SetOutputConfiguration with no data asks for the current configuration.
    """

    def __init__(
        self,
        orientation_source: Callable[[float], np.ndarray | Sequence[float]] | None = None,
        clock: SimClock | None = None,
        faults: XbusFaults | None = None,
        device_id: int = 0x0380_1234,
        rate_hz: int = 100,
        wakeup_window_s: float = WAKEUP_WINDOW_S,
    ) -> None:
        if int(rate_hz) not in _VALID_RATES:
            raise SimError(f"SimulatedXbusTracker: rate_hz: expected a divisor of {MAX_RATE_HZ}, got {rate_hz!r}")
        if not 0 <= int(device_id) <= 0xFFFFFFFF:
            raise SimError(f"SimulatedXbusTracker: device_id: expected uint32, got {device_id!r}")
        self.orientation_source = orientation_source
        self.clock = clock if clock is not None else SimClock()
        self.faults = faults if faults is not None else XbusFaults()
        self.device_id = int(device_id)
        self.default_rate_hz = int(rate_hz)
        self.wakeup_window_s = float(wakeup_window_s)
        self._data_rng = self.faults.rng()
        self._other_rng = np.random.default_rng([self.faults.seed, 1])
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._dir = tempfile.mkdtemp(prefix="rhhi-xbus-")
        self._link = os.path.join(self._dir, "ttyXSENS0")
        self._master: int | None = None
        self._slave: int | None = None
        self.parser = XbusRequestParser()
        self.output_configuration, self.packet_rate_hz = accept_output_configuration(
            [(XDI_PACKET_COUNTER, 0xFFFF), (XDI_SAMPLE_TIME_FINE, 0xFFFF), (XDI_QUATERNION, self.default_rate_hz)],
            self.default_rate_hz,
        )
        self.packets_sent = 0
        self.packets_skipped = 0  # given up by a starved tracker (a host that did not let it run)
        self.packets_dropped = 0
        self.tx_overflows = 0
        self.requests: list[XbusRequest] = []
        self._open_pty()
        self._state = "off"
        self._power_on_t = 0.0

    # -- the pseudo-terminal --

    @property
    def port(self) -> str:
        """Path of the serial port (a stable symlink to the current pty slave)."""
        return self._link

    @property
    def pty_path(self) -> str | None:
        """The current /dev/pts/N behind `.port` (None while the port has vanished)."""
        return os.ttyname(self._slave) if self._slave is not None else None

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self._link + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self._link)

    def _close_pty(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self._link)
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and self._master is not None:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:
                # Nobody reads fast enough: a real serial line would lose these bytes too.
                _, ready, _ = select.select([], [self._master], [], 0.01)
                if not ready:
                    self.tx_overflows += 1
                    return
            except OSError:
                return

    def _send(self, mid: int, data: bytes = b"") -> None:
        droppable = mid == MID_MTDATA2
        fault = self.faults.decide(self._data_rng if droppable else self._other_rng, droppable)
        if fault.drop:
            self.packets_dropped += 1
            return
        msg = xbus_message(mid, data)
        if fault.bad_checksum:
            msg = msg[:-1] + bytes([(msg[-1] + 1) & 0xFF])
        self._write(fault.garbage + msg)

    # -- lifecycle --

    def start(self) -> None:
        """Power the tracker on: it sends WakeUp and serves the port in a thread."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._power_up(self.clock.now())
        self._start_thread("SimulatedXbusTracker")

    def stop(self) -> None:
        self._join_thread()

    def close(self) -> None:
        """Stop and remove the port."""
        try:
            self.stop()
        finally:
            self._close_pty()
            with contextlib.suppress(OSError):
                os.rmdir(self._dir)

    def __enter__(self) -> SimulatedXbusTracker:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self._close_pty()

    @property
    def power_on_time(self) -> float:
        """Simulated time (s) of the last power-up; SampleTimeFine counts from it."""
        return self._power_on_t

    @property
    def state(self) -> str:
        """'wakeup', 'config', 'measurement', 'vanished' or 'off'."""
        return self._state

    def _power_up(self, now: float) -> None:
        self._state = "wakeup"
        self._wakeup_deadline = now + self.wakeup_window_s
        self._power_on_t = now
        self._packet_counter = 0
        self._send(MID_WAKEUP)

    def _start_measurement(self, now: float) -> None:
        self._state = "measurement"
        self._period = 1.0 / self.packet_rate_hz
        self._next_t = now

    # -- the protocol --

    def _handle(self, req: XbusRequest, now: float) -> None:
        self.requests.append(req)
        if req.bid != BID_MASTER:
            return
        mid = req.mid
        if self._state == "wakeup":
            if mid == MID_WAKEUP_ACK:
                self._state = "config"
                return
            # Anything else during the window is handled as in config mode.
            self._state = "config"
        if mid == MID_WAKEUP_ACK:
            return
        if mid == MID_GOTO_CONFIG:
            self._state = "config"
            self._send(MID_GOTO_CONFIG_ACK)
        elif mid == MID_REQ_DID:
            self._send(MID_DEVICE_ID, self.device_id.to_bytes(4, "big"))
        elif mid == MID_RESET:
            self._send(MID_RESET_ACK)
            self._power_up(now)
        elif mid == MID_GOTO_MEASUREMENT:
            self._send(MID_GOTO_MEASUREMENT_ACK)
            if self._state != "measurement":
                self._start_measurement(now)
        elif self._state == "measurement":
            self._send(MID_ERROR, bytes([ERROR_INVALID_MESSAGE]))
        elif mid == MID_SET_OUTPUT_CONFIGURATION:
            if len(req.data) % 4:
                self._send(MID_ERROR, bytes([ERROR_INVALID_PARAMETER]))
                return
            if req.data:
                rates = [int.from_bytes(req.data[i + 2 : i + 4], "big") for i in range(0, len(req.data), 4)]
                if any(MAX_RATE_HZ < r < 0xFFFF for r in rates):
                    self._send(MID_ERROR, bytes([ERROR_INVALID_PERIOD]))
                    return
                requested = [
                    (int.from_bytes(req.data[i : i + 2], "big"), int.from_bytes(req.data[i + 2 : i + 4], "big"))
                    for i in range(0, len(req.data), 4)
                ]
                self.output_configuration, self.packet_rate_hz = accept_output_configuration(
                    requested, self.default_rate_hz
                )
            body = b"".join(xdi.to_bytes(2, "big") + rate.to_bytes(2, "big") for xdi, rate in self.output_configuration)
            self._send(MID_SET_OUTPUT_CONFIGURATION_ACK, body)
        else:
            self._send(MID_ERROR, bytes([ERROR_INVALID_MESSAGE]))

    def mtdata2(self, t: float, counter: int) -> bytes:
        """The MTData2 payload of the sample at simulated time t (s) under the current config."""
        out = bytearray()
        for xdi, _rate in self.output_configuration:
            kind = xdi & 0xFFF0
            if kind == XDI_PACKET_COUNTER:
                out += mtdata2_packet(xdi, (counter & 0xFFFF).to_bytes(2, "big"))
            elif kind == XDI_SAMPLE_TIME_FINE:
                ticks = int(round((t - self._power_on_t) * 10_000)) & 0xFFFFFFFF
                out += mtdata2_packet(xdi, ticks.to_bytes(4, "big"))
            elif kind == XDI_SAMPLE_TIME_COARSE:
                seconds = int(t - self._power_on_t) & 0xFFFFFFFF
                out += mtdata2_packet(xdi, seconds.to_bytes(4, "big"))
            elif kind == XDI_STATUS_WORD:
                out += mtdata2_packet(xdi, (0).to_bytes(4, "big"))
            elif kind == XDI_QUATERNION:
                q = self._orientation(t)
                frame = xdi & 0x000C
                q = quat_multiply(_FRAME_ROTATIONS.get(frame, _FRAME_ROTATIONS[FRAME_ENU]), q)
                out += mtdata2_packet(xdi, encode_values(q, xdi & 0x0003))
        return bytes(out)

    def _orientation(self, t: float) -> np.ndarray:
        if self.orientation_source is None:
            return np.array([1.0, 0.0, 0.0, 0.0])
        q = np.asarray(self.orientation_source(t), dtype=float).reshape(4)
        norm = float(np.linalg.norm(q))
        return q / norm if norm > 0 else np.array([1.0, 0.0, 0.0, 0.0])

    def _vanish_check(self, now: float) -> bool:
        """Close the port during a `vanishes` interval; re-open it as a fresh device after."""
        inside = interval_index(now, self.faults.vanishes) is not None
        if inside and self._state != "vanished":
            self._close_pty()
            self._state = "vanished"
        elif not inside and self._state == "vanished":
            self._open_pty()
            self.parser = XbusRequestParser()
            self._power_up(now)
        return inside

    def _run(self) -> None:
        max_lag = MAX_LAG_REAL_S * self.clock.speed
        while not self._stop.is_set():
            now = self.clock.now()
            with self._lock:
                if self._vanish_check(now):
                    self._stop.wait(0.005)
                    continue
                if self._state == "wakeup" and now >= self._wakeup_deadline:
                    self._start_measurement(self._wakeup_deadline)
                if self._state == "measurement":
                    if now - self._next_t > max_lag:
                        missed = int((now - self._next_t) / self._period)
                        self._next_t += missed * self._period
                        self._packet_counter += missed
                        self.packets_skipped += missed
                        for _ in range(missed):  # keep faults a function of the counter
                            self.faults.decide(self._data_rng, True)
                    while self._next_t <= now:
                        self._send(MID_MTDATA2, self.mtdata2(self._next_t, self._packet_counter))
                        self.packets_sent += 1
                        self._packet_counter += 1
                        self._next_t += self._period
            wait = 0.02
            if self._state == "measurement":
                wait = min(wait, self.clock.real_seconds(self._next_t - self.clock.now()))
            elif self._state == "wakeup":
                wait = min(wait, self.clock.real_seconds(self._wakeup_deadline - self.clock.now()))
            master = self._master
            if master is None:
                continue
            try:
                ready, _, _ = select.select([master], [], [], wait)
            except (OSError, ValueError):
                continue
            if not ready:
                continue
            try:
                chunk = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                if exc.errno == errno.EIO:
                    continue
                raise
            now = self.clock.now()
            with self._lock:
                for req in self.parser.feed(chunk):
                    self._handle(req, now)
