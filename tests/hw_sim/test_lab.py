"""hw_sim.lab.SimulatedLab: the scripted operator steps, the rewritten configuration, the sources, the ground truth."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest

from daq.config import load_config
from daq.rotations import matrix_to_quat
from hw_sim import cohort
from hw_sim.errors import SimError
from hw_sim.lab import BIAS_MARGIN_S, LEAD_S, SimulatedLab
from hw_sim.wrenches import DEFAULT_CUFFS


@pytest.fixture(scope="module")
def lab() -> SimulatedLab:
    return SimulatedLab(load_config(), pair=2, task="spoon", duration_s=40.0)


def _check_order(steps, duration_s: float | None, t0: float) -> None:
    assert steps[0].cmd == "session.start" and steps[-1].cmd == "session.stop"
    assert all(a.t_s <= b.t_s for a, b in zip(steps, steps[1:], strict=False))
    if duration_s is not None:
        assert steps[-1].t_s <= t0 + duration_s + 1e-9
    in_trial, marks, captured = False, [], set()
    for step in steps[1:-1]:
        if step.cmd == "bias.capture":
            assert not in_trial
            captured.add(step.params["variation"])
        elif step.cmd == "trial.start":
            assert not in_trial and step.params["variation"] in captured  # its bias was captured first
            in_trial, marks = True, []
        elif step.cmd == "mark":
            assert in_trial
            marks.append(step.params["task_point"])
        elif step.cmd == "trial.stop":
            assert in_trial and marks == list(range(len(marks))) and marks
            in_trial = False
    assert not in_trial


def test_a_cut_script_keeps_whole_trials_only(lab: SimulatedLab) -> None:
    steps = lab.script(t0=100.0)
    assert lab.t0 == 100.0
    _check_order(steps, 40.0, 100.0)
    start = steps[0].params
    assert start["persona"] == "P2" and start["task"] == lab.spec.name and start["pair"] == "2"
    assert start["subject"] == {"height_m": lab.pair.height_m, "mass_kg": lab.pair.mass_kg}
    # every trial the session would finish inside 40 s is there, none other
    stops = [lab.session.t_s[i] for i, kind, _ in lab.session.events if kind == "trial.stop"]
    assert sum(1 for s in steps if s.cmd == "trial.stop") == sum(1 for t in stops if t < 40.0)
    # each capture lies inside a still window: the session's own capture event ends it 5 s later
    captures = [s for s in steps if s.cmd == "bias.capture"]
    ends = [lab.session.t_s[i] for i, kind, _ in lab.session.events if kind == "bias.capture"]
    for step, end in zip(captures, ends, strict=False):
        assert step.t_s - 100.0 == pytest.approx(end - cohort.BIAS_CAPTURE_S + 0.01, abs=1e-9)
        assert step.params["seconds"] == cohort.BIAS_CAPTURE_S - BIAS_MARGIN_S  # slack for a late command


def test_the_whole_session_script() -> None:
    lab = SimulatedLab(load_config(), pair=1, task="cup")
    steps = lab.script(t0=0.0)
    _check_order(steps, None, 0.0)
    assert sum(1 for s in steps if s.cmd == "bias.capture") == 6
    assert sum(1 for s in steps if s.cmd == "trial.start") == 24
    assert sum(1 for s in steps if s.cmd == "mark") == 24 * 3
    assert steps[-1].t_s == pytest.approx(lab.session.t_s[-1])


def test_sources_follow_the_timeline_with_the_injected_noise(lab: SimulatedLab) -> None:
    lab.script(t0=50.0)
    i = 1234
    t = 50.0 + i * 0.01
    load = lab.session.readings
    expected = (load.interaction + load.gravity + load.bias)[i, 2]
    source = lab._wrench_source(2)
    draws = np.array([source(t) for _ in range(4000)])
    assert np.allclose(draws.mean(axis=0), expected, atol=4 * lab.session.model.noise_sd / np.sqrt(4000) + 1e-9)
    assert np.allclose(draws.std(axis=0), lab.session.model.noise_sd, rtol=0.1)
    quat = lab._orientation_source(1)(t)
    assert np.linalg.norm(quat) == pytest.approx(1.0)
    assert np.allclose(quat, matrix_to_quat(lab.session.rotations[i, 1]), atol=1e-9)
    assert np.allclose(lab.ground_truth_tau(int(round(t * 1e9))), lab.session.tau_true[i], atol=1e-6)
    truth = lab.truth()
    assert truth["t_ns"][i] == int(round(t * 1e9)) and np.array_equal(truth["tau_true"][i], lab.session.tau_true[i])
    # before the timeline and after its end the sources hold still
    assert np.allclose(lab._interp(lab.session.tau_true, 0.0), lab.session.tau_true[0])
    quats, positions, joints = lab._pose_source(50.0 + 1e6)
    assert set(quats) == set(positions) and joints


def test_cuffs_are_the_simulators_cuffs(lab: SimulatedLab) -> None:
    cuffs = lab.cuff_gravity()
    frames = {s.name: s.frame for s in lab.config.sensors}
    order = ("clavicle", "upper_arm", "forearm")
    for name, (mass, com) in cuffs.items():
        cuff = DEFAULT_CUFFS[order.index(frames[name])]
        assert mass == cuff.mass_kg and np.array_equal(com, cuff.com_m)


def test_start_rewrites_the_configuration_to_reach_the_simulators_and_stop_releases_them() -> None:
    lab = SimulatedLab(load_config(), pair=1, task="jug", duration_s=5.0)
    cfg = lab.start()
    try:
        assert cfg.can.interface == "virtual" and cfg.can.channel.startswith("rhhi-sim-")
        assert all(os.path.exists(t.port) for t in cfg.xsens.trackers)
        assert len({t.port for t in cfg.xsens.trackers}) == 3
        assert cfg.xsens.mvn.host == "127.0.0.1"
        assert (cfg.subject.height_m, cfg.subject.mass_kg) == (lab.pair.height_m, lab.pair.mass_kg)
        # MVN datagrams arrive at the configured port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind((cfg.xsens.mvn.host, cfg.xsens.mvn.port))
            sock.settimeout(5.0)
            assert sock.recv(65535)[:4] == b"MXTP"
        lab.script()
        assert lab.t0 == pytest.approx(lab.clock.now() + LEAD_S, abs=0.5)
        with pytest.raises(SimError, match="already started"):
            lab.start()
    finally:
        lab.stop()
    assert not any(os.path.exists(t.port) for t in cfg.xsens.trackers)
    lab.stop()  # idempotent


def test_bad_arguments_are_sim_errors() -> None:
    with pytest.raises(SimError, match="duration_s"):
        SimulatedLab(load_config(), duration_s=0.0)
    with pytest.raises(SimError):
        SimulatedLab(load_config(), pair=0)


def test_a_held_pose_reads_only_the_cuff_weight_and_offset_until_released() -> None:
    from scipy.spatial.transform import Rotation

    from daq.body import cuff_gravity_wrench

    lab = SimulatedLab(load_config(), pair=1, task="cup", duration_s=20.0)
    lab.script(t0=0.0)
    t = 12.0  # inside a trial: interaction torque and a drifted bias, were the scenario playing
    names = [s.name for s in lab.config.sensors]
    frames = {s.name: ("clavicle", "upper_arm", "forearm").index(s.frame) for s in lab.config.sensors}
    rotations = {n: Rotation.from_euler("xyz", [0.3 * k, -1.1, 2.0 + k]).as_matrix() for k, n in enumerate(names)}
    lab.hold_pose(rotations)
    cuffs, offsets = lab.cuff_gravity(), lab.held_offsets()
    for name in names:
        frame = frames[name]
        mass, com = cuffs[name]
        expected = cuff_gravity_wrench(rotations[name], mass, com) + offsets[name]
        source = lab._wrench_source(frame)
        draws = np.array([source(t + k * 1e-3) for k in range(2000)])
        assert np.allclose(draws.mean(axis=0), expected, atol=5 * lab.session.model.noise_sd / np.sqrt(2000))
        quat = lab._orientation_source(frame)(t)
        assert np.allclose(quat, matrix_to_quat(rotations[name]), atol=1e-12)
    lab.hold_pose(None)  # the scenario again
    i = int(round(t / 0.01))
    assert np.allclose(lab._orientation_source(1)(t), matrix_to_quat(lab.session.rotations[i, 1]))
    with pytest.raises(SimError, match="missing \\['forearm'\\]"):
        lab.hold_pose({n: np.eye(3) for n in names[:2]})
    with pytest.raises(SimError, match="rotation matrix"):
        lab.hold_pose({n: 2 * np.eye(3) for n in names})


def test_a_repeating_lab_plays_its_timeline_again_and_a_subject_rescales_the_pair() -> None:
    lab = SimulatedLab(load_config(), pair=1, task="cup", duration_s=10.0, repeat=True, subject=(1.62, 55.0))
    assert (lab.pair.height_m, lab.pair.mass_kg) == (1.62, 55.0)
    t0 = lab.start_timeline(100.0)
    period = lab._n * 0.01
    for t in (t0 + 3.21, t0 + 7.5):
        assert np.allclose(
            lab.ground_truth_tau(int(round((t + 2 * period) * 1e9))),
            lab.ground_truth_tau(int(round(t * 1e9))),
            atol=1e-6,
        )
    with pytest.raises(SimError, match="can_interface"):
        SimulatedLab(load_config(), can_interface="socketcan")
