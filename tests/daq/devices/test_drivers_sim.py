"""The drivers against hw_sim's device simulators through their real transports, fault knobs included."""

from __future__ import annotations

import itertools
import os
import time

import can
import numpy as np
import pytest

from daq.devices import mvn, rft80, xbus, xbus_codec
from daq.errors import DeviceError

sim_rft80 = pytest.importorskip("hw_sim.rft80")
sim_xbus = pytest.importorskip("hw_sim.xbus_tracker")
sim_mvn = pytest.importorskip("hw_sim.mvn_streamer")
from hw_sim.clock import SimClock  # noqa: E402
from hw_sim.faults import MvnFaults, Rft80Faults, XbusFaults  # noqa: E402

_channels = itertools.count()


def wait_for(predicate, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


@pytest.fixture
def bus_pair():
    channel = f"sim-{os.getpid()}-{next(_channels)}"
    host = can.Bus(interface="virtual", channel=channel)
    dev = can.Bus(interface="virtual", channel=channel)
    yield host, dev
    host.shutdown()
    dev.shutdown()


LAB = [
    rft80.Rft80Sensor(name, *ids)
    for name, ids in zip(("clavicle", "upper_arm", "forearm"), sim_rft80.LAB_IDS, strict=True)
]


def ramp(t: float) -> np.ndarray:
    """A load whose six channels all follow one value that changes every millisecond."""
    a = 100.0 + 200.0 * ((t * 137.0) % 1.0)
    return np.array([a, a, a, a / 50, a / 50, a / 50])


def consistent(raw: np.ndarray) -> bool:
    return raw[0] == raw[1] == raw[2] and raw[3] == raw[4] == raw[5] and abs(raw[3] - 0.4 * raw[0]) <= 1


def frames_of(decision) -> list[tuple[int, bool]]:
    """(TX number, valid DLC) of the frames a sample turns into, as Rft80Faults documents it."""
    frames = [(1, decision.wrong_dlc_frame != 1), (2, decision.wrong_dlc_frame != 2)]
    if decision.swap:
        frames.reverse()
    kept = []
    for tx, ok in frames:
        if tx == 1 and (decision.orphan_tx2 or decision.drop_tx1):
            continue
        if tx == 2 and decision.drop_tx2:
            continue
        kept.append((tx, ok))
    return kept


def expected_outcome(faults: Rft80Faults, n_samples: int) -> tuple[int, int]:
    """(clean samples, TX1/TX2 halves of different samples that no frame content can tell apart)."""
    rng = faults.rng()
    decisions = [faults.decide(rng) for _ in range(n_samples)]
    clean = sum(1 for d in decisions if frames_of(d) == [(1, True), (2, True)])
    stream = [(k, tx, ok) for k, d in enumerate(decisions) for tx, ok in frames_of(d)]
    mixed = sum(
        1
        for (k0, tx0, ok0), (k1, tx1, ok1) in itertools.pairwise(stream)
        if tx0 == 1 and ok0 and tx1 == 2 and ok1 and k0 != k1
    )
    return clean, mixed


def test_three_simulated_sensors_identity_config_and_faulty_streams(bus_pair) -> None:
    host, dev = bus_pair
    clock = SimClock()
    faults = [
        Rft80Faults(seed=1, drop_probability=0.05),
        Rft80Faults(seed=2, swap_probability=0.08),
        Rft80Faults(seed=3, wrong_dlc_probability=0.05, orphan_tx2_probability=0.05),
    ]
    sim = sim_rft80.SimulatedRft80Bus.lab(dev, [ramp, ramp, ramp], clock=clock, faults=faults)
    got = []
    # stale only after 5 s of silence: this test is about faulty frames, and a loaded host can starve a thread
    with sim, rft80.Rft80Bus(host, LAB, sink=got.append, stale_timeout_s=5.0) as rb:
        for i, name in enumerate(("clavicle", "upper_arm", "forearm")):
            d = rb[name]
            assert d.identity() == {"model": "RFT80-6A01", "serial": f"SIM{i + 1:05d}", "firmware": "v1.8.2"}
            assert d.read_ids()[0] == sim_rft80.LAB_IDS[i]
            d.set_rate_hz(1000)
            assert d.read_rate_hz() == 1000.0
            d.set_filter(10)
            assert d.read_filter_cutoff_hz() == 10.0
            d.set_filter(None)
        rb.start_streaming()
        # ~0.4 s of samples from each, however long a loaded host takes to produce them
        assert wait_for(lambda: all(s.stats.samples > 400 for s in sim.sensors), timeout=60.0)
        rb.stop_streaming()
        # every frame the simulator put on the bus has been through the driver, once every simulator has
        # seen the stop (a starved one streams on for a while, and the counts can match on the way)
        assert wait_for(lambda: not any(s.streaming for s in sim.sensors), timeout=30.0)
        assert wait_for(lambda: rb.frames == sum(s.stats.frames_sent for s in sim.sensors), timeout=30.0)
    counters = rb.counters()["sensors"]
    for name, f, s in zip(("clavicle", "upper_arm", "forearm"), faults, sim.sensors, strict=True):
        mine = [g for g in got if g.sensor == name]
        good = [g for g in mine if consistent(g.raw)]
        assert s.stats.samples > 300
        assert len(good) == s.stats.clean_samples, (name, counters[name], s.stats)  # every good sample kept
        if s.stats.missed_ticks == 0:
            # the fault pattern replayed from the seed: exact while the simulator was never starved (a
            # starved one skips samples and their fault draws, and the replay cannot tell which)
            clean, mixed = expected_outcome(f, s.stats.samples)
            assert clean == s.stats.clean_samples, name
            assert len(mine) - len(good) == mixed, name  # only the undetectable mixes got through
        assert counters[name]["received"] == len(mine)
        assert counters[name]["dropped_total"] > 0 and not counters[name]["stale"]
        np.testing.assert_allclose(good[-1].wrench[:3], good[-1].wrench[3:] * 50, atol=0.03)
    assert set(counters["upper_arm"]["dropped"]) <= {"tx2_without_tx1", "repeated_tx1"}
    assert counters["forearm"]["dropped"]["wrong_dlc"] > 0
    assert counters["forearm"]["dropped"]["tx2_without_tx1"] > 0
    assert counters["clavicle"]["dropped"]["repeated_tx1"] > 0


def test_silence_then_reboot_restarts_only_that_sensor(bus_pair) -> None:
    host, dev = bus_pair
    clock = SimClock()
    # A 1.5 s silence against a 0.5 s stale timeout: a loaded host starves a reader thread for tens of
    # milliseconds at times, which a shorter timeout would take for a silence of the healthy sensors.
    faults = [None, Rft80Faults(silences=((1.0, 1.5),), reboot_after_silence=True), None]
    sim = sim_rft80.SimulatedRft80Bus.lab(dev, [ramp, ramp, ramp], clock=clock, faults=faults)
    got = []
    with sim, rft80.Rft80Bus(host, LAB, sink=got.append, stale_timeout_s=0.5, restart_interval_s=0.1) as rb:
        for name in ("clavicle", "upper_arm", "forearm"):
            rb[name].set_rate_hz(500)
        rb.start_streaming()
        silenced = rb["upper_arm"]
        assert wait_for(lambda: silenced.stale, timeout=20.0)
        assert clock.now() >= 1.0 + 0.4, "stale before the silence: a starved reader, not the fault"
        n_during = {n: rb[n].received for n in ("clavicle", "forearm")}
        assert wait_for(lambda: silenced.watch.recoveries == 1, timeout=20.0)
        assert silenced.stream_restarts >= 1 and sim.sensors[1].stats.power_cycles == 1
        after = silenced.received
        assert wait_for(lambda: silenced.received > after + 20, timeout=20.0)
        assert not rb["clavicle"].stale and not rb["forearm"].stale
        assert all(rb[n].received > n_during[n] for n in n_during)
        assert rb["clavicle"].counters()["stale_events"] == 0


def test_readdressing_one_sensor_then_power_cycle(bus_pair) -> None:
    host, dev = bus_pair
    sim = sim_rft80.SimulatedRft80(dev, wrench_source=ramp)
    with sim:
        with rft80.Rft80Bus(host, [rft80.Rft80Sensor("new")]) as rb:
            rb["new"].set_ids(0xE6, 0xE7, 0xE8)
            assert rb["new"].read_ids() == ((0x64, 1, 2), (0xE6, 0xE7, 0xE8))
        sim.power_cycle()
        with rft80.Rft80Bus(host, [rft80.Rft80Sensor("forearm", 0xE6, 0xE7, 0xE8)]) as rb:
            assert rb["forearm"].read_ids()[0] == (0xE6, 0xE7, 0xE8)
            wrench, ovl = rb["forearm"].read_ft_once()
            assert wrench.shape == (6,) and ovl == 0 and wrench[0] >= 100


def test_eeprom_failure_overloads_and_bias(bus_pair) -> None:
    host, dev = bus_pair
    faults = Rft80Faults(eeprom_failure=True, overloads=((0.0, 100.0),), overload_axes=0b100001)
    sim = sim_rft80.SimulatedRft80(dev, wrench_source=ramp, faults=faults)
    got = []
    with sim, rft80.Rft80Bus(host, [rft80.Rft80Sensor("s")], sink=got.append) as rb:
        d = rb["s"]
        with pytest.raises(DeviceError, match="EEPROM"):
            d.set_rate_hz(1000)
        d.start_streaming()
        assert wait_for(lambda: len(got) > 10)
        d.stop_streaming()
        time.sleep(0.05)
        assert all(g.overload == 0b100001 for g in got)
        assert d.read_overload_counts()[0] >= 1
        d.set_bias()
        time.sleep(0.02)
        w, _ = d.read_ft_once()
        assert abs(w[0]) < 60  # zeroed near the load at bias time (the ramp moves on)


# --- Xbus tracker on the simulator's pseudo-terminal ---------------------------------------------
def slow_turn(t: float) -> np.ndarray:
    return np.array([np.cos(0.25 * t), 0.0, 0.0, np.sin(0.25 * t)])


def test_tracker_handshake_stream_and_faults() -> None:
    faults = XbusFaults(seed=5, garbage_probability=0.1, bad_checksum_probability=0.05, drop_probability=0.05)
    got = []
    with sim_xbus.SimulatedXbusTracker(slow_turn, faults=faults, device_id=0x03801234) as sim:
        drv = xbus.XbusTrackerDriver(sim.port, "upper_arm", sink=got.append, rate_hz=100)
        with drv:
            assert wait_for(lambda: len(got) >= 60, timeout=5.0)
        assert drv.device_id == 0x03801234 and drv.configured == 1
        assert sim.packet_rate_hz == 100
        # (a request whose ack the line corrupted is sent again)
        requested = [
            mid for mid, _ in itertools.groupby(r.mid for r in sim.requests if r.mid != xbus_codec.MID_WAKEUP_ACK)
        ]
        assert requested == [
            xbus_codec.MID_GOTO_CONFIG,
            xbus_codec.MID_REQ_DID,
            xbus_codec.MID_SET_OUTPUT_CONFIGURATION,
            xbus_codec.MID_GOTO_MEASUREMENT,
        ]
    counters = [g.packet_counter for g in got]
    # replay the simulator's seeded decisions: message k carries PacketCounter k
    rng = faults.rng()
    decisions = [faults.decide(rng, True) for _ in range(counters[-1] + 1)]
    expected = [
        k for k in range(counters[0], counters[-1] + 1) if not decisions[k].drop and not decisions[k].bad_checksum
    ]
    assert counters == expected  # every good sample kept, in order
    c = drv.counters()
    assert c["lost"] == counters[-1] - counters[0] + 1 - len(counters)
    assert c["bad_checksums"] >= sum(decisions[k].bad_checksum for k in range(counters[0], counters[-1]))
    assert c["skipped_bytes"] > 0
    for g in got:
        assert g.tracker == "upper_arm" and g.quaternion.shape == (4,)
        assert abs(np.linalg.norm(g.quaternion) - 1) < 1e-5
        t = g.sample_time_fine / 10_000 + sim._power_on_t
        np.testing.assert_allclose(g.quaternion, slow_turn(t), atol=1e-4)


def test_tracker_port_vanishes_and_comes_back() -> None:
    faults = XbusFaults(vanishes=((0.6, 0.4),))
    got = []
    with sim_xbus.SimulatedXbusTracker(slow_turn, faults=faults) as sim:
        drv = xbus.XbusTrackerDriver(sim.port, "forearm", sink=got.append, stale_timeout_s=0.1, reopen_interval_s=0.05)
        with drv:
            assert wait_for(lambda: drv.port_errors >= 1, timeout=3.0)
            n = len(got)
            assert wait_for(lambda: drv.configured >= 2 and len(got) > n + 20, timeout=4.0)
            assert drv.connected
    c = drv.counters()
    assert c["stale_events"] >= 1 and c["recoveries"] >= 1 and c["last_error"]
    assert "forearm" in c["last_error"]


# --- MVN streaming over UDP on 127.0.0.1 --------------------------------------------------------
def pose_source(t: float):
    q = np.array([np.cos(0.1 * t), np.sin(0.1 * t), 0.0, 0.0])
    return {9: q}, {9: np.array([0.1, 0.2, 1.3])}, {(0x0902, 0x0A01): np.array([10.0 * t, 5.0, -3.0])}


def test_mvn_receiver_against_streamer_with_faults() -> None:
    faults = MvnFaults(seed=11, drop_probability=0.03, truncate_probability=0.03, late_probability=0.05, split_into=3)
    got = []
    receiver = mvn.MvnReceiver(sink=got.append, port=0, character_id=0)
    with receiver:
        streamer = sim_mvn.MvnStreamer(pose_source, port=receiver.address[1], rate_hz=100, faults=faults)
        with streamer:
            assert wait_for(lambda: streamer.samples_sent >= 50, timeout=5.0)
        assert wait_for(lambda: receiver.datagrams == streamer.datagrams_sent)
    n_samples = streamer.samples_sent
    rng = faults.rng()
    per_sample = 2 * 3  # two message types, three datagrams each
    decisions = [faults.decide(rng, 1) for _ in range(n_samples * per_sample)]
    complete = {
        (k, mt): all(not (d.drop or d.truncate_to is not None) for d in decisions[k * 6 + i * 3 : k * 6 + i * 3 + 3])
        for k in range(n_samples)
        for i, mt in enumerate(("02", "20"))
    }
    poses = [g for g in got if g.segments]
    angles = [g for g in got if g.joints]
    assert [g.sample_counter for g in poses] == [k for (k, mt), ok in sorted(complete.items()) if ok and mt == "02"]
    assert [g.sample_counter for g in angles] == [k for (k, mt), ok in sorted(complete.items()) if ok and mt == "20"]
    c = receiver.counters()
    assert c["dropped"].get("malformed", 0) == streamer.datagrams_truncated
    assert c["dropped"].get("late", 0) == 0  # held-back datagrams still completed their samples
    for g in poses:
        assert sorted(g.segments) == list(range(1, 24))
        pos, quat = g.segments[9]
        np.testing.assert_allclose(pos, [0.1, 0.2, 1.3], atol=1e-6)
        t = g.time_code_ms / 1000.0
        assert abs(np.linalg.norm(quat) - 1) < 1e-5
    for g in angles:
        assert (0x0902, 0x0A01) in g.joints and g.joints[(0x0902, 0x0A01)][1] == pytest.approx(5.0)
    assert receiver.latest("02") is poses[-1] and receiver.latest("20") is angles[-1]
    assert c["lost_samples"] >= 0 and t >= 0


def test_mvn_receiver_filters_other_characters() -> None:
    got = []
    with mvn.MvnReceiver(sink=got.append, port=0, character_id=0) as receiver:
        with sim_mvn.MvnStreamer(pose_source, port=receiver.address[1], character_id=1, message_types=("02",)) as s:
            assert wait_for(lambda: s.samples_sent >= 10)
        assert wait_for(lambda: receiver.dropped["other_character"] >= 10)
    assert got == []


def test_tracker_reboot_mid_stream_is_configured_again() -> None:
    got = []
    with sim_xbus.SimulatedXbusTracker(slow_turn) as sim:
        drv = xbus.XbusTrackerDriver(sim.port, "clavicle", sink=got.append, rate_hz=50)
        with drv:
            assert wait_for(lambda: len(got) >= 10)
            # another writer on the same line resets the tracker: it acks, reboots and sends WakeUp
            fd = os.open(sim.port, os.O_WRONLY | os.O_NOCTTY)
            try:
                os.write(fd, bytes.fromhex("faff4000c1"))  # Reset, as in the Xbus table
            finally:
                os.close(fd)
            assert wait_for(lambda: drv.configured == 2, timeout=3.0)
            n = len(got)
            assert wait_for(lambda: len(got) > n + 10)
        assert sim.packet_rate_hz == 50 and drv.dropped["device_reset"] == 1
        assert drv.port_errors == 0


def test_apply_settings_from_lab_config_objects(bus_pair) -> None:
    from daq.config import DEFAULT_SENSORS

    host, dev = bus_pair
    sim = sim_rft80.SimulatedRft80Bus.lab(dev, [ramp, ramp, ramp])
    sensors = [rft80.Rft80Sensor.from_config(c) for c in DEFAULT_SENSORS]
    with sim, rft80.Rft80Bus(host, sensors) as rb:
        for name in ("clavicle", "upper_arm", "forearm"):
            rb[name].apply_settings(500, 20)
            assert (rb[name].read_rate_hz(), rb[name].read_filter_cutoff_hz()) == (500.0, 20.0)
        assert [s.rate_hz for s in sim.sensors] == [500.0] * 3
        assert [s.filter_cutoff_hz for s in sim.sensors] == [20.0] * 3
