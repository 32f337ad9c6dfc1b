"""`rhhi sim cohort`: session files in the daemon's format, reproducible, matching the ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daq import recording
from daq.body import q_from_mvn_joint_angles, q_from_mvn_segments
from daq.rotations import matrix_to_quat
from hw_sim import cohort as co
from hw_sim import scenario as sc
from hw_sim import wrenches as wr
from rhhi.cli import main
from rhhi.wiring import CalibrationProcedures

SEED = 11


def text_tol(decimals: int) -> float:
    """The largest error of a value printed with `decimals` decimals (the recording's text format)."""
    return 0.5 * 10.0**-decimals + 1e-12


TOL_Q = text_tol(recording.DECIMALS_ANGLE)
TOL_QDOT = text_tol(recording.DECIMALS_RATE)
TOL_TAU = text_tol(recording.DECIMALS_TORQUE)
# MVN: q recomposed from rounded angles / quaternions (the trunk from four rounded quarter rotations)
TOL_MVN_Q = 10 * max(np.radians(text_tol(recording.DECIMALS_DEG)), text_tol(recording.DECIMALS_MVN_QUAT))


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Path:
    """A one-pair P1 cohort, written by the CLI."""
    d = tmp_path_factory.mktemp("cohort")
    assert (
        main(["sim", "cohort", "--pairs", "1", "--seed", str(SEED), "--out", str(d), "--tasks", "P1", "--no-progress"])
        == 0
    )
    assert sorted(p.name for p in d.iterdir()) == ["pair01_P1_reach_cup.mcap"]
    return d / "pair01_P1_reach_cup.mcap"


@pytest.fixture(scope="module")
def session(written) -> recording.Session:
    return recording.read_session(written)


@pytest.fixture(scope="module")
def pair() -> sc.PairSpec:
    return sc.make_pair(SEED, 1)


@pytest.fixture(scope="module")
def body(pair):
    return sc.patient_body(pair)


@pytest.fixture(scope="module")
def simulated(pair, body) -> co.SimSession:
    return co.build_session(pair, "P1", body, calibrator=CalibrationProcedures())  # as `rhhi sim cohort`


def test_session_has_the_recorded_topics_and_metadata(session, pair):
    topics = set(session.message_counts)
    expected = {"/interaction", "/events", "/xsens/mvn/pose", "/ground_truth/tau", "/tf", "/diagnostics"}
    expected |= {f"/rft/{s}/wrench" for s in wr.SENSOR_NAMES} | {f"/xsens/imu/{s}" for s in wr.SENSOR_NAMES}
    assert expected <= topics
    n = session.interaction["t_ns"].shape[0]
    for s in wr.SENSOR_NAMES:
        assert session.wrench[s]["t_ns"].shape[0] == n == session.imu[s]["t_ns"].shape[0]  # (blocks of samples)
    assert session.metadata["persona"] == "P1" and session.metadata["task"] == "reach_cup"
    assert session.metadata["subject"]["height_m"] == pytest.approx(pair.height_m)
    assert session.metadata["simulated"] is True
    cuffs = session.metadata["ground_truth"]["wrench_model"]["cuffs"]
    assert [c["mass_kg"] for c in cuffs] == [c.mass_kg for c in wr.DEFAULT_CUFFS]
    assert np.all(np.diff(session.interaction["t_ns"]) == 10_000_000)  # the 100 Hz grid


def test_events_follow_the_protocol(session):
    kinds = [e.kind for e in session.events]
    assert kinds[0] == "session.start" and kinds[-1] == "session.stop"
    assert kinds.count("trial.start") == kinds.count("trial.stop") == 24
    assert kinds.count("bias.capture") == 6 and kinds.count("mark") == 24 * 3
    # each variation: its bias is captured before its first trial starts
    spec = sc.TASKS["P1"]
    for v in spec.variations:
        capture = next(e for e in session.events if e.kind == "bias.capture" and e.fields["variation"] == v.label)
        first = next(e for e in session.events if e.kind == "trial.start" and e.fields["variation"] == v.label)
        assert capture.t_ns < first.t_ns
        assert np.asarray(capture.fields["bias"]).shape == (3, 6)
    labels = [t.variation for t in session.trials]
    assert labels == [v.label for v in spec.variations for _ in range(4)]
    assert [t.repetition for t in session.trials] == [1, 2, 3, 4] * 6


def test_trials_read_back_are_the_generated_ones(session, pair, body):
    for k in (0, 9, 23):
        got = session.trials[k]
        want = sc.generate_trial(pair, "P1", k // 4 + 1, k % 4 + 1, body)
        assert got.q.shape == want.q.shape
        # /interaction holds the daemon's on-line q (MVN's, causally filtered): near the truth, not it
        rms = np.sqrt(np.mean((got.q - want.q) ** 2, axis=0))
        assert np.all(rms < 0.05) and np.any(rms > 1e-3)
        np.testing.assert_allclose(got.tau_true, want.tau, atol=TOL_TAU, rtol=0)
        assert got.task_points.tolist() == want.task_points.tolist()
        assert got.task_point_ids.tolist() == [0, 1, 2]


def test_recorded_torques_match_the_ground_truth_within_noise_and_bias_drift(simulated, body):
    from daq.processing import StreamingLowpass

    s = simulated
    r = s.readings
    np.testing.assert_allclose(r.measured, r.interaction + r.gravity + r.bias + r.noise)
    # /interaction is the daemon's causal chain; the truth through the same causal 10 Hz filter
    truth = StreamingLowpass(4, 10.0, 100.0).process(s.tau_true)
    in_trials = np.zeros(s.t_s.shape[0], dtype=bool)
    starts = [i for i, kind, _ in s.events if kind == "trial.start"]
    stops = [i for i, kind, _ in s.events if kind == "trial.stop"]
    for a, b in zip(starts, stops, strict=True):
        in_trials[a : b + 1] = True
    rms = np.sqrt(np.mean((s.tau - truth)[in_trials] ** 2, axis=0))
    assert np.all(rms < 0.25)  # N·m per joint in the trials, all error sources together
    assert np.abs(s.tau_true).max() > 2.0  # vs peaks of several N·m


def test_device_topics_are_consistent(session, simulated, body):
    div = wr.SensorSpec().dividers
    for k, name in enumerate(wr.SENSOR_NAMES):
        w = session.wrench[name]
        np.testing.assert_allclose(w["wrench"], w["raw"] / div, atol=1e-9)
        np.testing.assert_array_equal(w["raw"], simulated.readings.raw[:, k])
        quat = session.imu[name]["quaternion"]
        np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-6)
    rot = matrix_to_quat(simulated.tracker[::500])  # what the trackers report (with their errors)
    np.testing.assert_allclose(
        session.imu["forearm"]["quaternion"][::500], rot[:, 2], atol=text_tol(recording.DECIMALS_QUAT)
    )
    pose = session.pose
    assert len(pose["segment_ids"]) == 9 and len(pose["joints"]) == 7
    for i in (0, 4000, 9000):
        joints = {pc: pose["joint_angles_deg"][i, j] for j, pc in enumerate(pose["joints"])}
        np.testing.assert_allclose(q_from_mvn_joint_angles(joints), simulated.q_mvn[i], atol=TOL_MVN_Q)
        segs = {int(sid): pose["quaternions"][i, j] for j, sid in enumerate(pose["segment_ids"])}
        np.testing.assert_allclose(q_from_mvn_segments(segs), simulated.q_mvn[i], atol=TOL_MVN_Q)


def test_quaternions_from_rotations_round_trip():
    rng = np.random.default_rng(0)
    quat = rng.normal(size=(500, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat *= np.sign(quat[:, :1])
    w, x, y, z = quat.T
    rot = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    np.testing.assert_allclose(matrix_to_quat(rot), quat, atol=1e-12)


def test_same_seed_gives_the_same_cohort_bit_for_bit(session, pair, body, simulated):
    again = co.build_session(pair, "P1", body, calibrator=CalibrationProcedures())
    for name in ("t_s", "q", "qdot", "tau_true", "tau", "wrenches", "q_mvn", "tracker"):
        assert np.array_equal(getattr(again, name), getattr(simulated, name)), name
    assert np.array_equal(again.readings.raw, simulated.readings.raw)
    # The file holds exactly that session (to the recording's fixed decimals): writing is a
    # pure function of it and of fixed clock offsets, so the same seed gives the same file content.
    np.testing.assert_array_equal(session.interaction["t_ns"], simulated.t_ns)
    np.testing.assert_allclose(session.interaction["q"], simulated.online.q, atol=TOL_Q, rtol=0)
    assert again.calibration.to_toml() == simulated.calibration.to_toml() == session.calibration_toml
    np.testing.assert_allclose(session.interaction["tau"], simulated.tau, atol=TOL_TAU, rtol=0)
    np.testing.assert_allclose(session.ground_truth["tau"], simulated.tau_true, atol=TOL_TAU, rtol=0)
    assert session.wall_minus_monotonic_ns == co.WALL_MINUS_MONOTONIC_NS
    assert [(e.kind, e.t_ns) for e in session.events] == [(k, int(simulated.t_ns[i])) for i, k, _ in simulated.events]
    different = co.build_session(sc.make_pair(SEED + 1, 1), "P1")
    assert different.q.shape != simulated.q.shape or not np.array_equal(different.q, simulated.q)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--pairs", "0"], "--pairs: expected a number of pairs in [1, 10000]"),
        (["--tasks", "P9"], "task: expected one of"),
        (["--jobs", "0"], "--jobs: expected a number of workers in [1, 64]"),
    ],
)
def test_bad_cli_input_is_one_line_and_status_2(tmp_path, capsys, argv, message):
    assert _status(["sim", "cohort", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def _status(argv):
    """main's status, or the parser's (a bad number is refused by argparse: SystemExit 2)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_out_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["sim", "cohort", "--out", str(f), "--pairs", "1"]) == 2
    assert "expected a directory" in capsys.readouterr().err


def test_sim_help_lists_its_actions(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "cohort", "--help"])
    assert exc.value.code == 0
    assert "--pairs" in capsys.readouterr().out


# --------------------------------------------------------------------------- rhhi sim run


def test_session_sources_follow_the_session(simulated, body):
    sources = co.SessionSources(simulated, body)
    i = 1234
    t = simulated.t_s[i]
    np.testing.assert_allclose(sources.wrench(2, t), simulated.readings.measured[i, 2], atol=1e-9)
    np.testing.assert_allclose(sources.q(t + 0.005), 0.5 * (simulated.q[i] + simulated.q[i + 1]), atol=1e-12)
    quats, positions, joints = sources.pose(t)
    np.testing.assert_allclose(q_from_mvn_segments(quats), simulated.q[i], atol=1e-9)
    np.testing.assert_allclose(q_from_mvn_joint_angles(joints), simulated.q[i], atol=1e-9)
    assert set(positions) == set(quats)
    np.testing.assert_allclose(np.linalg.norm(sources.orientation(0, t + 0.003)), 1.0)
    np.testing.assert_allclose(sources.wrench(1, t + sources.duration_s), sources.wrench(1, t))  # it repeats


def test_sim_run_serves_the_configured_lab(tmp_path):
    import os
    import select
    import socket
    import threading
    import time

    import can

    from daq.config import load_config
    from hw_sim.cli import run_lab

    mvn_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mvn_sock.bind(("127.0.0.1", 0))
    mvn_sock.settimeout(2.0)
    channel = f"sim-run-{os.getpid()}-{time.monotonic_ns()}"
    path = tmp_path / "lab.toml"
    path.write_text(
        f'[can]\ninterface = "virtual"\nchannel = "{channel}"\n'
        f"[xsens.mvn]\nport = {mvn_sock.getsockname()[1]}\n"
        "[subject]\nheight_m = 1.62\nmass_kg = 55.0\n"
    )
    config = load_config(path)
    host = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    ready = threading.Event()
    ports: dict[str, str] = {}
    result: dict[str, int] = {}

    def on_ready(p: dict[str, str]) -> None:
        ports.update(p)
        ready.set()

    def runner() -> None:
        result.update(run_lab(config, pair=1, seed=3, task="P1", stop=stop, on_ready=on_ready))

    thread = threading.Thread(target=runner, daemon=True)
    thread.start()
    try:
        assert ready.wait(60.0)
        assert set(ports) == {"clavicle", "upper_arm", "forearm"}
        fd = os.open(ports["forearm"], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        for s in config.sensors:
            host.send(
                can.Message(arbitration_id=s.command_id, data=bytes([0x0B, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False)
            )
        frames: dict[int, list[bytes]] = {}
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            msg = host.recv(timeout=0.1)
            if msg is not None:
                frames.setdefault(msg.arbitration_id, []).append(bytes(msg.data))
        forearm = config.sensor("forearm")
        tx1, tx2 = frames[forearm.tx1_id], frames[forearm.tx2_id]
        assert len(tx1) > 100 and abs(len(tx1) - len(tx2)) <= 1  # ~200 Hz default rate
        raw = np.frombuffer(tx1[-1][1:8] + tx2[-1][:5], dtype=">i2").astype(float)
        wrench = raw / np.array([50.0] * 3 + [1000.0] * 3)
        # still during the lead-in and bias capture: the cuff's weight (plus bias), ~0.29 kg x g
        assert 1.0 < np.linalg.norm(wrench[:3]) < 10.0
        serial = b""
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and b"\xfa\xff\x36" not in serial:
            if select.select([fd], [], [], 0.1)[0]:
                serial += os.read(fd, 4096)
        os.close(fd)
        assert b"\xfa\xff\x3e" in serial or b"\xfa\xff\x36" in serial  # WakeUp, then MTData2
        datagram, _ = mvn_sock.recvfrom(65536)
        assert datagram[:6] in (b"MXTP02", b"MXTP20")
    finally:
        stop.set()
        thread.join(10.0)
        host.shutdown()
        mvn_sock.close()
    assert result["can_frames"] > 200 and result["mvn_datagrams"] > 0


def test_sim_run_rejects_bad_input(tmp_path, capsys):
    assert main(["sim", "run", "--config", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    assert _status(["sim", "run", "--config", str(tmp_path / "x.toml"), "--speed", "0"]) == 2  # the parser's
    assert "--speed" in capsys.readouterr().err


def _mask_writer_start_time(data: bytes) -> bytes:
    """Blank the writer's own start stamp (rhhi.time start_wall_ns / start_utc, real time of writing)."""
    import re

    data = re.sub(rb"(start_wall_ns\x13\x00\x00\x00)\d{19}", rb"\g<1>" + b"0" * 19, data)
    return re.sub(rb"(start_utc\x14\x00\x00\x00)[0-9T:Z-]{20}", rb"\g<1>" + b"0" * 20, data)


def test_the_same_seed_gives_the_same_file_bytes(written, simulated, body, tmp_path):
    again = co.write_session(simulated, tmp_path / "again.mcap", body)
    a, b = written.read_bytes(), again.read_bytes()
    assert len(a) == len(b)
    differing = sum(x != y for x, y in zip(a, b, strict=True))
    assert differing <= 40  # only the writer's start stamp (digits of a time) may differ
    assert _mask_writer_start_time(a) == _mask_writer_start_time(b)


def test_the_whole_batch_block_encoders_write_the_reference_file(
    written, session, simulated, body, tmp_path, monkeypatch
):
    """The batch writes' whole-batch block encoders (daq.recording.bulk) against binary's one call per block:
    the same file (but for the writer's start stamp), read back to the same arrays."""
    from daq.recording import bulk

    monkeypatch.setattr(bulk, "_imu_blocks", bulk.imu_blocks_one_by_one)
    monkeypatch.setattr(bulk, "_wrench_blocks", bulk.wrench_blocks_one_by_one)
    monkeypatch.setattr(bulk, "_pose_blocks", bulk.pose_blocks_one_by_one)
    reference = co.write_session(simulated, tmp_path / "reference.mcap", body)
    assert _mask_writer_start_time(reference.read_bytes()) == _mask_writer_start_time(written.read_bytes())
    again = recording.read_session(reference)

    def same(a, b, where):
        if isinstance(a, dict):
            assert sorted(a) == sorted(b), where
            for k in a:
                same(a[k], b[k], f"{where}.{k}")
        else:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)

    for name in ("wrench", "imu", "pose", "interaction", "ground_truth"):
        same(getattr(session, name), getattr(again, name), name)
    assert session.message_counts == again.message_counts
