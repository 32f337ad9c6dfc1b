"""RFT80 codec (pure) and the bus driver against hand-built frames on python-can's virtual bus."""

from __future__ import annotations

import itertools
import os
import socket
import threading
import time

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.can_bus import open_bus
from daq.devices import rft80, rft80_codec
from daq.errors import CanFrameError, DaqError, DeviceError, DeviceTimeout

_channels = itertools.count()


def ft_frames(raw, ovl=0, cmd=0x0B):
    """Hand-built TX1/TX2 from the protocol table (independent of the codec under test)."""
    b = b"".join(int(v).to_bytes(2, "big", signed=True) for v in raw)
    return bytes([cmd]) + b[:7], b[7:] + bytes([ovl, 0, 0])


def test_encode_command_pads_to_eight_bytes() -> None:
    assert rft80_codec.encode_command(rft80_codec.CMD_START_FT) == bytes([0x0B, 0, 0, 0, 0, 0, 0, 0])
    assert rft80_codec.encode_command(rft80_codec.CMD_SET_IDS, 0xF0, 0xF1, 0xF2) == bytes(
        [4, 0xF0, 0xF1, 0xF2, 0, 0, 0, 0]
    )
    with pytest.raises(CanFrameError):
        rft80_codec.encode_command(0x08, 300)
    with pytest.raises(CanFrameError):
        rft80_codec.encode_command(0x08, *range(8))


def test_decode_ft_big_endian_split_tx_and_dividers() -> None:
    raw = [20000, -20000, 5, 16000, -32768, 32767]
    tx1, tx2 = ft_frames(raw, ovl=0b100001)
    wrench, ovl = rft80_codec.decode_ft(tx1, tx2)
    assert wrench.shape == (6,) and wrench.dtype == np.float64
    np.testing.assert_array_equal(wrench, [400.0, -400.0, 0.1, 16.0, -32.768, 32.767])
    assert ovl == 0b100001
    wrench2, _ = rft80_codec.decode_ft(tx1, tx2, force_divider=10.0, torque_divider=2000.0)
    np.testing.assert_array_equal(wrench2, [2000.0, -2000.0, 0.5, 8.0, -16.384, 16.3835])
    with pytest.raises(CanFrameError, match="byte 0"):
        rft80_codec.decode_ft(b"\x05" + tx1[1:], tx2)
    with pytest.raises(CanFrameError, match="8 bytes"):
        rft80_codec.decode_ft(tx1[:7], tx2)


def test_response_decoders() -> None:
    def resp(cmd, data):
        return rft80_codec.decode_response(bytes([cmd]) + (data + bytes(15))[:7], (data + bytes(15))[7:15])

    assert rft80_codec.decode_text(resp(1, b"RFT80-6A01")) == "RFT80-6A01"
    assert rft80_codec.decode_text(resp(2, b"SN-0123456789AB")) == "SN-0123456789AB"
    assert rft80_codec.decode_set_result(resp(4, bytes([1, 0]))) == (True, 0)
    assert rft80_codec.decode_set_result(resp(8, bytes([0, 2]))) == (False, 2)
    assert rft80_codec.decode_ids(resp(5, bytes([0x64, 1, 2, 0xF0, 0xF1, 0xF2]))) == ((0x64, 1, 2), (0xF0, 0xF1, 0xF2))
    assert rft80_codec.decode_filter(resp(9, bytes([1, 10]))) == (1, 10)
    assert rft80_codec.FILTER_CUTOFFS_HZ[10] == 10.0
    assert rft80_codec.decode_rate(resp(0x10, bytes([8]))) == 8 and rft80_codec.OUTPUT_RATES_HZ[8] == 1000.0
    assert rft80_codec.decode_overload_counts(resp(0x12, bytes([1, 2, 3, 4, 5, 255]))) == (1, 2, 3, 4, 5, 255)
    with pytest.raises(CanFrameError):
        rft80_codec.decode_ids(resp(9, b""))
    with pytest.raises(CanFrameError):
        rft80_codec.decode_response(bytes([0x77]) + bytes(7), bytes(8))
    assert rft80_codec.rate_parameter(1000) == 8 and rft80_codec.filter_parameter(None) == (0, 0)
    assert rft80_codec.filter_parameter(500) == (1, 1)
    with pytest.raises(DeviceError):
        rft80_codec.rate_parameter(999)


@given(st.lists(st.integers(-32768, 32767), min_size=6, max_size=6), st.integers(0, 0x3F))
def test_ft_round_trip(raw, ovl) -> None:
    tx1, tx2 = ft_frames(raw, ovl)
    got_raw, got_ovl = rft80_codec.decode_ft_raw(tx1, tx2)
    assert got_raw.tolist() == raw and got_ovl == ovl
    wrench, _ = rft80_codec.decode_ft(tx1, tx2)
    np.testing.assert_allclose(wrench * [50, 50, 50, 1000, 1000, 1000], raw, atol=1e-9)


@given(st.binary(max_size=12), st.binary(max_size=12))
def test_arbitrary_frames_raise_only_daq_errors(f1, f2) -> None:
    for fn in (rft80_codec.decode_ft, rft80_codec.decode_response):
        try:
            fn(f1, f2)
        except CanFrameError:
            pass


# --- the driver on the virtual bus, frames built by hand ---------------------------------------
SENSORS = [
    rft80.Rft80Sensor("clavicle", 0xF0, 0xF1, 0xF2),
    rft80.Rft80Sensor("upper_arm", 0xF8, 0xF9, 0xFA),
    rft80.Rft80Sensor("forearm", 0xE6, 0xE7, 0xE8),
]


class HandSensor:
    """A test-side peer answering requests with hand-built frames (no simulator)."""

    def __init__(self, bus, sensor, answers):
        self.bus, self.sensor, self.answers = bus, sensor, answers
        self.requests = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is None or msg.arbitration_id != self.sensor.command_id:
                continue
            self.requests.append(bytes(msg.data))
            reply = self.answers.get(msg.data[0])
            if reply is not None:
                data = bytes([msg.data[0]]) + (reply + bytes(15))[:15]
                self.send(self.sensor.tx1_id, data[:8])
                self.send(self.sensor.tx2_id, data[8:])

    def send(self, arb, data):
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def make_pair(interface="virtual", channel=None):
    channel = channel if channel is not None else f"rft-{os.getpid()}-{next(_channels)}"
    return can.Bus(interface=interface, channel=channel), can.Bus(interface=interface, channel=channel)


def wait_for(predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


@pytest.fixture
def buses():
    a, b = make_pair()
    yield a, b
    a.shutdown()
    b.shutdown()


def test_requests_and_errors(buses) -> None:
    host, dev = buses
    answers = {
        1: b"RFT80-6A01",
        2: b"SN123",
        3: b"1.82",
        5: bytes([0xF0, 0xF1, 0xF2, 0xF0, 0xF1, 0xF2]),
        8: bytes([0, 3]),
        9: bytes([1, 14]),
        0x0F: bytes([1, 0]),
        0x10: bytes([8]),
        0x12: bytes([0, 0, 7, 0, 0, 1]),
    }
    # replies within 2 s, not the lab's 0.2: the hand sensor's thread may wait that long on a loaded host
    with HandSensor(dev, SENSORS[0], answers) as hand, rft80.Rft80Bus(host, SENSORS[:1], reply_timeout_s=2.0) as rb:
        d = rb["clavicle"]
        assert d.identity() == {"model": "RFT80-6A01", "serial": "SN123", "firmware": "1.82"}
        assert d.read_ids() == ((0xF0, 0xF1, 0xF2), (0xF0, 0xF1, 0xF2))
        assert d.read_filter_cutoff_hz() == 1.0
        assert d.read_rate_hz() == 1000.0
        d.set_rate_hz(1000)
        assert hand.requests[-1] == bytes([0x0F, 8, 0, 0, 0, 0, 0, 0])
        assert d.read_overload_counts() == (0, 0, 7, 0, 0, 1)
        with pytest.raises(DeviceError, match="EEPROM"):
            d.set_filter(10)
        with pytest.raises(DeviceTimeout, match="0x04"):
            d.request(rft80_codec.CMD_SET_IDS, 1, 2, 3, timeout_s=0.05)
        d.set_bias()
        d.clear_bias()
        assert wait_for(lambda: hand.requests[-1][:2] == bytes([0x11, 0]))
        d.start_streaming()
        with pytest.raises(DeviceError, match="streaming"):
            d.read_rate_hz()


def test_three_sensors_routing_and_every_bad_frame_counted(buses) -> None:
    host, dev = buses
    got = []
    with rft80.Rft80Bus(host, SENSORS, sink=got.append, stale_timeout_s=5.0) as rb:
        rb.start_streaming()
        send = lambda arb, data: dev.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))  # noqa: E731
        expected = {s.name: [] for s in SENSORS}
        for k in range(50):
            for i, s in enumerate(SENSORS):
                raw = [k, -k, 100 * i, k * 3, -7, i]
                tx1, tx2 = ft_frames(raw, ovl=k % 64)
                send(s.tx1_id, tx1)
                send(s.tx2_id, tx2)
                expected[s.name].append(raw)
        s = SENSORS[1]
        tx1, tx2 = ft_frames([1, 2, 3, 4, 5, 6])
        send(s.tx2_id, tx2)  # TX2 without TX1
        send(s.tx1_id, tx1)
        send(s.tx1_id, tx1)  # repeated TX1 (the first is dropped)
        send(s.tx2_id, tx2)  # pairs with the second: a good sample
        expected[s.name].append([1, 2, 3, 4, 5, 6])
        send(s.tx1_id, tx1[:5])  # wrong DLC
        send(0x123, tx1)  # unknown ID (only without hardware filters; virtual filters in software)
        send(s.tx1_id, bytes([0x42]) + tx1[1:])
        send(s.tx2_id, tx2)  # unknown command byte
        assert wait_for(lambda: len(got) == 151 and rb["upper_arm"].dropped.get("bad_command") == 1)
        for name, raws in expected.items():
            mine = [g for g in got if g.sensor == name]
            assert [g.raw.tolist() for g in mine] == raws
            assert all(g.host_ns > 0 and g.bus_time_s is not None for g in mine)
        assert got[0].overload == 0 and [g.overload for g in got if g.sensor == "forearm"][5] == 5
        np.testing.assert_allclose(got[3].wrench, [1 / 50, -1 / 50, 0, 3 / 1000, -7 / 1000, 0])
        c = rb.counters()
        assert c["sensors"]["upper_arm"]["dropped"] == {
            "tx2_without_tx1": 1,
            "repeated_tx1": 1,
            "wrong_dlc": 1,
            "bad_command": 1,
        }
        assert c["sensors"]["clavicle"]["dropped"] == {} and c["sensors"]["clavicle"]["received"] == 50
        assert c["dropped"].get("unknown_id", 0) == 0  # the bus filter kept 0x123 out
        assert c["frames"] == 307  # 0x123 never reached the driver


def test_unknown_id_counted_without_filters(buses) -> None:
    host, dev = buses
    with rft80.Rft80Bus(host, SENSORS[:1], set_filters=False) as rb:
        dev.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
        dev.send(can.Message(arbitration_id=0xF1, data=bytes(8), is_extended_id=True))
        assert wait_for(lambda: rb.counters()["dropped"].get("unknown_id") == 2)


def test_stale_then_recovered_and_restart_sent(buses) -> None:
    host, dev = buses
    got = []
    s = SENSORS[2]
    with rft80.Rft80Bus(host, [s], sink=got.append, stale_timeout_s=0.05, restart_interval_s=0.05) as rb:
        d = rb["forearm"]
        d.start_streaming()
        assert wait_for(lambda: d.stale)
        starts = []
        assert wait_for(lambda: d.stream_restarts >= 2)
        while (m := dev.recv(0)) is not None:
            starts.append(bytes(m.data))
        assert starts.count(rft80_codec.encode_command(rft80_codec.CMD_START_FT)) >= 2
        tx1, tx2 = ft_frames([1] * 6)
        dev.send(can.Message(arbitration_id=s.tx1_id, data=tx1, is_extended_id=False))
        dev.send(can.Message(arbitration_id=s.tx2_id, data=tx2, is_extended_id=False))
        assert wait_for(lambda: len(got) == 1 and not d.stale)
        assert d.counters()["stale_events"] >= 1 and d.counters()["recoveries"] == 1


def test_pair_gap_rejects_halves_of_different_samples(buses) -> None:
    host, dev = buses
    got = []
    s = SENSORS[0]
    with rft80.Rft80Bus(host, [s], sink=got.append, max_pair_gap_s=0.02, stale_timeout_s=5) as rb:
        rb.start_streaming()
        tx1, tx2 = ft_frames([1] * 6)
        dev.send(can.Message(arbitration_id=s.tx1_id, data=tx1, is_extended_id=False))
        time.sleep(0.08)
        dev.send(can.Message(arbitration_id=s.tx2_id, data=tx2, is_extended_id=False))
        assert wait_for(lambda: rb["clavicle"].dropped.get("pair_gap") == 1)
        assert got == []


def test_bus_config_errors() -> None:
    with pytest.raises(DeviceError, match="distinct"):
        rft80.Rft80Bus(None, [SENSORS[0], SENSORS[0]])
    with pytest.raises(DaqError):
        open_bus(interface="no-such-interface", channel="x")


def _vcan0_available() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind(("vcan0",))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _vcan0_available(), reason="needs socket.AF_CAN and a vcan0 interface")
def test_three_sensors_on_socketcan_vcan0() -> None:
    host, dev = make_pair("socketcan", "vcan0")
    try:
        got = []
        with rft80.Rft80Bus(host, SENSORS, sink=got.append, stale_timeout_s=5.0) as rb:
            rb.start_streaming()
            for k in range(20):
                for s in SENSORS:
                    tx1, tx2 = ft_frames([k] * 6)
                    dev.send(can.Message(arbitration_id=s.tx1_id, data=tx1, is_extended_id=False))
                    dev.send(can.Message(arbitration_id=s.tx2_id, data=tx2, is_extended_id=False))
            assert wait_for(lambda: len(got) == 60)
            assert rb.counters()["sensors"]["forearm"]["dropped"] == {}
    finally:
        host.shutdown()
        dev.shutdown()


def test_notifier_listener_routes_frames(buses) -> None:
    host, dev = buses
    got = []
    rb = rft80.Rft80Bus(host, SENSORS[:1], sink=got.append, stale_timeout_s=0.05)
    rb["clavicle"].streaming_wanted = True
    notifier = can.Notifier(host, [rb.listener()], timeout=0.01)
    try:
        tx1, tx2 = ft_frames([5, 4, 3, 2, 1, 0])
        dev.send(can.Message(arbitration_id=0xF1, data=tx1, is_extended_id=False))
        dev.send(can.Message(arbitration_id=0xF2, data=tx2, is_extended_id=False))
        assert wait_for(lambda: len(got) == 1)
        assert got[0].raw.tolist() == [5, 4, 3, 2, 1, 0]
        time.sleep(0.08)
        rb.supervise()
        assert rb["clavicle"].stale and rb.stale
    finally:
        notifier.stop()


_frame = st.tuples(
    st.sampled_from([0xF1, 0xF2, 0xF9, 0xFA, 0xE7, 0xE8, 0x7FF, 0x000]),
    st.binary(max_size=8),
    st.booleans(),
)


@given(st.lists(_frame, max_size=40))
def test_arbitrary_frame_sequences_are_counted_never_raise(frames) -> None:
    got = []
    rb = rft80.Rft80Bus(None, SENSORS, sink=got.append, set_filters=False)
    for d in rb.drivers.values():
        d.streaming_wanted = True
    for arb, data, ext in frames:
        msg = can.Message(arbitration_id=arb, data=data, is_extended_id=ext)
        rb.on_message(msg, 1)
    c = rb.counters()
    assert c["frames"] == len(frames)
    n_tx2 = sum(1 for arb, _, ext in frames if not ext and arb in (0xF2, 0xFA, 0xE8))
    received = sum(s["received"] for s in c["sensors"].values())
    assert received == len(got) <= n_tx2
