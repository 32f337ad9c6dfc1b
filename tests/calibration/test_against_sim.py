"""The procedures on hw_sim's simulated cuffs (RFT80 on a virtual CAN bus, Xsens trackers on ptys), known truth."""

from __future__ import annotations

import dataclasses
import io
import threading

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibration.acquire import LabStreams
from calibration.bias import stationary_bias
from calibration.errors import CalibrationError, CaptureRefused
from calibration.gravity import default_poses
from calibration.guided import Operator, capture_bias, identify_gravity
from calibration.sensors import check_sensors, ids_from_reply, readdress
from calibration.stillness import StillnessThresholds
from daq import clock
from daq.calibration_file import Calibration
from daq.processing import Compensation
from hw_sim.rft80 import SimulatedRft80
from hw_sim.wrenches import VariationBias, WrenchModel
from tests.calibration.simlab import SENSORS, TRUE_CUFFS, SimLab

FAST = StillnessThresholds(window_s=0.5)


def streams_for(lab: SimLab) -> LabStreams:
    streams = LabStreams(lab.config)
    streams.open()
    streams.start_streaming()
    streams.wait_for_data()
    return streams


@pytest.fixture
def quiet() -> Operator:
    return Operator(interactive=False, out=io.StringIO())


def test_gravity_identification_recovers_every_cuff_from_the_default_poses(quiet) -> None:
    lab = SimLab(seed=11)
    rng = np.random.default_rng(11)
    poses = default_poses()
    with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep), streams_for(lab) as streams:
        fits = identify_gravity(
            streams,
            quiet,
            poses,
            seconds_per_pose=0.5,
            thresholds=FAST,
            on_pose=lambda p: lab.wearer.hold([p.rotation(rng.uniform(-np.pi, np.pi)) for _ in SENSORS]),
        )
    out = quiet.out.getvalue()
    assert "pose 10/10" in out and "[####################] 10/10" in out
    for name, cuff, offset in zip(SENSORS, TRUE_CUFFS, lab.offsets, strict=True):
        fit = fits[name]
        assert fit.mass_kg == pytest.approx(cuff.mass_kg, rel=0.01), name
        assert np.all(np.abs(fit.com_m - np.array(cuff.com_m)) < 0.002), (name, fit.com_m, cuff.com_m)
        assert np.allclose(fit.offset, offset, atol=0.05), name  # the sensor's own zero offsets
        assert fit.condition_number < 2.0 and fit.residual_force_n < 0.1


def test_bias_capture_recovers_the_simulated_bias_within_the_noise(quiet) -> None:
    model = WrenchModel()
    rng = np.random.default_rng(12)
    bias = VariationBias(
        0.0,
        rng.normal(size=(3, 6)) * [2.0, 2.0, 2.0, 0.05, 0.05, 0.05],
        rng.normal(size=(3, 6)) * [0.01, 0.01, 0.01, 3e-4, 3e-4, 3e-4],
    )
    lab = SimLab(seed=12, model=model, bias=bias, offsets=np.zeros((3, 6)))
    rot = [default_poses(14)[k].rotation(0.3 * k) for k in (6, 9, 12)]  # three arbitrary cuff orientations
    lab.wearer.hold(rot)
    cal = Calibration()
    for name, cuff in zip(SENSORS, TRUE_CUFFS, strict=True):
        cal = cal.with_gravity(name, cuff.mass_kg, cuff.com_m, np.zeros(6))
    seconds = 1.5
    with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep), streams_for(lab) as streams:
        comp = Compensation.from_calibration(cal, SENSORS, biases=False)
        capture = capture_bias(streams, quiet, seconds=seconds, compensation=comp, thresholds=FAST)
        t_mid = lab.clock.now() - seconds / 2
    error = np.abs(capture.bias - lab.true_bias(t_mid))
    assert np.all(error < model.noise_sd), error  # within one noise SD on every axis
    assert np.all(capture.sd < 2 * model.noise_sd)
    assert "still: recording 1.5 s" in quiet.out.getvalue()


def test_movement_during_a_capture_is_refused() -> None:
    lab = SimLab(seed=13)
    with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep), streams_for(lab) as streams:
        t_move = lab.clock.now() + 1.0

        def turn(t: float) -> np.ndarray:  # the forearm swings 15° about x from t_move on
            a = np.radians(15.0) * np.clip((t - t_move) / 0.3, 0.0, 1.0)
            c, s = np.cos(a), np.sin(a)
            return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])

        lab.wearer.movement = turn
        w, q = streams.record(2.0)
    with pytest.raises(CaptureRefused, match=r"bias capture refused: the wearer moved .* orientation moved"):
        stationary_bias(w, q, SENSORS, streams.rate_hz)


def test_a_missing_sensor_is_a_clear_error() -> None:
    lab = SimLab(seed=14, sensors_present=("clavicle", "upper_arm"))
    with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep):
        streams = LabStreams(lab.config)
        with streams:
            streams.open()
            streams.start_streaming()
            with pytest.raises(
                CalibrationError,
                match=r"sensor 'forearm' \(command ID 0xE6 on virtual calib-.*\) "
                r"sends no wrenches",
            ) as info:
                streams.wait_for_data(timeout_s=1.0)
        assert "clavicle" not in str(info.value) and "tracker" not in str(info.value)
        bus = can.Bus(interface="virtual", channel=lab.channel)
        try:
            reports, errors = check_sensors(bus, lab.config)
        finally:
            bus.shutdown()
    assert [r.name for r in reports] == ["clavicle", "upper_arm"]
    assert len(errors) == 1 and errors[0].startswith("sensor 'forearm' (command ID 0xE6, TX 0xE7/0xE8)")
    assert "no answer" in errors[0]


def test_sensor_check_sets_rate_and_filter_from_the_config() -> None:
    lab = SimLab(seed=15)
    with lab:
        bus = can.Bus(interface="virtual", channel=lab.channel)
        try:
            reports, errors = check_sensors(bus, lab.config)
            again, _ = check_sensors(bus, lab.config)
            readonly, _ = check_sensors(bus, lab.config, apply=False)
        finally:
            bus.shutdown()
    assert errors == []
    for i, report in enumerate(reports):
        assert (report.model, report.serial, report.firmware) == ("RFT80-6A01", f"SIM{i + 1:05d}", "v1.8.2")
        assert report.rate_hz == 500.0 and report.filter_hz == 100.0 and report.overload_counts == (0,) * 6
        assert report.changed == ("output rate 200 -> 500 Hz", "filter off -> 100 Hz")
        assert "overload counts: Fx 0" in "\n".join(report.lines())
    assert [s.rate_hz for s in lab.rft.sensors] == [500.0] * 3
    assert all(r.changed == () for r in again) and all(r.changed == () for r in readonly)


def test_readdressing_a_factory_sensor_takes_effect_after_a_power_cycle() -> None:
    channel = f"readdress-{id(object())}"
    dev = can.Bus(interface="virtual", channel=channel)
    host = can.Bus(interface="virtual", channel=channel)
    sensor = SimulatedRft80(dev)  # factory IDs 0x64 / 0x01 / 0x02
    try:
        with sensor:
            had = readdress(host, 0x64, (0x30, 0x31, 0x32))
            assert had == (0x64, 0x01, 0x02)
            assert (sensor.ids.command, sensor.pending_ids.command) == (0x64, 0x30)
            sensor.power_cycle()
            assert (sensor.ids.command, sensor.ids.tx1, sensor.ids.tx2) == (0x30, 0x31, 0x32)
            with pytest.raises(CalibrationError, match="no sensor answers on command ID 0x64"):
                readdress(host, 0x64, (0x40, 0x41, 0x42))
            with pytest.raises(CalibrationError, match="three distinct new IDs"):
                readdress(host, 0x30, (0x40, 0x40, 0x42))
    finally:
        dev.shutdown()
        host.shutdown()


def test_a_tracker_whose_port_does_not_open_is_named_with_the_reason() -> None:
    lab = SimLab(seed=16)
    trackers = lab.config.xsens.trackers
    broken = dataclasses.replace(trackers[2], port="/dev/nonexistent-rhhi-tty")
    config = dataclasses.replace(
        lab.config, xsens=dataclasses.replace(lab.config.xsens, trackers=(trackers[0], trackers[1], broken))
    )
    with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep), LabStreams(config) as streams:
        streams.open()
        streams.start_streaming()
        with pytest.raises(
            CalibrationError,
            match=r"tracker 'forearm' \(port /dev/nonexistent-rhhi-tty\) sends no "
            r"orientation \(.*could not open port",
        ) as info:
            streams.wait_for_data(timeout_s=1.5)
    assert "sensor" not in str(info.value).split("no data within")[1].split("tracker")[0]


@given(arb=st.integers(0, 0x7FF), data=st.binary(max_size=8), command_id=st.integers(1, 255))
def test_only_a_read_ids_reply_of_the_asked_sensor_is_taken_for_its_ids(arb, data, command_id) -> None:
    ids = ids_from_reply(arb, data, command_id)
    if ids is not None:
        assert ids[0] == command_id and arb == ids[1] and len(set(ids)) == 3
        assert data[:4] == bytes([0x05, *ids]) and len(data) == 8
    reply = bytes([0x05, command_id, 0x21, 0x22, 0, 0, 0, 0])
    if command_id not in (0x21, 0x22):
        assert ids_from_reply(0x21, reply, command_id) == (command_id, 0x21, 0x22)


def test_a_pose_is_not_recorded_before_the_cuffs_have_left_the_previous_one(quiet) -> None:
    """Non-interactive: the rig turns the cuffs 2 s after each prompt; the procedure waits for it."""
    lab = SimLab(seed=17)
    timers: list[threading.Timer] = []

    def late(pose) -> None:
        # 2 s: long enough that even a loaded machine checks the pose before the rig turns it
        timer = threading.Timer(2.0, lab.wearer.hold, args=([pose.rotation(0.4)] * 3,))
        timers.append(timer)
        timer.start()

    lab.wearer.hold([default_poses(4)[0].rotation(0.4)] * 3)
    try:
        with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep), streams_for(lab) as streams:
            fits = identify_gravity(
                streams, quiet, default_poses(4), seconds_per_pose=0.4, thresholds=FAST, on_pose=late
            )
    finally:
        for timer in timers:
            timer.cancel()
    assert "to be turned to the new pose (+x axis up)" in quiet.out.getvalue()
    assert "held away from the prompted pose" not in quiet.out.getvalue()
    for name, cuff in zip(SENSORS, TRUE_CUFFS, strict=True):
        assert fits[name].mass_kg == pytest.approx(cuff.mass_kg, rel=0.01)
