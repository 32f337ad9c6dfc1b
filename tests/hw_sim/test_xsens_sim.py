"""The simulated Xsens tracker (Xbus on a pty, through pyserial) and MVN streamer (UDP on 127.0.0.1)."""

from __future__ import annotations

import os
import socket
import struct
import time

import numpy as np
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from hw_sim.clock import SimClock
from hw_sim.errors import SimError
from hw_sim.faults import MvnFaults, XbusFaults
from hw_sim.mvn_streamer import MvnStreamer, zxy_euler_deg
from hw_sim.xbus_tracker import SimulatedXbusTracker, XbusRequestParser, xbus_message
from tests.hw_sim.pacing import assert_paced

# --- a minimal Xbus client, written from the protocol document alone --------------------------


def frame(mid: int, data: bytes = b"") -> bytes:
    body = bytes([0xFF, mid, len(data)]) + data
    return b"\xfa" + body + bytes([(-sum(body)) & 0xFF])


class XbusClient:
    """Reads whole messages off the line; counts what it had to skip."""

    def __init__(self, port: str) -> None:
        self.ser = serial.Serial(port, 115200, timeout=0.01)
        self.buf = bytearray()
        self.bad_checksums = 0
        self.skipped = 0

    def _parse(self) -> list[tuple[int, bytes, float]]:
        out = []
        while True:
            i = self.buf.find(0xFA)
            if i < 0:
                self.skipped += len(self.buf)
                self.buf.clear()
                return out
            self.skipped += i
            del self.buf[:i]
            if len(self.buf) < 5:
                return out
            n, head = self.buf[3], 4
            if n == 0xFF:
                if len(self.buf) < 7:
                    return out
                n, head = int.from_bytes(self.buf[4:6], "big"), 6
                if n > 2048:  # no message of this device is that long: a false preamble
                    self.skipped += 1
                    del self.buf[:1]
                    continue
            if len(self.buf) < head + n + 1:
                return out
            if sum(self.buf[1 : head + n + 1]) & 0xFF:
                self.bad_checksums += 1
                del self.buf[:1]
                continue
            out.append((self.buf[2], bytes(self.buf[head : head + n])))
            del self.buf[: head + n + 1]

    def read(self, duration_real_s: float, clock: SimClock | None = None):
        """Messages received within a real duration: [(mid, data, t_sim at reception)]."""
        out = []
        end = time.monotonic() + duration_real_s
        while time.monotonic() < end:
            chunk = self.ser.read(4096)
            if chunk:
                self.buf += chunk
                t = clock.now() if clock else 0.0
                out += [(mid, data, t) for mid, data in self._parse()]
        return out

    def request(self, mid: int, data: bytes = b"", reply=None, timeout: float = 1.0):
        """Send one message, return the first reply whose MID is in `reply` (default mid + 1)."""
        wanted = reply or (mid + 1,)
        self.ser.write(frame(mid, data))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m, d, _ in self.read(0.01):
                if m in wanted:
                    return m, d
        return None

    def close(self) -> None:
        self.ser.close()


def decode_mtdata2(data: bytes) -> dict[int, bytes]:
    out = {}
    i = 0
    while i + 3 <= len(data):
        xdi = int.from_bytes(data[i : i + 2], "big")
        size = data[i + 2]
        out[xdi] = data[i + 3 : i + 3 + size]
        i += 3 + size
    return out


def decode_values(payload: bytes, fmt: int) -> np.ndarray:
    if fmt == 0:
        return np.array(struct.unpack(f">{len(payload) // 4}f", payload))
    if fmt == 3:
        return np.array(struct.unpack(f">{len(payload) // 8}d", payload))
    if fmt == 1:
        return np.array(
            [int.from_bytes(payload[i : i + 4], "big", signed=True) / 2**20 for i in range(0, len(payload), 4)]
        )
    vals = []
    for i in range(0, len(payload), 6):
        frac = int.from_bytes(payload[i : i + 4], "big")
        whole = int.from_bytes(payload[i + 4 : i + 6], "big", signed=True)
        vals.append((whole * 2**32 + frac) / 2**32)
    return np.array(vals)


@pytest.fixture
def tracker():
    """tracker(**kwargs) -> (sim, client, clock); the client opens the port before power-up."""
    made = []

    def _make(speed: float = 10.0, start: bool = True, **kwargs):
        clock = kwargs.pop("clock", None) or SimClock(speed=speed)
        sim = SimulatedXbusTracker(clock=clock, **kwargs)
        client = XbusClient(sim.port)
        made.append((sim, client))
        if start:
            sim.start()
        return sim, client, clock

    yield _make
    for sim, client in made:
        client.close()
        sim.close()


def configured(tracker, config: bytes = b"", **kwargs):
    """A tracker acked at wake-up, optionally configured, put into measurement."""
    sim, client, clock = tracker(**kwargs)
    client.ser.write(frame(0x3F))
    if config:
        assert client.request(0xC0, config)[0] == 0xC1
    assert client.request(0x10) == (0x11, b"")
    return sim, client, clock


# --- the Xbus codec against the document's test vectors --------------------------------------


@pytest.mark.parametrize(
    ("mid", "hexbytes"),
    [
        (0x00, "FA FF 00 00 01"),
        (0x30, "FA FF 30 00 D1"),
        (0x10, "FA FF 10 00 F1"),
        (0x3E, "FA FF 3E 00 C3"),
        (0x3F, "FA FF 3F 00 C2"),
    ],
)
def test_xbus_encoder_matches_the_documented_vectors(mid, hexbytes):
    assert xbus_message(mid) == bytes.fromhex(hexbytes)
    assert frame(mid) == bytes.fromhex(hexbytes)


def test_extended_length_messages_round_trip():
    data = bytes(range(256)) * 2
    msg = xbus_message(0x36, data)
    assert msg[3] == 0xFF and int.from_bytes(msg[4:6], "big") == 512
    assert sum(msg[1:]) & 0xFF == 0
    (req,) = XbusRequestParser().feed(msg)
    assert req.data == data


@given(st.lists(st.tuples(st.binary(max_size=12), st.integers(0, 255), st.binary(max_size=300)), max_size=5))
def test_request_parser_recovers_messages_among_garbage_and_never_raises(parts):
    parser = XbusRequestParser()
    stream = b"".join(garbage.replace(b"\xfa", b"") + xbus_message(mid, data) for garbage, mid, data in parts)
    got = parser.feed(stream[: len(stream) // 2]) + parser.feed(stream[len(stream) // 2 :])
    assert [(r.mid, r.data) for r in got] == [(mid, data) for _, mid, data in parts]


@given(st.binary(max_size=600))
def test_request_parser_takes_arbitrary_bytes(data):
    parser = XbusRequestParser()
    for req in parser.feed(data):
        assert 0 <= req.mid <= 255


@given(
    st.lists(
        st.tuples(st.sampled_from([0x00, 0x10, 0x30, 0x3F, 0x40, 0xC0, 0x42, 0x77]), st.binary(max_size=24)), max_size=8
    )
)
def test_tracker_answers_any_request_sequence_with_well_formed_messages(requests):
    sim = SimulatedXbusTracker(clock=SimClock(speed=1.0))
    try:
        os.set_blocking(sim._slave, False)
        for mid, data in requests:
            sim._handle(XbusRequestParser().feed(frame(mid, data))[0], 0.0)
        out = b""
        while True:
            try:
                chunk = os.read(sim._slave, 65536)
            except BlockingIOError:
                break
            out += chunk
        replies = XbusRequestParser().feed(out)
        assert sum(len(xbus_message(r.mid, r.data)) for r in replies) == len(out)
        assert all(r.mid in (0x01, 0x11, 0x31, 0x3E, 0x41, 0x42, 0xC1) for r in replies)
    finally:
        sim.close()


# --- the Xbus tracker on its pty -------------------------------------------------------------


def test_port_is_a_serial_device_path_that_pyserial_opens(tracker):
    sim, client, _ = tracker(start=False)
    assert os.path.exists(sim.port) and os.path.realpath(sim.port) == sim.pty_path
    assert sim.pty_path.startswith("/dev/pts/")
    assert client.ser.is_open


def test_wakeup_at_power_up_and_ack_keeps_config_mode(tracker):
    sim, client, clock = tracker(speed=5.0)
    msgs = client.read(0.02)
    assert msgs[0][:2] == (0x3E, b"")
    client.ser.write(frame(0x3F))
    time.sleep(clock.real_seconds(1.0))
    assert sim.state == "config"
    assert [m for m, _, _ in client.read(0.05)] == []


def test_without_wakeup_ack_the_device_starts_measuring(tracker):
    sim, client, clock = tracker(speed=10.0)
    msgs = client.read(clock.real_seconds(1.0))
    assert msgs[0][0] == 0x3E and {m for m, _, _ in msgs[1:]} == {0x36}
    assert sim.state == "measurement"
    # GoToConfig always works and stops the stream.
    assert client.request(0x30) == (0x31, b"")
    client.read(0.02)
    assert [m for m, _, _ in client.read(0.05)] == []


def test_config_mode_commands_are_answered_per_the_protocol(tracker):
    sim, client, _ = tracker(device_id=0x0380_ABCD)
    client.ser.write(frame(0x3F))
    assert client.request(0x30) == (0x31, b"")
    assert client.request(0x00) == (0x01, bytes.fromhex("0380ABCD"))
    # The ack is the accepted configuration: unknown kinds left out, integer format bits
    # cleared, rates as the device will use them.
    req = bytes.fromhex("1020FFFF1061FFFF2012 0032ABC0 0064".replace(" ", ""))
    assert client.request(0xC0, req) == (0xC1, bytes.fromhex("1020FFFF1060FFFF20120032"))
    assert client.request(0xC0) == (0xC1, bytes.fromhex("1020FFFF1060FFFF20120032"))
    assert sim.packet_rate_hz == 50
    assert client.request(0xC0, b"\x10\x20\xff", reply=(0x42,)) == (0x42, b"\x21")
    assert client.request(0xC0, bytes.fromhex("20100320"), reply=(0x42,)) == (0x42, b"\x03")
    # A rate that does not divide 400 Hz is rounded to one that does.
    assert client.request(0xC0, bytes.fromhex("2010003C")) == (0xC1, bytes.fromhex("20100032"))
    assert client.request(0x77, reply=(0x42,)) == (0x42, b"\x04")


def test_reset_acks_then_wakes_up_again(tracker):
    sim, client, _ = tracker()
    client.ser.write(frame(0x3F))
    assert client.request(0x30) == (0x31, b"")
    client.ser.write(frame(0x40))
    mids = [m for m, _, _ in client.read(0.03)]
    assert mids[:2] == [0x41, 0x3E]
    client.ser.write(frame(0x3F))
    time.sleep(0.1)
    assert sim.state == "config"


def test_config_commands_in_measurement_get_an_error(tracker):
    _, client, _ = configured(tracker)
    assert client.request(0xC0, bytes.fromhex("20100064"), reply=(0x42,)) == (0x42, b"\x04")
    assert client.request(0x00)[1] == bytes.fromhex("03801234")  # ReqDID works in any mode
    assert client.request(0x10) == (0x11, b"")  # already measuring: acked, stream goes on
    counters = [int.from_bytes(decode_mtdata2(d)[0x1020], "big") for m, d, _ in client.read(0.05) if m == 0x36]
    assert counters and counters[0] > 5 and np.all(np.diff(counters) == 1)


@pytest.mark.parametrize("fmt", [0, 1, 2, 3])
def test_quaternion_in_each_number_format(tracker, fmt):
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q = q / np.linalg.norm(q)
    config = bytes.fromhex("1020FFFF1060FFFF") + (0x2010 | fmt).to_bytes(2, "big") + b"\x00\x64"
    _, client, clock = configured(tracker, config, orientation_source=lambda t: q)
    msgs = [d for m, d, _ in client.read(0.05, clock) if m == 0x36]
    assert msgs
    packets = decode_mtdata2(msgs[-1])
    assert list(packets) == [0x1020, 0x1060, 0x2010 | fmt]
    got = decode_values(packets[0x2010 | fmt], fmt)
    expected = {
        0: q.astype(np.float32).astype(float),
        3: q,
        1: np.rint(q * 2**20) / 2**20,
        2: np.rint(q * 2**32) / 2**32,
    }[fmt]
    assert np.array_equal(got, expected)
    assert len(packets[0x2010 | fmt]) == {0: 16, 1: 16, 2: 24, 3: 32}[fmt]


@pytest.mark.parametrize(
    ("frame_bits", "expected"), [(0x4, [0, 0.5**0.5, 0.5**0.5, 0]), (0x8, [0.5**0.5, 0, 0, -(0.5**0.5)])]
)
def test_quaternion_in_ned_and_nwu(tracker, frame_bits, expected):
    config = (0x2013 | frame_bits).to_bytes(2, "big") + b"\x00\x64"
    _, client, clock = configured(tracker, config)
    msgs = [d for m, d, _ in client.read(0.05, clock) if m == 0x36]
    q = decode_values(decode_mtdata2(msgs[-1])[0x2013 | frame_bits], 3)
    assert np.allclose(q, expected)
    # The identity in ENU, seen from NED / NWU: the world x axis maps as the frame says.
    w, x, y, z = q
    rot_x = [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)]
    assert np.allclose(rot_x, [0, 1, 0] if frame_bits == 0x4 else [0, -1, 0], atol=1e-12)


# speed ≤ 3: arrival times are read on the simulated clock, which multiplies a host's scheduling delay
@pytest.mark.parametrize(("rate", "speed"), [(100, 3.0), (400, 2.0)])
def test_mtdata2_rate_counter_and_sample_time_over_10_simulated_seconds(tracker, rate, speed):
    omega = 0.3  # rad/s about z

    def turning(t):
        return np.array([np.cos(omega * t / 2), 0.0, 0.0, np.sin(omega * t / 2)])

    config = bytes.fromhex("1020FFFF1060FFFF") + b"\x20\x13" + rate.to_bytes(2, "big")
    sim, client, clock = configured(tracker, config, speed=speed, orientation_source=turning)
    msgs = [(decode_mtdata2(d), t) for m, d, t in client.read(clock.real_seconds(11.5), clock) if m == 0x36]
    counters = np.array([int.from_bytes(p[0x1020], "big") for p, _ in msgs])
    ticks = np.array([int.from_bytes(p[0x1060], "big") for p, _ in msgs])
    t_rx = np.array([t for _, t in msgs])
    # A busy host may lose a message on the line; the counter still numbers them.
    steps = np.diff(counters)
    assert np.all(steps >= 1) and np.mean(steps == 1) > 0.98
    assert np.all(np.abs(np.diff(ticks) - steps * 10_000 / rate) <= 1)
    window = ticks < ticks[0] + 100_000
    assert abs(counters[window][-1] - counters[0] + 1 - 10 * rate) <= 1
    # Each message leaves after its sample time, within the simulator's bounded lag.
    t_dev = sim.power_on_time + ticks / 10_000
    assert_paced(t_dev, t_rx, speed, "MTData2")
    # Each quaternion is the source at the packet's own sample time.
    quats = np.array([decode_values(p[0x2013], 3) for p, _ in msgs])
    assert np.allclose(quats, np.array([turning(t) for t in t_dev]), atol=1e-4)


def test_drop_fault_leaves_counter_gaps_in_that_share(tracker):
    sim, client, clock = configured(tracker, faults=XbusFaults(seed=1, drop_probability=0.2), speed=25.0)
    msgs = [d for m, d, _ in client.read(clock.real_seconds(4.0)) if m == 0x36]
    counters = np.array([int.from_bytes(decode_mtdata2(d)[0x1020], "big") for d in msgs])
    lost = int(np.sum(np.diff(counters) - 1))
    assert np.all(np.diff(counters) >= 1) and lost > 0
    assert 0.15 < lost / (lost + len(counters)) < 0.25
    assert sim.packets_dropped >= lost


def test_garbage_and_bad_checksums_are_on_the_line_and_messages_survive(tracker):
    faults = XbusFaults(seed=2, garbage_probability=0.3, bad_checksum_probability=0.1)
    sim, client, clock = tracker(faults=faults, speed=5.0)
    client.ser.write(frame(0x3F))
    for _ in range(5):  # the ack itself may be the message that is spoilt
        if client.request(0x10, timeout=0.3):
            break
    msgs = [d for m, d, _ in client.read(clock.real_seconds(4.0)) if m == 0x36]
    assert client.skipped > 0 and client.bad_checksums > 0
    counters = np.array([int.from_bytes(decode_mtdata2(d)[0x1020], "big") for d in msgs])
    assert len(msgs) > 200
    lost = int(np.sum(np.diff(counters) - 1))
    # Garbage costs a message only when it hides a preamble; bad checksums lose theirs.
    assert 0.05 < lost / (lost + len(counters)) < 0.2


def test_vanishing_port_errors_then_comes_back_as_a_fresh_device(tracker):
    clock = SimClock(speed=10.0)
    faults = XbusFaults(vanishes=((1.0, 1.0),))
    sim, client, _ = tracker(clock=clock, faults=faults)
    client.ser.write(frame(0x3F))
    assert client.request(0x10) == (0x11, b"")
    with pytest.raises(serial.SerialException):
        client.read(clock.real_seconds(1.5 - clock.now()))
    assert not os.path.exists(sim.port)
    time.sleep(clock.real_seconds(2.1 - clock.now()))
    assert os.path.exists(sim.port)
    client.close()
    again = XbusClient(sim.port)
    try:
        msgs = []
        end = time.monotonic() + 5.0
        while not msgs and time.monotonic() < end:
            msgs = again.read(0.05, clock)
        # Without a WakeUpAck the re-powered device measures again (WakeUp was sent before
        # this client opened the port, as with a re-enumerated USB device), counting from
        # its new power-up.
        assert {m for m, _, _ in msgs} == {0x36}
        assert sim.power_on_time >= 2.0
        ticks = int.from_bytes(decode_mtdata2(msgs[0][1])[0x1060], "big")
        assert sim.power_on_time + ticks / 10_000 <= msgs[0][2]
    finally:
        again.close()


def xbus_drop_pattern(tracker, seed):
    faults = XbusFaults(seed=seed, drop_probability=0.3)
    _, client, clock = configured(tracker, faults=faults, speed=25.0)
    msgs = [d for m, d, _ in client.read(clock.real_seconds(3.0)) if m == 0x36]
    return [int.from_bytes(decode_mtdata2(d)[0x1020], "big") for d in msgs]


def test_same_seed_same_xbus_fault_pattern(tracker):
    a, b, c = (xbus_drop_pattern(tracker, s) for s in (7, 7, 8))
    # Compare the counters that survived over the range all three runs cover.
    lo, hi = max(a[0], b[0], c[0]), min(a[-1], b[-1], c[-1])
    assert hi - lo > 50
    a, b, c = ([k for k in run if lo <= k <= hi] for run in (a, b, c))
    assert 0.6 < len(a) / (hi - lo + 1) < 0.8 and a == b and a != c


def test_tracker_parameters_are_validated():
    with pytest.raises(SimError, match="rate_hz"):
        SimulatedXbusTracker(rate_hz=33)
    with pytest.raises(SimError, match="garbage_probability"):
        XbusFaults(garbage_probability=-0.1)


# --- MVN streaming over UDP -------------------------------------------------------------------

STANDARD_RIGHT_ARM = {(0x0503, 0x0801), (0x0802, 0x0901), (0x0902, 0x0A01)}


def pose_source(t: float):
    quats = {9: np.array([np.cos(t / 4), np.sin(t / 4), 0.0, 0.0]), 5: np.array([1.0, 0.0, 0.0, 0.0])}
    positions = {9: np.array([0.1, 0.2, 1.4 + 0.01 * t])}
    joints = {(0x0802, 0x0901): np.array([10.0, 20.0, 30.0 + t]), (0x0902, 0x0A01): np.array([45.0, 0.0, -10.0])}
    return quats, positions, joints


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.02)
    yield sock
    sock.close()


def receive(sock, duration_real_s: float, clock: SimClock | None = None):
    out = []
    end = time.monotonic() + duration_real_s
    while time.monotonic() < end:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        out.append((data, clock.now() if clock else 0.0))
    return out


def header(data: bytes) -> dict:
    fields = struct.unpack(">6sIBBIBBBBHH", data[:24])
    names = (
        "id",
        "sample",
        "datagram",
        "items",
        "time_code_ms",
        "character",
        "segments",
        "props",
        "fingers",
        "reserved",
        "payload_size",
    )
    return dict(zip(names, fields, strict=True))


def run_mvn(receiver, seconds: float, speed: float = 25.0, rate_hz: int = 100, **kwargs):
    clock = SimClock(speed=speed)
    streamer = MvnStreamer(pose_source, port=receiver.getsockname()[1], rate_hz=rate_hz, clock=clock, **kwargs)
    with streamer:
        got = receive(receiver, clock.real_seconds(seconds), clock)
    return streamer, got + receive(receiver, 0.05, clock)  # what was in flight at the stop


def test_mvn_datagrams_have_correct_headers_and_payloads(receiver):
    streamer, got = run_mvn(receiver, 1.0, character_id=3)
    by_type = {b"MXTP02": [], b"MXTP20": []}
    for data, _ in got:
        h = header(data)
        by_type[h["id"]].append((h, data[24:]))
        assert h["datagram"] == 0x80 and h["character"] == 3
        assert (h["segments"], h["props"], h["fingers"]) == (23, 0, 0)
        assert h["payload_size"] == len(data) - 24
        assert h["time_code_ms"] == h["sample"] * 10
    h, payload = by_type[b"MXTP02"][-1]
    assert h["items"] == 23 and len(payload) == 23 * 32
    segs = {}
    for i in range(23):
        sid, *vals = struct.unpack(">i3f4f", payload[32 * i : 32 * i + 32])
        segs[sid] = np.array(vals)
    assert sorted(segs) == list(range(1, 24))
    t = streamer.start_time + h["time_code_ms"] / 1000
    q9 = pose_source(t)[0][9]
    assert np.allclose(segs[9][3:], q9, atol=1e-6)
    assert np.allclose(segs[9][:3], [0.1, 0.2, 1.4 + 0.01 * t], atol=1e-5)
    assert np.allclose(segs[1], [0, 0, 0, 1, 0, 0, 0])
    h, payload = by_type[b"MXTP20"][-1]
    assert len(payload) == 20 * h["items"]
    joints = {}
    order = []
    for i in range(h["items"]):
        parent, child, *angles = struct.unpack(">II3f", payload[20 * i : 20 * i + 20])
        joints[(parent, child)] = np.array(angles)
        order.append((parent, child))
    assert h["items"] > 22 and STANDARD_RIGHT_ARM <= set(joints)
    t = streamer.start_time + h["time_code_ms"] / 1000
    assert np.allclose(joints[(0x0802, 0x0901)], [10, 20, 30 + t], atol=1e-4)
    assert np.allclose(joints[(0x0503, 0x0801)], 0.0)
    # Matching by position would pick the wrong joint: jRightShoulder is not the 8th-listed one.
    assert order.index((0x0802, 0x0901)) != 6
    # The ergonomic T8 -> right upper arm joint follows the segments.
    assert np.allclose(joints[(0x0500, 0x0900)], zxy_euler_deg(pose_source(t)[0][9]), atol=1e-3)


# speed ≤ 3: arrival times are read on the simulated clock, which multiplies a host's scheduling delay
@pytest.mark.parametrize(("rate", "speed"), [(60, 3.0), (100, 3.0), (240, 2.0)])
def test_mvn_rate_within_1_percent_over_10_simulated_seconds(receiver, rate, speed):
    streamer, got = run_mvn(receiver, 11.5, speed=speed, rate_hz=rate)
    samples = [(header(d)["sample"], header(d)["time_code_ms"], t) for d, t in got if d[:6] == b"MXTP02"]
    counters = np.array([c for c, _, _ in samples])
    codes = np.array([ms for _, ms, _ in samples])
    t_rx = np.array([t for _, _, t in samples])
    # UDP may lose a datagram on a busy host; the sample counter still numbers the samples.
    assert np.all(np.diff(counters) >= 1) and len(counters) >= 0.95 * (counters[-1] + 1)
    assert np.all(np.abs(codes - counters * 1000 / rate) <= 0.5)
    assert counters[-1] + 1 >= 10 * rate  # ten simulated seconds of samples, numbered from 0
    # Each sample leaves after its own time (sample k is taken at stream_t0 + k / rate), within the bounded lag.
    assert_paced(streamer.stream_t0 + counters / rate, t_rx, speed, "MVN")


def test_mvn_split_spreads_a_sample_over_numbered_datagrams(receiver):
    _, got = run_mvn(receiver, 0.5, faults=MvnFaults(split_into=3))
    per_sample: dict[tuple[bytes, int], list[dict]] = {}
    for data, _ in got:
        h = header(data)
        per_sample.setdefault((h["id"], h["sample"]), []).append(h)
    complete = [hs for hs in per_sample.values() if len(hs) == 3]
    assert len(complete) >= len(per_sample) - 2
    for hs in complete:
        assert [h["datagram"] for h in hs] == [0, 1, 0x82]
    assert sum(h["items"] for h in complete[0] if h["id"] == b"MXTP02") in (0, 23)
    assert any(sum(h["items"] for h in hs) == 23 for hs in complete)


def test_mvn_drop_truncate_and_late_faults(receiver):
    faults = MvnFaults(seed=5, drop_probability=0.1, truncate_probability=0.1, late_probability=0.1)
    streamer, got = run_mvn(receiver, 4.0, faults=faults)
    truncated = [d for d, _ in got if len(d) < 24 or header(d)["payload_size"] != len(d) - 24]
    whole = [header(d) for d, _ in got if len(d) >= 24 and header(d)["payload_size"] == len(d) - 24]
    keys = [(h["sample"], h["id"]) for h in whole]
    assert len(truncated) == streamer.datagrams_truncated
    assert 0.05 < len(truncated) / len(got) < 0.15
    samples = [k[0] for k in keys]
    assert any(b < a for a, b in zip(samples, samples[1:], strict=False))  # reordered
    expected = 2 * streamer.samples_sent
    assert 0.85 < len(got) / expected < 0.95  # about 10 % lost


def mvn_pattern(receiver, seed):
    faults = MvnFaults(seed=seed, drop_probability=0.2)
    _, got = run_mvn(receiver, 2.0, faults=faults)
    return [(header(d)["sample"], d[:6]) for d, _ in got if header(d)["sample"] < 100]


def test_same_seed_same_mvn_fault_pattern(receiver):
    a, b, c = (mvn_pattern(receiver, s) for s in (3, 3, 4))
    assert 120 < len(a) < 200 and a == b and a != c


def test_a_failing_pose_source_is_reported_at_stop(receiver):
    def broken(t):
        raise ValueError("no pose")

    streamer = MvnStreamer(broken, port=receiver.getsockname()[1])
    streamer.start()
    time.sleep(0.05)
    with pytest.raises(SimError, match="no pose"):
        streamer.close()


def test_mvn_parameters_are_validated():
    with pytest.raises(SimError, match="rate_hz"):
        MvnStreamer(pose_source, rate_hz=120)
    with pytest.raises(SimError, match="split_into"):
        MvnFaults(split_into=0)
