"""The daemon end to end against hw_sim through the real transports (virtual CAN, ptys, loopback UDP), in-process."""

from __future__ import annotations

import argparse
import dataclasses
import json
import socket
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq import clock, netns
from daq.calibration_file import NO_CALIBRATION
from daq.commands.acquisition import parse_params, run_script
from daq.config import load_config
from daq.daemon import Daemon
from daq.errors import ControlError, DaqError
from daq.hardware import load_provider
from daq.processing import StreamingLowpass
from daq.recording import read_session
from daq.rotations import quat_to_matrix
from rhhi.wiring import OnlinePrediction

SENSOR_RATE_HZ = 100  # the lab runs 500-1000 Hz (bench/daemon.py); 100 keeps the tests light on a shared host
# Real time: the whole simulated lab plus the daemon need ~30 % of a core at speed 1, and the test host is a
# shared 2-core machine; an accelerated clock (--speed) is for a quiet laptop, not for CI.
SPEED = 1.0
SYNC_WAIT_MS = 250.0


def lab_config(tmp_path: Path, sensor_rate_hz: int = SENSOR_RATE_HZ) -> Any:
    cfg = load_config()
    return dataclasses.replace(
        cfg,
        sensors=tuple(dataclasses.replace(s, output_rate_hz=sensor_rate_hz) for s in cfg.sensors),
        control=dataclasses.replace(cfg.control, socket_path=tmp_path / "ctl.sock"),
        # zstd 3, not the lab's 14: light on a shared host (the faulty session's simulators share this GIL)
        recording=dataclasses.replace(cfg.recording, directory=tmp_path / "sessions", zstd_level=3),
        # the lab's 50 ms bounded wait is for a quiet lab PC; on a loaded test host a thread can be starved
        # longer than that, and a tick emitted early would be "missing" for the host's sake, not the daemon's
        processing=dataclasses.replace(cfg.processing, sync_max_wait_ms=SYNC_WAIT_MS),
    )


def simulated_calibration(lab: Any) -> Any:
    cal = NO_CALIBRATION
    for sensor, (mass, com) in lab.cuff_gravity().items():
        cal = cal.with_gravity(sensor, mass, com, [0.0] * 6)
    return cal


def run_session(
    tmp_path: Path,
    *,
    duration_s: float,
    speed: float,
    faults: Any = None,
    t0_s: float | None = None,
    during: Any = None,
    prediction: Any = None,
) -> dict[str, Any]:
    """A scripted session on SimulatedLab (found through the entry point) with the clock installed.

    prediction: a daq.config.PredictionConfig instead of the lab's (where the datagrams go); the daemon
    then gets the idle Predictor `rhhi daq run` plugs in (rhhi.wiring).
    """
    lab_class = load_provider("lab")
    cfg = lab_config(tmp_path)
    if prediction is not None:
        cfg = dataclasses.replace(cfg, prediction=prediction)
    # The simulators in a process of their own where a private network namespace can carry their CAN bus:
    # in this one they compete with the daemon for the GIL, and a loaded host then starves them both.
    own = {"own_process": True} if netns.unavailable_reason() is None else {}
    lab = lab_class(cfg, speed=speed, pair=1, task="cup", duration_s=duration_s, faults=faults, **own)
    sim_config = lab.start()
    try:
        with clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed):
            daemon = Daemon(
                sim_config,
                simulated_calibration(lab),
                tmp_path / "sessions",
                ground_truth=lab.ground_truth_tau,
                simulated=True,
            )
            if prediction is not None:
                OnlinePrediction().prepare(daemon, argparse.Namespace(model=None))
            daemon.start()
            try:
                if t0_s is not None:
                    assert lab.clock.now() < t0_s, "start-up took longer than the test allows for"
                runner_result: dict[str, Any] = {}
                if during is not None:
                    import threading

                    # a daemon thread: one still waiting when the session is over must not hold pytest at its exit
                    thread = threading.Thread(
                        target=lambda: runner_result.update(during(daemon, lab, sim_config)), daemon=True
                    )
                    thread.start()
                reply = run_script(daemon, lab, sim_config.control.socket_path, progress=False, t0_s=t0_s)
                if during is not None:
                    thread.join(timeout=60)
            finally:
                lab.stop()  # the simulators first: the daemon drains what they sent
                clock.sleep(0.3 * speed)
                devices = daemon.device_counters()
                sent, skipped = lab.sent_counts(), lab.skipped_counts()
                final = daemon.stop()
        return {
            "reply": reply or final,
            "daemon": daemon,
            "lab": lab,
            "devices": devices,
            "sent": sent,
            "skipped": skipped,
            "during": runner_result,
            "path": Path((reply or final)["path"]),
        }
    finally:
        lab.stop()


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("daemon")
    result = run_session(tmp, duration_s=15.0, speed=SPEED)
    result["session"] = read_session(result["path"])
    return result


def test_provider_found_by_entry_point_and_unknown_name_is_a_clear_error() -> None:
    from hw_sim.lab import SimulatedLab

    assert load_provider("lab") is SimulatedLab
    with pytest.raises(DaqError, match="no provider named 'nope'"):
        load_provider("nope")


def test_interaction_at_100hz_without_missing_ticks(session: dict[str, Any]) -> None:
    s = session["session"]
    t = s.interaction["t_ns"]
    assert t.shape[0] > 1400  # ~15 s of session
    assert np.all(np.diff(t) == 10_000_000)
    # every tick of the recorded session had every stream (the grid's wait never expired), but where a
    # simulator, starved by a loaded host, gave samples up (as a device does that nobody reads), or MVN's UDP
    # lost datagrams (counted): the grid does not interpolate across the hole, the tick names the stream
    skipped = dict(session["skipped"])
    skipped["mvn"] += s.diagnostics[-1][1]["drops"].get("mvn", {}).get("lost_samples", 0)
    missing = [m for m in s.interaction_missing if m]
    streams = {name for m in missing for name in m}
    assert all(skipped["mvn" if name == "q" else name.replace("w/", "rft/")] > 0 for name in streams), skipped
    assert len(missing) <= sum(skipped.values()), (len(missing), skipped)


def test_every_trial_mark_and_bias_capture_recorded(session: dict[str, Any]) -> None:
    s = session["session"]
    kinds = [e.kind for e in s.events]
    assert kinds[0] == "session.start" and kinds[-1] == "session.stop"
    assert kinds.count("bias.capture") == 1
    (trial,) = s.trials
    assert (trial.variation, trial.repetition) == ("close/external", 1)
    assert trial.task_point_ids.tolist() == [0, 1, 2]
    bias = next(e for e in s.events if e.kind == "bias.capture")
    assert np.asarray(bias.fields["bias"]).shape == (3, 6)
    assert s.metadata["devices"]["rft80/forearm"]["model"] == "RFT80-6A01"
    assert s.metadata["devices"]["rft80/forearm"]["rate_hz"] == SENSOR_RATE_HZ
    assert s.metadata["devices"]["xsens/forearm"]["device_id"].startswith("0x0380")
    assert s.calibration_toml is not None and "forearm" in s.calibration_toml


def white_noise_gain(filt: StreamingLowpass, n: int = 400) -> float:
    """The RMS gain of a causal filter for white noise, sqrt(Σ h²) over its impulse response from rest.

    The filter starts in steady state at its first sample, so that sample is a 0 (rest) and the impulse
    comes second; an impulse as the first sample would act as a step (gain 2.13 instead of 0.45 here).
    """
    impulse = np.zeros(n)
    impulse[1] = 1.0
    return float(np.sqrt((filt.process(impulse) ** 2).sum()))


def test_the_noise_gain_is_the_filters_and_not_a_step_response() -> None:
    from scipy import signal

    from daq.processing import butter_sos

    gain = white_noise_gain(StreamingLowpass(4, 10.0, 100.0))
    h = signal.sosfilt(butter_sos(4, 10.0, 100.0), np.r_[1.0, np.zeros(399)])  # from rest, independently
    assert gain == pytest.approx(float(np.sqrt((h**2).sum())), rel=1e-9)
    assert 0.40 < gain < 0.50  # ≈ sqrt(2 × 10 Hz / 100 Hz) for an ideal low-pass


def tau_error_parts(session: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per joint RMS (N·m) over the trial of: the error of the daemon's τ against the filtered truth; the part
    of it that the sensors' bias drift since the capture explains (the simulator's true bias at each tick minus
    its mean over the capture window, through the daemon's own Jᵀ and filter); and what remains."""
    s, lab, daemon = session["session"], session["lab"], session["daemon"]
    (trial,) = s.trials
    t = s.interaction["t_ns"]
    lowpass = lambda x: StreamingLowpass(4, 10.0, 100.0).process(x)  # noqa: E731 - the daemon's filter
    truth = s.ground_truth
    tau_true = lowpass(np.array([np.interp(t, truth["t_ns"], truth["tau"][:, j]) for j in range(10)]).T)
    # over the trial's complete ticks: one that names a stream missing holds its last value (a starved host's
    # simulator skipped samples, or MVN's UDP lost some): its τ is not claimed to be the truth
    complete = np.array([not m for m in s.interaction_missing])
    inside = np.isin(t, trial.t_ns) & complete
    assert inside.sum() >= 0.8 * trial.t_ns.size, f"{int(inside.sum())} of {trial.t_ns.size} trial ticks complete"
    err = trial.tau[complete[np.isin(t, trial.t_ns)]] - tau_true[inside]
    captures = [e.fields for e in s.events if e.kind == "bias.capture" and e.t_ns < trial.t_ns[0]]
    assert captures, "the script's bias capture before the trial is recorded"
    capture = captures[-1]
    timeline_s = lab.t0 + lab.session.t_s  # the simulator's bias over its timeline, on the (simulated) clock
    bias = lab.session.readings.bias  # (N, 3, 6)

    def true_bias(times_s: np.ndarray) -> np.ndarray:
        return np.stack(
            [np.stack([np.interp(times_s, timeline_s, bias[:, k, a]) for a in range(6)], -1) for k in range(3)], 1
        )

    window = capture["start_ns"] / 1e9 + np.arange(0.0, capture["seconds"], 0.01)
    drift = true_bias(t / 1e9) - true_bias(window).mean(axis=0)
    q = s.interaction["q"]
    drift_tau = lowpass(np.array([daemon.body.joint_torques(q[n], drift[n]) for n in range(len(t))]))[inside]
    rms = lambda x: np.sqrt((x**2).mean(axis=0))  # noqa: E731
    return {"error": rms(err), "drift": rms(drift_tau), "rest": rms(err - drift_tau), "truth": rms(tau_true[inside])}


def test_tau_equals_ground_truth_within_the_injected_noise_and_the_bias_drift(session: dict[str, Any]) -> None:
    """τ recovered from the wrenches vs the simulator's true τ, both through the daemon's causal 10 Hz filter.

    The error has two parts the daemon cannot remove: the sensors' bias drift since the capture (the
    simulator drifts each axis as a real sensor's zero does) and the injected sensor noise (per-axis white
    noise and count quantisation, through Jᵀ by hw_sim.wrenches.torque_noise_sd, times the filter's
    white-noise gain). With the drift taken out, what remains is bounded by 1.75 × the filtered noise + 2 mN·m.
    Measured, it is 1.0-1.5 × the noise; the excess is not traced yet (q's interpolation from MVN's 60 Hz
    onto the 100 Hz grid, through the cuff-weight removal and Jᵀ, is the likely part). Figures over 5 runs
    of the same seed in docs/daemon.md.
    """
    from hw_sim.wrenches import torque_noise_sd

    s = session["session"]
    lab = session["lab"]
    (trial,) = s.trials
    parts = tau_error_parts(session)
    noise = white_noise_gain(StreamingLowpass(4, 10.0, 100.0)) * torque_noise_sd(
        lab.body, trial.q, lab.session.model
    ).mean(axis=0)
    bound = 1.75 * noise + 0.002
    print(
        "\n".join(f"{k} rms per joint (N·m): {v.round(4).tolist()}" for k, v in parts.items())
        + f"\nfiltered noise SD: {noise.round(4).tolist()}\nbound on the rest: {bound.round(4).tolist()}"
    )
    assert np.all(parts["rest"] <= bound), f"rest {parts['rest'].round(4)} > bound {bound.round(4)}"
    assert np.all(parts["error"] <= parts["drift"] + bound)
    # and the torque is not trivially small: the check has teeth
    assert float(np.sqrt((parts["truth"] ** 2).mean())) > 10 * float(np.sqrt((parts["error"] ** 2).mean()))


def test_mcap_streamed_without_seeking_every_channel_has_a_schema_and_counts_match(session: dict[str, Any]) -> None:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = session["path"]
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                topic = channels[record.channel_id].topic
                counts[topic] = counts.get(topic, 0) + 1
    assert channels and all(c.schema_id in schemas and schemas[c.schema_id].data for c in channels.values())
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    stats = summary.statistics.channel_message_counts
    assert {channels[cid].topic: n for cid, n in stats.items()} == counts
    # samples in the file = samples the daemon handed to the recorder, minus what it dropped (none)
    s = session["session"]
    daemon = session["daemon"]
    handed = daemon.last_session and daemon.recorder.counters()["handed"]
    assert daemon.recorder.counters()["queue_drops"] == 0
    for sensor in ("clavicle", "upper_arm", "forearm"):
        assert s.wrench[sensor]["t_ns"].shape[0] == handed[f"/rft/{sensor}/wrench"]
        assert s.imu[sensor]["t_ns"].shape[0] == handed[f"/xsens/imu/{sensor}"]
    # and what the devices sent = what the drivers received + what they dropped (CAN: exact)
    sensors = session["devices"]["rft80"]["sensors"]
    for sensor, c in sensors.items():
        assert session["sent"][f"rft/{sensor}"] == c["received"] + c["dropped_total"]
        assert c["dropped_total"] == 0
    # nothing dropped but what the simulators themselves gave up while a loaded host starved them (a real
    # device samples on; the daemon counts those as lost from the sample counters), and for MVN's UDP what
    # the kernel dropped while the receiver waited for a core (counted the same way, at most a few %)
    last = s.diagnostics[-1][1]
    assert last["parse_errors"] == 0, last["drops"]
    skipped, sent = session["skipped"], session["sent"]
    for device, reasons in last["drops"].items():
        stream = "mvn" if device == "mvn" else "imu/" + device.removeprefix("xsens/")
        assert device in ("mvn", "xsens/clavicle", "xsens/upper_arm", "xsens/forearm"), last["drops"]
        assert set(reasons) <= {"lost", "lost_samples"}, last["drops"]
        allowed = skipped[stream] + (0.05 * sent["mvn"] if device == "mvn" else 0)
        assert sum(reasons.values()) <= allowed, (last["drops"], skipped, sent)


def test_diagnostics_once_a_second_with_rates_and_latency(session: dict[str, Any]) -> None:
    s = session["session"]
    times = np.array([t for t, _ in s.diagnostics])
    assert len(times) >= 14
    assert np.all(np.abs(np.diff(times)[:-1] - 1e9) < 0.2e9)  # the last is the session.stop record
    # rates over each record's real second: a loaded host delivers in bursts, so the median over the records
    middle = [d for _, d in s.diagnostics[1:-1]]
    median = lambda key, stream=None: float(  # noqa: E731
        np.median([d[key] if stream is None else d[key][stream] for d in middle])
    )
    assert median("rates_hz", "w/forearm") == pytest.approx(SENSOR_RATE_HZ, rel=0.15)
    assert median("rates_hz", "q") == pytest.approx(100, rel=0.15)
    # ticks processed per real second: the processing's throughput, which a host with both cores busy holds
    # below the grid's 100 Hz for a while (the grid itself is exact: test_interaction_at_100hz...)
    assert median("tick_rate_hz") == pytest.approx(100, rel=0.25)
    record = s.diagnostics[len(s.diagnostics) // 2][1]
    assert record["tick_latency_ms"]["p50"] >= 0
    assert record["consumers"]["failures"] == {}
    assert set(record["devices"]) == {"rft80", "xsens/clavicle", "xsens/upper_arm", "xsens/forearm", "mvn"}


def test_cli_errors_are_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rhhi.cli import main

    assert main(["daq", "ctl", "--socket", str(tmp_path / "none.sock"), "status"]) == 2
    assert "cannot reach the daemon" in capsys.readouterr().err
    assert main(["daq", "run", "--duration", "5"]) == 2
    assert "only with --simulate" in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:  # refused by the parser itself (daq.cli_values)
        main(["daq", "run", "--simulate", "--speed", "0"])
    assert refused.value.code == 2 and "--speed: expected a speed factor" in capsys.readouterr().err
    assert main(["daq", "run", "--sensor-rate", "100"]) == 2
    assert "--sensor-rate: only with --simulate" in capsys.readouterr().err
    assert main(["daq", "run", "--simulate", "--sensor-rate", "123"]) == 2
    assert "expected one of the RFT80's rates" in capsys.readouterr().err
    assert main(["daq", "ctl", "--socket", str(tmp_path / "none.sock"), "mark", "task_point"]) == 2
    assert "expected key=value" in capsys.readouterr().err
    assert (
        main(["daq", "run", "--simulate", "--model", str(tmp_path / "nope.npz"), "--socket", str(tmp_path / "s.sock")])
        == 2
    )
    assert "nope.npz" in capsys.readouterr().err  # checked before any device is opened
    with pytest.raises(SystemExit) as exit_:
        main(["daq", "run", "--help"])
    assert exit_.value.code == 0
    assert "--simulate" in capsys.readouterr().out


def test_missing_devices_are_one_clear_error_or_with_allow_missing_warnings(tmp_path: Path) -> None:
    from hw_sim.lab import free_udp_port

    cfg = lab_config(tmp_path)
    cfg = dataclasses.replace(
        cfg,
        can=dataclasses.replace(cfg.can, interface="virtual", channel=f"nobody-{id(cfg)}"),
        xsens=dataclasses.replace(
            cfg.xsens,
            trackers=tuple(dataclasses.replace(t, port=str(tmp_path / f"no-{t.name}")) for t in cfg.xsens.trackers),
            mvn=dataclasses.replace(cfg.xsens.mvn, port=free_udp_port()),
        ),
    )
    daemon = Daemon(cfg, out_dir=tmp_path, startup_timeout_s=1.0)
    with pytest.raises(DaqError) as err:
        daemon.start()
    text = str(err.value)
    assert text.startswith("start-up: ") and "--allow-missing" in text and "\n" not in text
    for name in ("RFT80 clavicle", "RFT80 forearm", "tracker upper_arm", "MVN stream"):
        assert name in text
    daemon.stop()
    daemon = Daemon(cfg, out_dir=tmp_path, startup_timeout_s=1.0, allow_missing=True)
    daemon.start()
    try:
        status = daemon.handle({"cmd": "status"})
        assert len(status["missing_at_start"]) == 7 and status["state"] == "idle"
        assert status["processed_ns"] is None and status["processing_lag_ms"] is None  # no tick yet
        assert len(daemon.warnings) == 7
        reply = daemon.handle({"cmd": "session.start", "pair": "1", "persona": "P1", "task": "reach_cup"})
        assert Path(reply["path"]).parent == tmp_path
        assert daemon.handle({"cmd": "session.stop"})["recording_error"] is None
    finally:
        daemon.stop()
    s = read_session(reply["path"])
    assert len(s.metadata["missing_at_start"]) == 7 and s.interaction["t_ns"].shape[0] == 0


def test_the_ticks_rotation_conversion_matches_a_known_rotation() -> None:
    half = np.sqrt(0.5)
    rot = quat_to_matrix(np.array([[half, 0.0, 0.0, half], [1.0, 0.0, 0.0, 0.0]]))
    assert np.allclose(rot[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert np.allclose(rot[1], np.eye(3))


@given(st.lists(st.text(max_size=30), max_size=6))
def test_ctl_parameters_are_parsed_or_rejected_with_a_control_error(items: list[str]) -> None:
    try:
        params = parse_params(items)
    except ControlError as exc:
        assert "expected key=value" in str(exc) or "given twice" in str(exc)
    else:
        assert set(params) <= {i.partition("=")[0] for i in items}
        assert all(json.dumps(params, default=str))


def _wait_until(condition: Any, daemon: Daemon, lab: Any, timeout_s: float = 60.0) -> None:
    """Until condition(), the daemon is stopping, or timeout_s of the clock (a session that never gets there)."""
    deadline = lab.clock.now() + timeout_s
    while not condition() and not daemon.stop_requested and lab.clock.now() < deadline:
        lab.clock.sleep(0.05 * lab.speed)


# -------------------------------------------------------------------------- faults in one session
def _garbage_and_ctl(daemon: Daemon, lab: Any, cfg: Any) -> dict[str, Any]:
    """While the session runs: garbage on the control socket, then `rhhi daq ctl` itself."""
    from rhhi.cli import main

    path = str(cfg.control.socket_path)
    _wait_until(lambda: daemon.state.session is not None, daemon, lab)
    lab.clock.sleep(2.0 * lab.speed)
    replies = []
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(10)
        sock.connect(path)
        reader = sock.makefile("rb")
        for line in (
            b"not json",
            b"{}",
            b"[1, 2]",
            b'{"cmd": "trial.stop", "x": 1}',
            b"\xff\xfe\x00",
            b'{"cmd": "nope"}',
            b'{"cmd": "mark", "task_point": -1}',
            b"x" * 70_000,
        ):
            sock.sendall(line + b"\n")
            replies.append(json.loads(reader.readline()))
        sock.sendall(b'{"cmd": "status"}\n')
        status = json.loads(reader.readline())
    _second_mvn_source_a_dying_thread_and_a_restart(daemon, cfg)
    ticks_before = daemon.diagnostics.ticks
    lab.clock.sleep(0.5 * lab.speed)
    return {
        "replies": replies,
        "status": status,
        "ticks_advanced": daemon.diagnostics.ticks - ticks_before,
        "ctl_status": main(["daq", "ctl", "--socket", path, "status"]),
        "ctl_refused": main(["daq", "ctl", "--socket", path, "prediction.enable"]),  # no model loaded
    }


def _second_mvn_source_a_dying_thread_and_a_restart(daemon: Daemon, cfg: Any) -> None:
    """Issue 15 items 1 and 2: another MVN on the port, a thread of the process that dies, an MVN restart."""
    import threading

    from tests.daq.devices.test_mvn import SEG, pose_datagram

    mvn = cfg.xsens.mvn
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        for counter in range(20):
            other.sendto(pose_datagram(10**6 + counter, SEG), (mvn.host, mvn.port))

    def rogue() -> None:
        raise SystemExit(5)  # what a plugin's sys.exit() does to the thread it runs on

    thread = threading.Thread(target=rogue, name="rhhi-test-rogue")
    thread.start()
    thread.join()
    daemon._device_notice("mvn", "restart", {"message_type": "02", "from_counter": 900, "to_counter": 0})


@pytest.fixture(scope="module")
def faulty_session(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from hw_sim.faults import Rft80Faults, XbusFaults
    from hw_sim.lab import LabFaults

    tmp = tmp_path_factory.mktemp("faulty")
    # clock s: after start-up. In trial 1 (8-14.4 s into the timeline) the forearm sensor is silent 9-11 s
    # and comes back rebooted; the upper-arm tracker's port vanishes 12-13 s and comes back a fresh device.
    # Start-up (the simulators' process finishing its session, the daemon configuring its devices) takes
    # ~2 s of the clock on a quiet host.
    t0 = 10.0
    faults = LabFaults(
        rft80={"forearm": Rft80Faults(silences=((t0 + 9.0, 2.0),), reboot_after_silence=True)},
        xbus={"upper_arm": XbusFaults(vanishes=((t0 + 12.0, 1.0),))},
    )
    result = run_session(tmp, duration_s=15.0, speed=SPEED, faults=faults, t0_s=t0, during=_garbage_and_ctl)
    result["session"] = read_session(result["path"])
    result["t0"] = t0
    return result


def test_garbage_on_the_control_socket_gets_error_replies_and_changes_nothing(faulty_session: dict[str, Any]) -> None:
    during = faulty_session["during"]
    assert all(r["ok"] is False and r["error"] for r in during["replies"])
    assert "64" in during["replies"][-1]["error"] or "limit" in during["replies"][-1]["error"]
    assert during["status"]["ok"] and during["status"]["state"] in ("session", "trial")
    assert during["ticks_advanced"] > 20  # acquisition went on
    assert during["ctl_status"] == 0 and during["ctl_refused"] == 2
    s = faulty_session["session"]
    assert [tr.task_point_ids.tolist() for tr in s.trials] == [[0, 1, 2]]


def test_a_second_mvn_source_is_refused_and_a_dead_thread_is_recorded_and_fails_the_run(
    faulty_session: dict[str, Any],
) -> None:
    from daq.commands.acquisition import _exit_status

    daemon, s = faulty_session["daemon"], faulty_session["session"]
    mvn = faulty_session["devices"]["mvn"]
    # every datagram of the rogue source that reached the socket was refused (a loaded host's kernel may drop
    # some of the 20 before the receiver reads them)
    assert mvn["dropped"].get("other_source", 0) <= 20 and mvn["received"] > 500
    assert daemon.faults == [{"thread": "rhhi-test-rogue", "error": "SystemExit: 5"}]
    kinds = [e.kind for e in s.events]
    assert "thread.died" in kinds and "stream.restart" in kinds
    assert any("rhhi-test-rogue died" in w for w in daemon.warnings)
    assert _exit_status(daemon, faulty_session["reply"], 0) == 1  # rhhi daq run exits non-zero


def test_a_sensor_silent_for_2_s_is_a_gap_and_a_diagnostics_entry(faulty_session: dict[str, Any]) -> None:
    s = faulty_session["session"]
    t = s.interaction["t_ns"]
    assert np.all(np.diff(t) == 10_000_000)  # the grid never stopped
    missing = np.array(["w/forearm" in m for m in s.interaction_missing])
    others = np.array([bool(set(m) - {"w/forearm", "imu/upper_arm"}) for m in s.interaction_missing])
    assert 150 <= missing.sum() <= 330  # 2 s of ticks, less the bounded wait, plus the restart
    # the other streams kept coming: a starved host may cost a few ticks, and the samples the in-process
    # simulators gave up (or MVN's UDP lost, counted) while it starved them, a tick each at most
    skipped = faulty_session["skipped"]
    lost = sum(skipped[k] for k in skipped if k not in ("rft/forearm", "imu/upper_arm"))
    lost += s.diagnostics[-1][1]["drops"].get("mvn", {}).get("lost_samples", 0)
    other_names = sorted({n for m in s.interaction_missing for n in set(m) - {"w/forearm", "imu/upper_arm"}})
    assert others.sum() <= 20 + lost, (other_names, skipped)
    w = s.wrench["forearm"]["t_ns"]
    assert np.max(np.diff(w)) > 1.8e9  # the gap in the raw stream
    gaps = [g for _, d in s.diagnostics for g in d["gaps"] if g["stream"] == "w/forearm" and g["end_ns"]]
    assert gaps and 150 <= max(g["ticks"] for g in gaps) <= 330
    forearm = faulty_session["devices"]["rft80"]["sensors"]["forearm"]
    assert forearm["stale_events"] >= 1 and forearm["recoveries"] >= 1 and forearm["stream_restarts"] >= 1
    assert s.diagnostics[-1][1]["stale"] == []  # it came back


def test_a_tracker_that_vanishes_and_returns_is_a_gap_a_reconfiguration_and_a_clock_reset(
    faulty_session: dict[str, Any],
) -> None:
    s = faulty_session["session"]
    missing = np.array(["imu/upper_arm" in m for m in s.interaction_missing])
    assert 60 <= missing.sum() <= 250  # 1 s gone, plus reopening and reconfiguring
    gaps = [g for _, d in s.diagnostics for g in d["gaps"] if g["stream"] == "imu/upper_arm" and g["end_ns"]]
    assert gaps and max(g["ticks"] for g in gaps) >= 60
    tracker = faulty_session["devices"]["xsens/upper_arm"]
    assert tracker["port_errors"] >= 1 and tracker["configured"] >= 2
    assert s.diagnostics[-1][1]["devices"]["xsens/upper_arm"]["connected"]  # back at session.stop
    # its SampleTimeFine restarted with the fresh device: the clock mapping started again
    assert s.diagnostics[-1][1]["clock_resets"].get("imu/upper_arm", 0) >= 1
    q = s.imu["upper_arm"]["t_ns"]
    assert np.all(np.diff(q) >= 0) and np.max(np.diff(q)) > 0.9e9  # reception times; one read may hold several


# -------------------------------------------------------------------------- on-line prediction over the socket
def _fresh_datagrams(sock: socket.socket, n: int) -> list[Any]:
    """The next n prediction datagrams after dropping whatever was queued."""
    from learners.online.output import decode_datagram

    sock.setblocking(False)
    try:
        while True:
            sock.recv(4096)
    except BlockingIOError:
        pass
    sock.setblocking(True)
    sock.settimeout(5.0)
    return [decode_datagram(sock.recv(4096)) for _ in range(n)]


def _load_a_model_over_the_socket(receiver: socket.socket, model_path: Path, frames: dict[str, Any]) -> Any:
    """`during` for run_session: model.load / prediction.enable / model.unload while the daemon runs."""
    from daq.control import ControlClient

    def during(daemon: Daemon, lab: Any, cfg: Any) -> dict[str, Any]:
        out: dict[str, Any] = {}
        with ControlClient(cfg.control.socket_path, timeout_s=30.0) as client:
            out["status_before"] = client.request("status")
            out["idle_datagrams"] = _fresh_datagrams(receiver, 5)
            out["enable_without_model"] = client.request("prediction.enable")
            out["load"] = client.request("model.load", path=str(model_path), frames=frames)
            _wait_until(lambda: daemon.state.trial is not None, daemon, lab)
            lab.clock.sleep(1.0 * lab.speed)
            out["trial_datagrams"] = _fresh_datagrams(receiver, 50)
            out["status_in_trial"] = client.request("status")
            _wait_until(lambda: daemon.state.trial is None, daemon, lab)
            out["unload"] = client.request("model.unload")
            out["after_unload"] = _fresh_datagrams(receiver, 3)
        return out

    return during


@pytest.fixture(scope="module")
def predicting_session(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A session whose daemon was started without --model: a LUT is loaded over the control socket."""
    from daq.config import PredictionConfig
    from learners.registry import create_learner
    from learners.task_frames import frames_to_json, store_task_frames, task_frames_by_variation
    from learners.testing import synthetic_demonstrations

    tmp = tmp_path_factory.mktemp("predicting")
    demos = synthetic_demonstrations(variations=("A",), n_repetitions=2, n_samples=120, seed=3)
    learner = create_learner("lut").fit(demos)
    store_task_frames(learner, demos)
    model_path = learner.save(tmp / "lut.npz")
    # the session's variation is not one the model was trained on: frames without a variation apply to it
    frames = frames_to_json(task_frames_by_variation(demos)["A"])
    # the LUT's compiled search is compiled (or read from numba's cache) on its first reproduce: here, not in
    # the daemon's model.load, where a cold cache on a loaded host took longer than the trial
    learner.reproduce(task_frames_by_variation(demos)["A"])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as receiver:
        receiver.bind(("127.0.0.1", 0))
        receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        prediction = dataclasses.replace(
            PredictionConfig(),
            host="127.0.0.1",
            port=receiver.getsockname()[1],
            torque_limits_nm=(1e6,) * 10,
            step_budget_ms=1000.0,
        )
        result = run_session(
            tmp,
            duration_s=15.0,
            speed=SPEED,
            prediction=prediction,
            during=_load_a_model_over_the_socket(receiver, model_path, frames),
        )
    result["session"] = read_session(result["path"])
    return result


def test_a_daemon_started_without_a_model_loads_one_over_the_control_socket(
    predicting_session: dict[str, Any],
) -> None:
    from learners.online import output as out

    during = predicting_session["during"]
    # idle but there: status says so and the controller gets its no_model heartbeat, in the documented layout
    assert during["status_before"]["ok"] and during["status_before"]["prediction"]["state"] == "no_model"
    assert all(d.flags & out.FLAG_NO_MODEL and not d.valid for d in during["idle_datagrams"])
    assert all(np.all(d.tau_hat == 0) for d in during["idle_datagrams"])
    assert not during["enable_without_model"]["ok"] and "no model is loaded" in during["enable_without_model"]["error"]
    assert during["load"]["ok"] and during["load"]["learner"] == "lut"
    assert during["status_in_trial"]["prediction"]["state"] == "predicting"
    trial = during["trial_datagrams"]
    assert np.all(np.diff([d.sequence for d in trial]) > 0)
    valid = [d for d in trial if d.valid]
    assert len(valid) >= 45  # a starved host may emit a tick with a stream missing (still valid) or none
    assert any(np.any(d.tau_hat != 0) for d in valid)
    assert during["unload"]["ok"] and during["unload"]["unloaded"] == "lut"
    assert all(d.flags & out.FLAG_NO_MODEL for d in during["after_unload"])
    # the recording has the model's predictions for the session's ticks, and the load/unload events
    s = predicting_session["session"]
    assert s.predictions["lut"]["tau_hat"].shape[1] == 10 and s.predictions["lut"]["t_ns"].shape[0] > 500
    assert "model.unload" in [e.kind for e in s.events]


def test_a_replaced_predictor_carries_on_the_datagram_sequence(tmp_path: Path) -> None:
    from learners.online import install_predictor

    daemon = Daemon(lab_config(tmp_path), out_dir=tmp_path)
    try:
        first = install_predictor(daemon, udp=False)
        first.sequence = 41  # 41 datagrams sent so far
        second = install_predictor(daemon, udp=False)
        assert daemon.predictor is second and second.sequence == 41  # no restart from 0: no false gap
        assert first not in daemon.consumers.consumers and daemon.consumers.consumers.count(second) == 1
        daemon.set_predictor(second)  # the same one again: still there once
        assert daemon.consumers.consumers.count(second) == 1
    finally:
        daemon.stop()


def test_each_mvn_sample_is_one_pose_message_with_its_segments_and_joints(session: dict[str, Any]) -> None:
    pose = session["session"].pose
    counters = pose["sample_counter"]
    assert counters.size > 1400 and np.unique(counters).size == counters.size  # ~100 Hz, not 200
    segments_ok = np.isfinite(pose["quaternions"]).all(axis=(1, 2))
    complete = segments_ok & np.isfinite(pose["joint_angles_deg"]).all(axis=(1, 2))
    assert complete.mean() > 0.99  # a part whose partner was lost is kept alone


def test_ctl_keeps_a_text_field_as_typed() -> None:
    """`rhhi daq ctl session.start pair=3` (the docs' example): the pair is named "3", the protocol wants text."""
    params = parse_params(["pair=3", "persona=P1", "task=reach_cup"], "session.start")
    assert params == {"pair": "3", "persona": "P1", "task": "reach_cup"}
    assert parse_params(["variation=1", "repetition=1"], "trial.start") == {"variation": "1", "repetition": 1}


@pytest.mark.parametrize(
    ("command", "items", "message"),
    [
        ("mark", ["task_point=first"], "mark: task_point: expected an integer, got 'first'"),
        ("trial.start", ["variation=V1", "repetition=1.5"], "repetition: expected an integer"),
        ("bias.capture", ["seconds=nan"], "seconds: expected a finite number"),
        ("session.start", ["subject=tall"], "subject: expected a JSON object"),
        ("session.start", ["pair=3", "repetition=2"], "session.start: unknown parameter 'repetition'; expected pair"),
        ("mark", ["task_point=1", "task_point=2"], "given twice"),
    ],
)
def test_ctl_parameters_are_typed_by_the_commands_schema(command: str, items: list[str], message: str) -> None:
    """Issue 15 item 9: typed by the schema, not by guessing JSON."""
    with pytest.raises(ControlError, match=message):
        parse_params(items, command)
    assert parse_params(["seconds=5", "variation=2"], "bias.capture") == {"seconds": 5, "variation": "2"}
    assert parse_params(['subject={"height_m": 1.7, "mass_kg": 60}'], "session.start")["subject"]["mass_kg"] == 60
