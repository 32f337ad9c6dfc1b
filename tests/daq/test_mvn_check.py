"""The MVN convention cross-check: joint angles (type 20) against segment poses (02), on-line and from a session.

The simulated MVN streams are made wrong on purpose (hw_sim's MvnStreamer `joint_angle_errors`): the elbow's
flexion angle with its sign flipped and the shoulder's abduction 8 degrees off, the segment poses right. The daemon
must report both in /diagnostics and status and warn on stderr; `rhhi calibrate mvn` must find the sign and the
offset in the recording, and with its calibration file the two roads agree again.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq import clock
from daq.body import JOINT_NAMES, mvn_joint_angles_from_q, mvn_segments_from_q, q_from_mvn_joint_angles
from daq.body.mvn import MVN_JOINTS, MVN_TO_Q, mvn_table
from daq.calibration_file import NO_CALIBRATION, load_calibration
from daq.config import load_config
from daq.daemon import Daemon
from daq.devices.mvn import MvnReceiver, MvnSampleJoiner
from daq.mvn_check import ConventionCheck, PoseCrossCheck, estimate_convention
from hw_sim.lab import SimulatedLab, free_udp_port
from hw_sim.mvn_streamer import MvnStreamer
from rhhi.cli import main

ELBOW = JOINT_NAMES.index("elbow_flexion")  # MVN jRightElbow z
ABDUCTION = JOINT_NAMES.index("shoulder_abduction")  # MVN jRightShoulder x
OFFSET_DEG = 8.0
ERRORS = {
    MVN_JOINTS["jRightElbow"]: ((1.0, 1.0, -1.0), (0.0, 0.0, 0.0)),  # (x, y, z): flexion's sign flipped
    MVN_JOINTS["jRightShoulder"]: ((1.0, 1.0, 1.0), (OFFSET_DEG, 0.0, 0.0)),  # abduction off by 8 deg
}


def _motion(t: np.ndarray) -> np.ndarray:
    """(N, 10) rad: an arm reaching, every checked joint moving."""
    q = np.zeros((t.size, 10))
    q[:, 5] = 0.6 + 0.4 * np.sin(0.9 * t)
    q[:, 6] = 0.3 + 0.15 * np.sin(0.7 * t + 1.0)
    q[:, 7] = 0.1 + 0.2 * np.sin(0.5 * t + 2.0)
    q[:, 8] = 1.0 + 0.5 * np.sin(1.1 * t + 0.5)
    q[:, 9] = 0.2 + 0.3 * np.sin(0.8 * t + 1.5)
    return q


def _wrong_joint_angles(q: np.ndarray) -> dict:
    angles = mvn_joint_angles_from_q(q)
    for pc, (signs, offsets) in ERRORS.items():
        angles[pc] = angles[pc] * np.array(signs) + np.array(offsets)
    return angles


def test_the_check_finds_a_flipped_sign_and_an_offset_and_nothing_else():
    q = _motion(np.arange(0, 20, 0.01))
    check = ConventionCheck()
    q_ja = q_from_mvn_joint_angles(_wrong_joint_angles(q))
    for x, y in zip(q_ja, q, strict=True):
        check.add(x, y)
    report = check.report()
    assert report["elbow_flexion"]["verdict"] == "sign_flipped" and report["elbow_flexion"]["correlation"] < -0.9
    assert report["shoulder_abduction"]["verdict"] == "offset"
    assert report["shoulder_abduction"]["offset_deg"] == pytest.approx(-OFFSET_DEG, abs=0.3)
    others = {k: v["verdict"] for k, v in report.items() if k not in ("elbow_flexion", "shoulder_abduction")}
    assert set(others.values()) == {"ok"}, report
    news = check.news()
    assert len(news) == 2 and any("elbow_flexion" in n and "flipped" in n for n in news)
    assert check.news() == []  # each finding once
    # a still arm: no verdict on a sign (a flipped bent elbow shows as a large offset), an offset is still one
    still = ConventionCheck()
    for _ in range(400):
        still.add(q_ja[0], q[0])
    verdicts = {k: v["verdict"] for k, v in still.report().items()}
    assert verdicts["shoulder_rotation"] == "too_little_motion" and verdicts["shoulder_abduction"] == "offset"
    assert verdicts["elbow_flexion"] == "offset"


def test_the_estimate_gives_a_table_that_maps_the_wrong_angles_onto_the_segments():
    q = _motion(np.arange(0, 20, 0.01))
    angles = _wrong_joint_angles(q)
    signs, offsets, _ = estimate_convention(q_from_mvn_joint_angles(angles), q)
    assert signs[ELBOW] == -1.0 and all(signs[j] == 1.0 for j in signs if j != ELBOW)
    assert np.degrees(offsets[ABDUCTION]) == pytest.approx(-OFFSET_DEG, abs=0.3)
    fixed = q_from_mvn_joint_angles(angles, table=mvn_table(signs, offsets))
    checked = [5, 6, 7, 8, 9]
    assert np.degrees(np.abs(fixed[:, checked] - q[:, checked])).max() < 2.0
    assert mvn_table({}, {}) == MVN_TO_Q


def test_simulated_streams_over_udp_reach_the_verdicts():
    """hw_sim's streamer, wrong on purpose, through the real receiver and sample joiner."""
    t_grid = np.arange(0, 30, 0.01)
    q = _motion(t_grid)
    segments, joints = mvn_segments_from_q(q), mvn_joint_angles_from_q(q)

    def pose_source(t: float):
        i = min(int(t * 100), t_grid.size - 1)
        return {s: v[i] for s, v in segments.items()}, {}, {pc: v[i] for pc, v in joints.items()}

    warnings: list[str] = []
    cross = PoseCrossCheck(q_from_mvn_joint_angles, warnings.append, stride=1)
    joiner = MvnSampleJoiner()
    lock = threading.Lock()

    def on_pose(sample):
        with lock:
            for whole in joiner.join(sample):
                cross.add(whole)

    port = free_udp_port()
    receiver = MvnReceiver(on_pose, host="127.0.0.1", port=port)
    receiver.start()
    streamer = MvnStreamer(pose_source, host="127.0.0.1", port=port, rate_hz=100, joint_angle_errors=ERRORS)
    try:
        streamer.start()
        deadline = time.monotonic() + 60
        while cross.check.n < 1000 and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        streamer.stop()
        receiver.stop()
    report = cross.report()
    assert report is not None and report["samples"] >= 1000 and report["errors"] == 0
    assert report["joints"]["elbow_flexion"]["verdict"] == "sign_flipped"
    assert report["joints"]["shoulder_abduction"]["verdict"] == "offset"
    assert any("elbow_flexion" in w for w in warnings) and any("shoulder_abduction" in w for w in warnings)


@pytest.fixture(scope="module")
def wrong_session(tmp_path_factory):
    """A scripted simulated session (daemon and lab in this process) with the MVN joint angles wrong on purpose."""
    tmp = tmp_path_factory.mktemp("mvn")
    cfg = load_config()
    cfg = dataclasses.replace(
        cfg,
        sensors=tuple(dataclasses.replace(s, output_rate_hz=100) for s in cfg.sensors),
        control=dataclasses.replace(cfg.control, socket_path=tmp / "ctl.sock"),
        processing=dataclasses.replace(cfg.processing, sync_max_wait_ms=250.0),
    )
    lab = SimulatedLab(cfg, pair=1, task="cup", duration_s=20.0)
    sim_config = lab.start()
    lab.mvn.joint_angle_errors = {pc: (np.array(s), np.array(o)) for pc, (s, o) in ERRORS.items()}
    from daq.commands.acquisition import run_script

    try:
        with clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed):
            daemon = Daemon(sim_config, NO_CALIBRATION, tmp / "sessions", simulated=True)
            daemon.start()
            try:
                result = run_script(daemon, lab, sim_config.control.socket_path, progress=False)
                status = daemon.status()
                record = daemon.diagnostics_record()
            finally:
                daemon.stop()
    finally:
        lab.stop()
    return {"tmp": tmp, "path": result["path"], "status": status, "record": record, "warnings": daemon.warnings}


def test_the_daemon_reports_the_cross_check_and_warns(wrong_session):
    status = wrong_session["status"]["mvn_check"]
    assert status["joints"]["elbow_flexion"]["verdict"] == "sign_flipped", status
    assert status["joints"]["shoulder_abduction"]["verdict"] == "offset"
    assert wrong_session["record"]["mvn_check"]["joints"]["elbow_flexion"]["verdict"] == "sign_flipped"
    texts = " | ".join(wrong_session["warnings"])
    assert "elbow_flexion" in texts and "flipped" in texts and "shoulder_abduction" in texts
    assert "rhhi calibrate mvn" in texts
    # and in the session file's /diagnostics
    from daq.recording import read_session

    diagnostics = read_session(wrong_session["path"]).diagnostics
    assert any((d.get("mvn_check") or {}).get("joints", {}).get("elbow_flexion") for _, d in diagnostics)


def test_calibrate_mvn_writes_the_signs_and_offsets_and_the_daemon_applies_them(wrong_session, capsys):
    out = wrong_session["tmp"] / "calibration.toml"
    assert main(["calibrate", "mvn", wrong_session["path"], "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "elbow_flexion: sign_flipped" in printed and "wrote MVN signs and offsets" in printed
    cal = load_calibration(out)
    assert cal.mvn is not None and cal.mvn.signs["elbow_flexion"] == -1
    assert cal.mvn.offsets_deg["shoulder_abduction"] == pytest.approx(-OFFSET_DEG, abs=1.0)
    assert all(cal.mvn.signs[j] == 1 for j in cal.mvn.signs if j != "elbow_flexion")
    # with the file's table the recorded joint angles map onto the segments' q
    q = _motion(np.arange(0, 5, 0.01))
    fixed = q_from_mvn_joint_angles(_wrong_joint_angles(q), table=cal.mvn.table())
    assert np.degrees(np.abs(fixed[:, 5:] - q[:, 5:])).max() < 2.0
    # a second estimate with the file in place finds nothing left to change
    assert main(["calibrate", "mvn", wrong_session["path"], "--out", str(out), "--dry-run"]) == 0
    again = capsys.readouterr().out
    assert "sign_flipped" not in again and "offset (" not in again, again


def test_calibrate_mvn_refuses_a_session_without_both_streams(tmp_path, capsys):
    from daq.recording import SessionWriter

    path = tmp_path / "empty.mcap"
    with SessionWriter(path, {"pair": "1", "task": "reach_cup"}):
        pass
    assert main(["calibrate", "mvn", str(path), "--out", str(tmp_path / "c.toml")]) == 2
    err = capsys.readouterr().err
    assert "no MVN samples" in err and "\n" not in err.strip()
    assert not (tmp_path / "c.toml").exists()
    assert main(["calibrate", "mvn", str(tmp_path / "missing.mcap")]) == 2


_values = st.one_of(st.integers(-3, 3), st.floats(allow_nan=True), st.text(max_size=5), st.booleans(), st.none())


@settings(max_examples=150, deadline=None)
@given(
    signs=st.dictionaries(st.sampled_from([*JOINT_NAMES, "elbow", ""]), _values, max_size=3),
    offsets=st.dictionaries(st.sampled_from([*JOINT_NAMES, "x"]), _values, max_size=3),
)
def test_any_mvn_table_in_a_calibration_file_is_read_or_one_line_error(signs, offsets):
    from daq.calibration_file import Calibration
    from daq.errors import CalibrationFileError

    doc = {
        "schema_version": 1,
        "mvn": {
            "measured_at": "2026-12-17T09:00:00Z",
            "method": "rhhi calibrate mvn",
            "signs": {k: v for k, v in signs.items() if v is not None},
            "offsets_deg": {k: v for k, v in offsets.items() if v is not None},
        },
    }
    try:
        cal = Calibration.from_mapping(doc, "cal.toml")
    except CalibrationFileError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("cal.toml: mvn")
        return
    assert cal.mvn is not None
    assert set(cal.mvn.signs.values()) <= {-1, 1}
    cal.mvn.table()  # a table the body model takes
