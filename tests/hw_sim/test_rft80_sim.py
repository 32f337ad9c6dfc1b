"""The simulated RFT80 driven through a virtual CAN bus by a minimal client written here."""

from __future__ import annotations

import itertools
import socket
import threading
import time
import uuid

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hw_sim.clock import SimClock
from hw_sim.errors import SimError
from hw_sim.faults import Rft80Faults
from hw_sim.rft80 import SimulatedRft80, SimulatedRft80Bus
from tests.hw_sim.pacing import assert_on_grid, assert_paced

# --- a minimal client, written from the protocol document alone ------------------------------


def decode_pair(tx1: bytes, tx2: bytes) -> tuple[np.ndarray, int]:
    """(raw counts (6,), OVL) of a TX1/TX2 F/T pair."""
    body = tx1[1:8] + tx2[0:5]
    raw = np.array([int.from_bytes(body[i : i + 2], "big", signed=True) for i in range(0, 12, 2)])
    return raw, tx2[5]


class Client:
    def __init__(self, channel: str, command_id: int = 0x64) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.command_id = command_id

    def send(self, cmd: int, *params: int, command_id: int | None = None) -> None:
        data = bytes([cmd, *params]).ljust(8, b"\0")
        self.bus.send(
            can.Message(
                arbitration_id=self.command_id if command_id is None else command_id,
                data=data,
                is_extended_id=False,
            )
        )

    def collect(self, duration_real_s: float, clock: SimClock | None = None):
        """All frames received within a real duration: [(t_sim or None, msg)]."""
        out = []
        end = time.monotonic() + duration_real_s
        while (left := end - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is not None:
                out.append((clock.now() if clock else None, msg))
        return out

    def request(self, cmd: int, *params: int, timeout: float = 1.0, **kw):
        """The [TX1, TX2] answer to a command (skipping stream frames), or [] if none."""
        self.send(cmd, *params, **kw)
        out = []
        end = time.monotonic() + timeout
        while len(out) < 2 and (left := end - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is None:
                continue
            if not out and msg.dlc >= 1 and msg.data[0] == cmd and cmd != 0x0B:
                out.append(msg)
            elif out:
                out.append(msg)
        return out

    def close(self) -> None:
        self.bus.shutdown()


@pytest.fixture
def channel() -> str:
    return f"rft-{uuid.uuid4().hex}"


@pytest.fixture
def make():
    """make(**kwargs) -> (sensor, client, clock) on a fresh channel; all shut down afterwards."""
    made = []

    def _make(speed: float = 20.0, **kwargs):
        channel = f"rft-{uuid.uuid4().hex}"
        clock = kwargs.pop("clock", None) or SimClock(speed=speed)
        bus = can.Bus(interface="virtual", channel=channel)
        sensor = SimulatedRft80(bus, clock=clock, **kwargs)
        client = Client(channel, kwargs.get("command_id", 0x64))
        sensor.start()
        made.append((sensor, bus, client))
        return sensor, client, clock

    yield _make
    for sensor, bus, client in made:
        sensor.stop()
        bus.shutdown()
        client.close()


def const(w):
    w = np.asarray(w, dtype=float)
    return lambda t: w


def time_coded(t: float) -> np.ndarray:
    """A load that says when it was sampled: t = Fx counts / 500 + Tz counts / 10000."""
    whole = np.floor(t)
    return np.array([whole * 10.0, 0.0, 0.0, 0.0, 0.0, (t - whole) * 10.0])


def decode_time(raw: np.ndarray) -> float:
    return raw[0] / 500.0 + raw[5] / 10000.0


def pairs(frames, tx1=0x01, tx2=0x02):
    """Complete TX1-then-TX2 pairs from received frames: [(t_sim, raw, ovl, cmd)]."""
    out = []
    pending = None
    for t, msg in frames:
        if msg.arbitration_id == tx1 and msg.dlc == 8:
            pending = bytes(msg.data)
        elif msg.arbitration_id == tx2 and msg.dlc == 8 and pending is not None:
            raw, ovl = decode_pair(pending, bytes(msg.data))
            out.append((t, raw, ovl, pending[0]))
            pending = None
        else:
            pending = None
    return out


# --- the shared clock ------------------------------------------------------------------------


def test_sim_clock_runs_at_its_speed_and_sleeps_in_simulated_time():
    clock = SimClock(speed=10.0, start=100.0)
    t0, r0 = clock.now(), time.monotonic()
    assert 100.0 <= t0 < 100.5
    assert clock.sleep_until(t0 + 1.0)
    elapsed_real = time.monotonic() - r0
    assert clock.now() >= t0 + 1.0 and 0.09 <= elapsed_real < 0.5
    assert abs(clock.monotonic_ns() / 1e9 - clock.now()) < 0.05
    assert clock.sleep(-1.0)  # the past is already reached
    stop = threading.Event()
    stop.set()
    assert clock.sleep(100.0, stop) is False


def test_sim_clock_is_monotonic_across_threads():
    clock = SimClock(speed=50.0)
    seen: list[list[float]] = [[] for _ in range(4)]

    def sample(out):
        for _ in range(2000):
            out.append(clock.now())

    threads = [threading.Thread(target=sample, args=(out,)) for out in seen]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert all(np.all(np.diff(out) >= 0) for out in seen)


@pytest.mark.parametrize("speed", [0.0, -1.0, float("inf"), float("nan")])
def test_sim_clock_refuses_a_bad_speed(speed):
    with pytest.raises(SimError, match="speed"):
        SimClock(speed=speed)


# --- commands --------------------------------------------------------------------------------


@pytest.mark.parametrize(("cmd", "text"), [(0x01, b"RFT80-6A01"), (0x02, b"SN-0042"), (0x03, b"FW 1.8")])
def test_identity_fields_are_15_ascii_bytes_over_tx1_then_tx2(make, cmd, text):
    _, client, _ = make(model_name="RFT80-6A01", serial="SN-0042", firmware="FW 1.8")
    tx1, tx2 = client.request(cmd)
    assert (tx1.arbitration_id, tx2.arbitration_id) == (0x01, 0x02)
    assert tx1.dlc == tx2.dlc == 8 and not tx1.is_extended_id
    payload = bytes(tx1.data) + bytes(tx2.data)
    assert payload[0] == cmd
    assert payload[1:16] == text.ljust(15, b" ")


def test_new_ids_are_pending_until_power_cycle(make):
    sensor, client, _ = make()
    tx1, tx2 = client.request(0x05)
    assert bytes(tx1.data) + bytes(tx2.data) == bytes([0x05, 0x64, 1, 2, 0x64, 1, 2]).ljust(16, b"\0")
    tx1, _ = client.request(0x04, 0xF0, 0xF1, 0xF2)
    assert bytes(tx1.data[:3]) == bytes([0x04, 1, 0])
    tx1, _ = client.request(0x05)
    assert bytes(tx1.data[:7]) == bytes([0x05, 0x64, 1, 2, 0xF0, 0xF1, 0xF2])
    # Still the old addresses until the power cycle.
    assert [m.arbitration_id for m in client.request(0x01)] == [0x01, 0x02]
    sensor.power_cycle()
    assert client.request(0x01, timeout=0.2) == []
    tx1, tx2 = client.request(0x05, command_id=0xF0)
    assert (tx1.arbitration_id, tx2.arbitration_id) == (0xF1, 0xF2)
    assert bytes(tx1.data[:7]) == bytes([0x05, 0xF0, 0xF1, 0xF2, 0xF0, 0xF1, 0xF2])


@pytest.mark.parametrize("ids", [(0x10, 0x10, 0x11), (0, 1, 2), (0x20, 0x21, 0x20)])
def test_invalid_ids_are_refused_with_error_2(make, ids):
    sensor, client, _ = make()
    tx1, _ = client.request(0x04, *ids)
    assert bytes(tx1.data[:3]) == bytes([0x04, 0, 2])
    assert sensor.pending_ids == sensor.ids


def test_filter_set_read_and_range_errors(make):
    _, client, _ = make()
    assert bytes(client.request(0x09)[0].data[:3]) == bytes([0x09, 0, 0])
    assert bytes(client.request(0x08, 1, 10)[0].data[:3]) == bytes([0x08, 1, 0])
    assert bytes(client.request(0x09)[0].data[:3]) == bytes([0x09, 1, 10])
    assert bytes(client.request(0x08, 1, 15)[0].data[:3]) == bytes([0x08, 0, 2])
    assert bytes(client.request(0x08, 2, 1)[0].data[:3]) == bytes([0x08, 0, 2])
    assert bytes(client.request(0x09)[0].data[:3]) == bytes([0x09, 1, 10])


def test_output_rate_set_read_and_range_error(make):
    sensor, client, _ = make()
    assert bytes(client.request(0x10)[0].data[:2]) == bytes([0x10, 0])
    assert bytes(client.request(0x0F, 8)[0].data[:3]) == bytes([0x0F, 1, 0])
    assert bytes(client.request(0x10)[0].data[:2]) == bytes([0x10, 8])
    assert bytes(client.request(0x0F, 9)[0].data[:3]) == bytes([0x0F, 0, 2])
    assert sensor.rate_hz == 1000.0


@pytest.mark.parametrize("cmd", [0x00, 0x06, 0x07, 0x0D, 0x13, 0xFF])
def test_unsupported_commands_answer_error_1(make, cmd):
    _, client, _ = make()
    tx1, tx2 = client.request(cmd)
    assert bytes(tx1.data[:3]) == bytes([cmd, 0, 1])
    assert tx2.arbitration_id == 0x02


def test_eeprom_failure_gives_error_3(make):
    sensor, client, _ = make(faults=Rft80Faults(eeprom_failure=True))
    for cmd, params in ((0x04, (5, 6, 7)), (0x08, (1, 3)), (0x0F, (2,))):
        assert bytes(client.request(cmd, *params)[0].data[:3]) == bytes([cmd, 0, 3])
    assert sensor.rate_hz == 200.0 and sensor.filter_cutoff_hz is None


def test_read_once_quantises_and_saturates_big_endian(make):
    load = [12.345, -7.5, 700.0, 0.1234, -19.9999, -40.0]
    _, client, _ = make(wrench_source=const(load))
    tx1, tx2 = client.request(0x0A)
    assert tx1.data[0] == 0x0A
    raw, ovl = decode_pair(bytes(tx1.data), bytes(tx2.data))
    # force x50, torque x1000, rounded, saturated to int16
    assert raw.tolist() == [617, -375, 32767, 123, -20000, -32768]
    assert ovl == 0b001001  # Fz 700 N > 480 N, Tz 40 N·m > 24 N·m
    assert bytes(tx1.data[1:3]) == (617).to_bytes(2, "big")
    assert bytes(tx2.data[6:8]) == b"\0\0"


def test_bias_zeroes_the_current_reading_and_clear_restores_it(make):
    load = [10.0, -5.0, 3.0, 0.2, -0.1, 0.05]
    sensor, client, _ = make(wrench_source=const(load))
    raw, _ = decode_pair(*(bytes(m.data) for m in client.request(0x0A)))
    assert raw.tolist() == [500, -250, 150, 200, -100, 50]
    assert client.request(0x11, 1, timeout=0.2) == []  # no response
    raw, _ = decode_pair(*(bytes(m.data) for m in client.request(0x0A)))
    assert raw.tolist() == [0] * 6
    client.request(0x11, 0, timeout=0.2)
    raw, _ = decode_pair(*(bytes(m.data) for m in client.request(0x0A)))
    assert raw.tolist() == [500, -250, 150, 200, -100, 50]
    client.request(0x11, 1, timeout=0.1)
    sensor.power_cycle()  # bias does not survive a power cycle
    raw, _ = decode_pair(*(bytes(m.data) for m in client.request(0x0A)))
    assert raw.tolist() == [500, -250, 150, 200, -100, 50]


def test_overload_counts_count_entries_per_axis_and_saturate_at_255(make):
    calls = itertools.count()

    def toggling(t):
        over = next(calls) % 2 == 1
        return np.array([500.0 if over else 0.0, 0, 0, 0, 0, 30.0 if over else 0.0])

    sensor, client, clock = make(speed=5.0, wrench_source=toggling)
    for _ in range(3):
        client.request(0x0A)
    tx1, _ = client.request(0x12)
    assert bytes(tx1.data[:7]) == bytes([0x12, 1, 0, 0, 0, 0, 1])
    client.request(0x0F, 8)
    client.send(0x0B)
    frames = []
    end = time.monotonic() + 30.0
    while min(sensor.overload_counts[0], sensor.overload_counts[5]) < 255 and time.monotonic() < end:  # > 255 entries
        frames += client.collect(0.02, clock)
    client.send(0x0C)
    ovls = {ovl for *_, ovl, _cmd in pairs(frames)}
    assert ovls == {0, 0b100001}
    client.collect(0.05)
    tx1, _ = client.request(0x12)
    assert bytes(tx1.data[:7]) == bytes([0x12, 255, 0, 0, 0, 0, 255])


# --- streaming -------------------------------------------------------------------------------


# Speeds ≤ 3: an arrival time is read on the simulated clock, so a host's scheduling delay is multiplied by the
# speed (10 ms late at 20× is 0.2 simulated seconds, 2 % of the window); at 3× it stays well inside 1 %.
@pytest.mark.parametrize(
    ("param", "rate_hz", "speed"), [(3, 50.0, 3.0), (0, 200.0, 3.0), (6, 333.0, 3.0), (8, 1000.0, 2.0)]
)
def test_stream_rate_within_1_percent_over_10_simulated_seconds(make, param, rate_hz, speed):
    sensor, client, clock = make(speed=speed, wrench_source=time_coded)
    assert bytes(client.request(0x0F, param)[0].data[:3]) == bytes([0x0F, 1, 0])
    client.send(0x0B)
    frames = client.collect(clock.real_seconds(11.5), clock)  # 1.5 s of slack for a loaded host
    frames += stop_and_drain(client, sensor, clock)
    got = pairs(frames)
    assert {cmd for *_, cmd in got} == {0x0B}
    t_rx = np.array([t for t, *_ in got])
    t_dev = np.array([decode_time(raw) for _, raw, _, _ in got])
    # Every sample the simulator sent arrived (the stop may cut the last pair), and it ran ≥ 10 simulated s.
    missed = sensor.stats.missed_ticks  # samples a starved simulator gave up, as a real device's are lost
    assert sensor.stats.samples - 1 <= len(got) <= sensor.stats.samples
    assert sensor.stats.samples + missed >= 0.99 * 10.0 * rate_hz
    # The device's own sample instants are 1/rate apart (to the 0.1 ms of the encoding), except where samples
    # were given up; each arrives after its sample time, within the simulator's bounded lag.
    assert_on_grid(t_dev, rate_hz, missed, "RFT80 stream")
    assert_paced(t_dev, t_rx, speed, "RFT80 stream")


def test_stop_ends_the_stream_without_response_and_only_stop_and_bias_work_while_streaming(make):
    _, client, clock = make(speed=10.0, wrench_source=const([1.0, 2, 3, 0, 0, 0]))
    client.send(0x0B)
    client.collect(0.05)
    client.send(0x01)  # ignored while streaming
    client.send(0x0F, 8)  # ignored while streaming
    client.send(0x11, 1)  # accepted: the stream drops to zero
    frames = []
    end = time.monotonic() + 5.0
    while time.monotonic() < end and not ((got := pairs(frames)) and got[-1][1].tolist() == [0] * 6):
        frames += client.collect(0.05, clock)
    assert {bytes(m.data)[0] for _, m in frames if m.arbitration_id == 0x01} == {0x0B}
    assert pairs(frames)[-1][1].tolist() == [0] * 6
    client.send(0x0C)
    drain(client)
    assert client.collect(0.1) == []
    assert bytes(client.request(0x10)[0].data[:2]) == bytes([0x10, 0])  # the 0x0F was ignored


def test_low_pass_filter_is_first_order_at_the_configured_cutoff():
    step_at = [float("inf")]

    def step(t):
        return np.array([100.0 if t >= step_at[0] else 0.0, 0, 0, 0, 0, 0])

    # The simulator driven on its own timeline (no thread): a starved thread would skip samples, and the
    # ratio of consecutive errors is the filter's only between consecutive samples.
    sensor = SimulatedRft80(None, wrench_source=step, clock=SimClock())
    for request in ((0x08, 1, 10), (0x0F, 5), (0x0B,)):  # 10 Hz low-pass, 200 Hz, start (replies unread)
        sensor.handle_request(bytes(request).ljust(8, b"\0"), 0.0)
    step_at[0] = 0.1
    out = [(k * 0.001, frame) for k in range(1, 601) for frame in sensor.poll(k * 0.001)]
    frames = [(t, can.Message(arbitration_id=arb, data=data, is_extended_id=False)) for t, (arb, data) in out]
    fx = np.array([raw[0] / 50.0 for _, raw, _, _ in pairs(frames)])
    assert fx[0] == 0.0 and 99.0 < fx[-1] <= 100.0
    err = 100.0 - fx
    rising = (err > 10.0) & (err < 100.0)
    ratios = err[1:][rising[1:] & rising[:-1]] / err[:-1][rising[1:] & rising[:-1]]
    assert len(ratios) > 5
    assert np.allclose(ratios, np.exp(-2 * np.pi * 10.0 / 200.0), atol=0.01)


def test_three_sensors_share_one_bus(channel):
    clock = SimClock(speed=3.0)
    bus = can.Bus(interface="virtual", channel=channel)
    sim = SimulatedRft80Bus.lab(bus, [const([i + 1.0, 0, 0, 0, 0, 0]) for i in range(3)], clock)
    client = Client(channel)
    try:
        sim.start()
        for i, (cmd_id, tx1_id, tx2_id) in enumerate(((0xF0, 0xF1, 0xF2), (0xF8, 0xF9, 0xFA), (0xE6, 0xE7, 0xE8))):
            tx1, tx2 = client.request(0x0A, command_id=cmd_id)
            assert (tx1.arbitration_id, tx2.arbitration_id) == (tx1_id, tx2_id)
            assert decode_pair(bytes(tx1.data), bytes(tx2.data))[0][0] == 50 * (i + 1)
        for cmd_id in (0xF0, 0xF8, 0xE6):
            client.send(0x0B, command_id=cmd_id)
        frames = client.collect(clock.real_seconds(2.0), clock)
        for cmd_id in (0xF0, 0xF8, 0xE6):
            client.send(0x0C, command_id=cmd_id)
        frames += drain(client, clock)
        for sensor, (tx1_id, tx2_id) in zip(sim.sensors, ((0xF1, 0xF2), (0xF9, 0xFA), (0xE7, 0xE8)), strict=True):
            n = len(pairs(frames, tx1_id, tx2_id))
            assert (
                sensor.stats.samples - 1 <= n <= sensor.stats.samples
            )  # all reached the client (the stop may cut one)
            assert n >= 100  # each streamed (for how long depends on when a loaded host let it see start/stop)
    finally:
        sim.stop()
        bus.shutdown()
        client.close()


def test_sensor_of_a_shared_bus_cannot_be_started_alone(channel):
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        sim = SimulatedRft80Bus.lab(bus, [None])
        with pytest.raises(SimError, match="SimulatedRft80Bus"):
            sim.sensors[0].start()
        with pytest.raises(SimError, match="command IDs"):
            SimulatedRft80Bus(bus, [SimulatedRft80(None), SimulatedRft80(None)])
    finally:
        bus.shutdown()


# --- faults ----------------------------------------------------------------------------------


def stream_frames(make, faults, samples=1000, speed=20.0, source=time_coded):
    """A stream of at least `samples` samples (however long a loaded host takes), stopped, drained."""
    sensor, client, clock = make(speed=speed, wrench_source=source, faults=faults)
    client.send(0x0B)
    frames = []
    deadline = time.monotonic() + 60.0
    while sensor.stats.samples < samples and time.monotonic() < deadline:
        frames += client.collect(0.02, clock)
    return sensor, frames + stop_and_drain(client, sensor, clock)


def stop_and_drain(client, sensor, clock):
    """Stop the stream; what was still sent and in flight (a starved simulator sees the stop late)."""
    client.send(0x0C)
    frames = []
    deadline = time.monotonic() + 30.0
    while sensor.streaming and time.monotonic() < deadline:
        frames += client.collect(0.02, clock)
    return frames + drain(client, clock)


def assert_share(k: int, n: int, p: float, what: str) -> None:
    """k of n events drawn with probability p each: within 4 binomial standard deviations (a seeded draw
    is fixed, but which samples a loaded host lets the simulator take is not)."""
    assert n >= 500, f"{what}: only {n} draws"
    assert abs(k - p * n) <= 4 * (n * p * (1 - p)) ** 0.5 + 1, f"{what}: {k} of {n}, expected {p:.0%}"


def drain(client, clock=None):
    """What was still in flight at a stop: everything until the bus has been quiet 0.1 s."""
    out = []
    while batch := client.collect(0.1, clock):
        out += batch
    return out


def test_drop_probability_loses_that_share_of_frames(make):
    sensor, frames = stream_frames(make, Rft80Faults(seed=3, drop_probability=0.2))
    expected = 2 * sensor.stats.samples
    assert_share(expected - len(frames), expected, 0.2, "dropped frames")
    assert sensor.stats.frames_dropped == expected - len(frames)


def test_swap_sends_tx2_before_tx1(make):
    _, frames = stream_frames(make, Rft80Faults(seed=4, swap_probability=0.3))
    ids = [m.arbitration_id for _, m in frames]
    firsts = ids[0::2]
    assert_share(firsts.count(0x02), len(firsts), 0.3, "swapped pairs")
    assert all(a != b for a, b in zip(ids[0::2], ids[1::2], strict=False))


def test_wrong_dlc_frames_are_short(make):
    sensor, frames = stream_frames(make, Rft80Faults(seed=5, wrong_dlc_probability=0.1))
    short = [m for _, m in frames if m.dlc != 8]
    assert short and all(m.dlc == len(m.data) < 8 for m in short)
    assert len(short) == sensor.stats.frames_wrong_dlc
    assert_share(len(short), sensor.stats.samples, 0.1, "short frames")


def test_orphan_tx2_is_a_tx2_without_its_tx1(make):
    sensor, frames = stream_frames(make, Rft80Faults(seed=6, orphan_tx2_probability=0.25))
    ids = [m.arbitration_id for _, m in frames]
    orphans = sum(1 for i, a in enumerate(ids) if a == 0x02 and (i == 0 or ids[i - 1] != 0x01))
    assert orphans == sensor.stats.orphan_tx2
    assert_share(orphans, sensor.stats.samples, 0.25, "orphan TX2")


def test_silence_is_a_gap_in_the_stream_then_it_resumes(make):
    # the silence 3 simulated seconds in (0.6 s real at 5×): set-up on a loaded host takes a while
    clock = SimClock(speed=5.0)
    faults = Rft80Faults(silences=((3.0, 0.5),))
    sensor, client, _ = make(clock=clock, wrench_source=time_coded, faults=faults)
    client.send(0x0B)
    assert clock.now() < 2.5, "set-up took longer than the test allows for"
    frames = client.collect(clock.real_seconds(4.2 - clock.now()), clock)
    deadline = time.monotonic() + 30.0  # a starved simulator comes out of the silence when the host lets it
    while not any(decode_time(raw) > 3.7 for _, raw, _, _ in pairs(frames)) and time.monotonic() < deadline:
        frames += client.collect(0.05, clock)
    t_dev = np.array([decode_time(raw) for _, raw, _, _ in pairs(frames)])
    assert not np.any((t_dev >= 3.0) & (t_dev < 3.5))
    assert np.any(t_dev < 3.0) and np.any(t_dev > 3.6)
    assert 0.5 <= np.max(np.diff(t_dev)) < 0.6 or sensor.stats.missed_ticks  # the samples before it all came
    client.send(0x0C)
    assert sensor.stats.power_cycles == 0


def test_silence_with_reboot_comes_back_idle_without_bias_and_with_new_ids(make):
    clock = SimClock(speed=5.0)
    faults = Rft80Faults(silences=((3.0, 0.5),), reboot_after_silence=True)
    load = const([10.0, 0, 0, 0, 0, 0])
    sensor, client, _ = make(clock=clock, wrench_source=load, faults=faults)
    client.request(0x04, 0x30, 0x31, 0x32)
    client.request(0x11, 1, timeout=0.0)
    client.send(0x0B)
    assert clock.now() < 2.5, "set-up took longer than the test allows for"
    frames = client.collect(clock.real_seconds(3.9 - clock.now()), clock)
    deadline = time.monotonic() + 20.0  # the simulator's thread sees the silence's end when the host lets it
    while sensor.stats.power_cycles == 0 and time.monotonic() < deadline:
        frames += client.collect(0.05, clock)
    assert frames and sensor.stats.power_cycles == 1 and not sensor.streaming
    drain(client)
    samples = sensor.stats.samples
    assert client.collect(0.1) == [] and sensor.stats.samples == samples  # idle after it
    tx1, tx2 = client.request(0x0A, command_id=0x30)
    assert (tx1.arbitration_id, tx2.arbitration_id) == (0x31, 0x32)
    assert decode_pair(bytes(tx1.data), bytes(tx2.data))[0][0] == 500  # the bias is gone


def test_a_short_silence_while_idle_still_reboots_once(make):
    clock = SimClock(speed=5.0)
    faults = Rft80Faults(silences=((0.5, 0.01),), reboot_after_silence=True)
    sensor, client, _ = make(clock=clock, faults=faults)
    client.request(0x04, 0x40, 0x41, 0x42)
    if clock.now() >= 0.5:
        pytest.skip("the host was too busy to set the IDs before the silence")
    time.sleep(clock.real_seconds(0.7 - clock.now()))
    assert sensor.stats.power_cycles == 1 and sensor.ids.command == 0x40
    assert [m.arbitration_id for m in client.request(0x01, command_id=0x40)] == [0x41, 0x42]


def test_forced_overload_sets_the_chosen_ovl_bits_in_its_interval(make):
    clock = SimClock(speed=20.0)
    faults = Rft80Faults(overloads=((0.5, 0.5),), overload_axes=0b010010)
    sensor, client, _ = make(clock=clock, wrench_source=time_coded, faults=faults)
    client.send(0x0B)
    frames = client.collect(clock.real_seconds(1.5 - clock.now()), clock)
    client.send(0x0C)
    got = pairs(frames + drain(client))
    over = [(raw, ovl) for _, raw, ovl, _ in got if ovl]
    assert over and {ovl for _, ovl in over} == {0b010010}
    assert all(raw[1] == 30000 and raw[4] == 30000 for raw, _ in over)  # 150 % of 400 N, 20 N·m
    # Exactly the samples taken inside the interval (Fx and Tz still carry the time).
    assert all(bool(ovl) == (0.5 <= decode_time(raw) < 1.0) for _, raw, ovl, _ in got)
    tx1, _ = client.request(0x12)
    assert bytes(tx1.data[:7]) == bytes([0x12, 0, 1, 0, 0, 1, 0])


def fault_pattern(seed):
    """The first 300 frames of a faulty stream, the simulator driven on its own timeline (no thread: the
    pattern is a function of the seed and the sample index alone, whatever the host's load)."""
    faults = Rft80Faults(
        seed=seed, drop_probability=0.1, swap_probability=0.1, wrong_dlc_probability=0.1, orphan_tx2_probability=0.1
    )
    sensor = SimulatedRft80(None, wrench_source=const([1.0, 2, 3, 4, 5, 6]), faults=faults, clock=SimClock())
    frames = sensor.handle_request(bytes([0x0B, 0, 0, 0, 0, 0, 0, 0]), 0.0)
    t = 0.0
    while len(frames) < 300:
        t += 0.001
        frames += sensor.poll(t)
    return [(int(arb), bytes(data)) for arb, data in frames][:300]


def test_same_seed_same_fault_pattern():
    a, b, c = fault_pattern(11), fault_pattern(11), fault_pattern(12)
    assert len(a) == 300 and a == b and a != c


def test_a_failing_wrench_source_is_reported_at_stop(make):
    def broken(t):
        raise ValueError("no physics today")

    sensor, client, _ = make(wrench_source=broken)
    client.send(0x0A)
    time.sleep(0.1)
    with pytest.raises(SimError, match="no physics today"):
        sensor.stop()


def test_fault_knobs_are_validated():
    with pytest.raises(SimError, match="drop_probability"):
        Rft80Faults(drop_probability=1.5)
    with pytest.raises(SimError, match="silences"):
        Rft80Faults(silences=((1.0, -1.0),))
    with pytest.raises(SimError, match="command_id"):
        SimulatedRft80(None, command_id=1, tx1_id=1, tx2_id=2)
    with pytest.raises(SimError, match="serial"):
        SimulatedRft80(None, serial="x" * 16)


@given(st.binary(min_size=0, max_size=8))
def test_any_request_bytes_are_answered_per_protocol_or_ignored(data):
    sensor = SimulatedRft80(None, wrench_source=const([1.0, 2, 3, 0.1, 0.2, 0.3]))
    frames = sensor.handle_request(data, 0.0)
    assert len(frames) in (0, 2)
    for arb_id, payload in frames:
        assert arb_id in (0x01, 0x02) and len(payload) == 8
    if frames:
        assert frames[0][1][0] == data[0]


@given(st.lists(st.tuples(st.integers(0, 0x14), st.binary(max_size=7)), max_size=12))
def test_any_command_sequence_keeps_the_protocol(requests):
    sensor = SimulatedRft80(None, wrench_source=const([1.0, 2, 3, 0.1, 0.2, 0.3]))
    t = 0.0
    for cmd, params in requests:
        t += 0.01
        was_streaming = sensor.streaming
        frames = sensor.handle_request(bytes([cmd]) + params, t) + sensor.poll(t)
        assert all(len(data) == 8 and arb in (1, 2) for arb, data in frames)
        assert len(frames) % 2 == 0
        if was_streaming and cmd not in (0x0C, 0x11):
            assert all(data[0] == 0x0B for arb, data in frames if arb == 1)
    assert sensor.stats.frames_dropped == 0


# --- other transports ------------------------------------------------------------------------


def _vcan0_available() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind(("vcan0",))
        s.close()
        return True
    except OSError:
        return False


@pytest.mark.socketcan
@pytest.mark.skipif(not _vcan0_available(), reason="needs a SocketCAN vcan0 interface")
def test_identity_over_socketcan_vcan0():
    sensor_bus = can.Bus(interface="socketcan", channel="vcan0")
    client_bus = can.Bus(interface="socketcan", channel="vcan0")
    sensor = SimulatedRft80(sensor_bus, clock=SimClock())
    try:
        sensor.start()
        client_bus.send(can.Message(arbitration_id=0x64, data=b"\x01" + bytes(7), is_extended_id=False))
        got = []
        end = time.monotonic() + 1.0
        while len(got) < 2 and time.monotonic() < end:
            msg = client_bus.recv(0.1)
            if msg is not None and msg.arbitration_id in (1, 2):
                got.append(msg)
        assert bytes(got[0].data[:11]) == b"\x01RFT80-6A01"
    finally:
        sensor.stop()
        sensor_bus.shutdown()
        client_bus.shutdown()


def _netns_available() -> bool:
    import importlib.util
    import shutil
    import subprocess

    if importlib.util.find_spec("msgpack") is None or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10)
    return probe.returncode == 0


NETNS_CLIENT = """
import can, sys, time
bus = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=43113, hop_limit=0)
end = time.monotonic() + 5.0
got = []
while time.monotonic() < end and len(got) < 2:
    bus.send(can.Message(arbitration_id=0xF8, data=b"\\x01" + bytes(7), is_extended_id=False))
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline and len(got) < 2:
        msg = bus.recv(0.05)
        if msg is not None and msg.arbitration_id in (0xF9, 0xFA):
            got.append(msg)
print(" ".join(f"{m.arbitration_id:X}:{bytes(m.data).hex()}" for m in got))
bus.shutdown()
"""


@pytest.mark.netns
@pytest.mark.skipif(not _netns_available(), reason="needs unshare -n and msgpack")
def test_sensors_answer_another_process_over_udp_multicast_in_a_private_namespace(tmp_path):
    import subprocess
    import sys

    client = tmp_path / "client.py"
    client.write_text(NETNS_CLIENT)
    script = (
        "ip link set lo up && ip route add 224.0.0.0/4 dev lo && "
        f"({sys.executable} -m hw_sim.rft80 --seconds 4 > {tmp_path}/sim.out 2>&1 &) && "
        f"sleep 1 && {sys.executable} {client}"
    )
    out = subprocess.run(["unshare", "-n", "sh", "-c", script], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    frames = out.stdout.split()
    assert [f.split(":")[0] for f in frames] == ["F9", "FA"]
    payload = bytes.fromhex(frames[0].split(":")[1] + frames[1].split(":")[1])
    assert payload[:11] == b"\x01RFT80-6A01"
