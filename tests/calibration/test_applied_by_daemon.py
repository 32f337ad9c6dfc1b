"""The daemon applies the calibration these procedures write: with it τ matches the simulator's truth, without it not.

The cuff gravity comes from `identify_gravity` on the pose-holding simulated cuffs (same cuff masses
and centres of mass as hw_sim.lab's), is saved and loaded as a calibration file, and is given to the
daemon for a scripted SimulatedLab session (cuff weight and a drifting bias injected; the session's
own still windows send bias.capture). The same session without a calibration file is compared.

The daemon runs on the simulator's clock (at SPEED) when the drivers stamp samples with `daq.clock`;
while they stamp with `time.monotonic_ns` it runs on the real clock at speed 1 (as on the lab PC),
the ground truth mapped from the simulator's clock onto it.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import os
import threading
import time
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from calibration.acquire import LabStreams
from calibration.gravity import default_poses
from calibration.guided import Operator, identify_gravity
from calibration.stillness import StillnessThresholds
from daq import clock, netns
from daq.calibration_file import NO_CALIBRATION, Calibration, load_calibration, save_calibration
from daq.commands.acquisition import run_script
from daq.config import load_config
from daq.daemon import Daemon
from daq.hardware import load_provider
from daq.processing import StreamingLowpass
from daq.recording import read_session
from tests.calibration.simlab import SENSORS, SimLab

# Real time, as tests/daq/test_daemon.py: simulators and daemon share one process and its GIL, and at 2x the
# simulators were starved on a loaded host (MVN skipped samples, the grid fell behind, bias.capture found
# no data and the trial was cut to nothing); at 1x it holds with both cores busy.
SPEED = 1.0
DURATION_S = 16.0
_channels = itertools.count()

pytestmark = pytest.mark.slow


def drivers_use_daq_clock() -> bool:
    """Does the RFT80 driver stamp what it receives with daq.clock (so a simulated clock can be installed)?"""
    from daq.devices.rft80 import Rft80Bus, Rft80Sensor

    channel = f"clock-check-{os.getpid()}-{next(_channels)}"
    host, dev = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    got: list[Any] = []
    try:
        with clock.installed(lambda: 123, time.sleep), Rft80Bus(host, [Rft80Sensor("s")], sink=got.append):
            dev.send(can.Message(arbitration_id=0x01, data=bytes([0x0B] + [0] * 7), is_extended_id=False))
            dev.send(can.Message(arbitration_id=0x02, data=bytes(8), is_extended_id=False))
            deadline = time.monotonic() + 2.0
            while not got and time.monotonic() < deadline:
                time.sleep(0.01)
    finally:
        host.shutdown()
        dev.shutdown()
    assert got, "the RFT80 driver did not decode a hand-made F/T frame pair"
    return got[0].host_ns == 123


def identified_calibration(path: Path) -> Calibration:
    lab = SimLab(seed=21, offsets=np.zeros((3, 6)))
    rng = np.random.default_rng(21)
    with lab, clock.installed(lab.clock.monotonic_ns, lab.clock.sleep):
        streams = LabStreams(lab.config)
        with streams:
            streams.open()
            streams.start_streaming()
            streams.wait_for_data()
            fits = identify_gravity(
                streams,
                Operator(False, io.StringIO()),
                default_poses(6),
                seconds_per_pose=0.5,
                thresholds=StillnessThresholds(window_s=0.5),
                on_pose=lambda p: lab.wearer.hold([p.rotation(rng.uniform(-np.pi, np.pi)) for _ in SENSORS]),
            )
    cal = Calibration()
    for fit in fits.values():
        cal = fit.apply_to(cal)
    save_calibration(cal, path)
    return load_calibration(path)


def run_session(tmp: Path, calibration: Calibration, own_process: bool = False) -> dict[str, Any]:
    """A scripted session through the daemon; own_process: the simulators in their own process (no timing
    probe there: the simulators' sample times stay in that process)."""
    cfg = load_config()
    cfg = dataclasses.replace(
        cfg,
        sensors=tuple(dataclasses.replace(s, output_rate_hz=100) for s in cfg.sensors),  # light on a shared host
        control=dataclasses.replace(cfg.control, socket_path=tmp / "ctl.sock"),
        # zstd 3, not the lab's 14: the recorder shares this process's GIL with the simulators here
        recording=dataclasses.replace(cfg.recording, zstd_level=3),
    )
    on_sim_clock = drivers_use_daq_clock()
    speed = SPEED if on_sim_clock else 1.0
    own = {"own_process": True} if own_process else {}
    lab = load_provider("lab")(cfg, speed=speed, pair=1, task="cup", duration_s=DURATION_S, **own)
    sim_config = lab.start()
    if on_sim_clock:
        installed = clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed)
        ground_truth = lab.ground_truth_tau
    else:
        installed = clock.installed(time.monotonic_ns, time.sleep, 1.0)
        offset_ns = time.monotonic_ns() - lab.clock.monotonic_ns()

        def ground_truth(t_ns: int) -> Any:
            return lab.ground_truth_tau(t_ns - offset_ns)

    timing: dict[str, list[float]] = {"wrench": [], "pose": []}
    try:
        with installed:
            daemon = Daemon(sim_config, calibration, tmp / "sessions", ground_truth=ground_truth, simulated=True)
            if on_sim_clock and not own_process:
                probe_timing(daemon, lab, timing)
            daemon.start()
            try:
                reply = run_script(daemon, lab, sim_config.control.socket_path, progress=False)
            finally:
                lab.stop()
                clock.sleep(0.3 * speed)
                final = daemon.stop()
    finally:
        lab.stop()
    session = read_session(Path((reply or final)["path"]))
    # what the daemon warned of (a refused bias.capture, gaps), for a failing run's message
    warnings = list(daemon.warnings)
    return {"lab": lab, "session": session, "timing": timing, "on_sim_clock": on_sim_clock, "warnings": warnings}


def probe_timing(daemon: Daemon, lab: Any, timing: dict[str, list[float]]) -> None:
    """Record, for every wrench and MVN sample the daemon pushes onto its grid, the time it was given minus the
    time the simulator took it (seconds): the frame's sample time for the RFT80, t0 + k / rate for MVN sample k."""
    current = threading.local()
    on_wrench, on_pose, push = daemon._on_wrench, daemon._on_pose, daemon._push

    def wrench(sample: Any) -> None:
        current.truth_ns = None if sample.bus_time_s is None else sample.bus_time_s * 1e9
        current.kind = "wrench"
        on_wrench(sample)

    def pose(sample: Any) -> None:
        t0 = getattr(lab.mvn, "stream_t0", None)
        current.truth_ns = None if t0 is None else (t0 + sample.sample_counter / lab.mvn.rate_hz) * 1e9
        current.kind = "pose"
        on_pose(sample)

    def pushed(stream: str, t_ns: int, value: Any, arrival_ns: int) -> None:
        truth = getattr(current, "truth_ns", None)
        if truth is not None and (stream.startswith("w/") or stream == "q"):
            timing[current.kind].append((t_ns - truth) / 1e9)
        push(stream, t_ns, value, arrival_ns)

    daemon._on_wrench, daemon._on_pose, daemon._push = wrench, pose, pushed  # type: ignore[method-assign]


def tau_error_rms(run: dict[str, Any]) -> tuple[np.ndarray, float]:
    """Per-joint RMS of τ − truth over the trial's complete ticks (truth through the daemon's 10 Hz filter),
    and |truth| RMS."""
    s = run["session"]
    (trial, *_) = s.trials
    truth = s.ground_truth
    t = s.interaction["t_ns"]
    tau_true = StreamingLowpass(4, 10.0, 100.0).process(
        np.array([np.interp(t, truth["t_ns"], truth["tau"][:, j]) for j in range(10)]).T
    )
    inside = np.isin(t, trial.t_ns)
    assert inside.sum() > 100, (
        f"the trial holds {len(trial.t_ns)} ticks, {int(inside.sum())} of them in /interaction; events: "
        + ", ".join(f"{e.kind}@{(e.t_ns - t[0]) / 1e9:.2f}" for e in s.events)
        + "; the daemon warned: "
        + " | ".join(run["warnings"][-12:])
    )
    # the ticks the daemon marks as having a stream missing hold that stream's last value: τ there is not
    # claimed to be the truth (a starved host's in-process simulators skip samples), so they are left out,
    # as long as most of the trial is complete
    complete = inside & np.array([not m for m in s.interaction_missing])
    assert complete.sum() >= 0.5 * inside.sum(), f"{int(complete.sum())} of {int(inside.sum())} trial ticks complete"
    err = trial.tau[complete[inside]] - tau_true[complete]
    return np.sqrt((err**2).mean(axis=0)), float(np.sqrt((tau_true[complete] ** 2).mean()))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("applied")
    cal = identified_calibration(tmp / "calibration.toml")
    # The τ comparison with the simulators in their own process where a private network namespace can carry
    # their CAN bus: in this one they share the daemon's GIL, and with both cores busy q went missing in bursts
    # (272 of 640 trial ticks complete). The timing probe needs the simulators' own sample times: its run is
    # in this process.
    own = netns.unavailable_reason() is None
    for name in ("with", "without", "timed"):
        (tmp / name).mkdir()
    runs = {
        "calibration": cal,
        "with": run_session(tmp / "with", cal, own_process=own),
        "without": run_session(tmp / "without", NO_CALIBRATION, own_process=own),
    }
    runs["timed"] = run_session(tmp / "timed", NO_CALIBRATION) if own else runs["without"]
    return runs


def test_the_identified_cuffs_are_the_simulated_labs(runs: dict[str, Any]) -> None:
    cal = runs["calibration"]
    for sensor, (mass, com) in runs["with"]["lab"].cuff_gravity().items():
        assert cal.cuff_mass_kg(sensor) == pytest.approx(mass, rel=0.01)
        assert np.all(np.abs(cal.cuff_com_m(sensor) - com) < 0.002)


def test_with_the_calibration_tau_is_the_ground_truth_and_without_it_is_not(runs: dict[str, Any]) -> None:
    err_with, size = tau_error_rms(runs["with"])
    err_without, _ = tau_error_rms(runs["without"])
    both_recorded = [r["session"].events for r in (runs["with"], runs["without"])]
    assert all(any(e.kind == "bias.capture" for e in events) for events in both_recorded)
    total_with = float(np.sqrt((err_with**2).mean()))
    total_without = float(np.sqrt((err_without**2).mean()))
    print(
        f"tau RMS error: with calibration {total_with:.4f} N·m, without {total_without:.4f} N·m, "
        f"|tau| RMS {size:.3f} N·m"
    )
    assert size > 10 * total_with  # the recovered torque is the truth to a tenth of its size or better
    assert total_without > 3 * total_with  # the cuffs' weight is not in the session's own bias capture


def test_wrenches_and_poses_are_timed_by_when_they_were_sampled_not_by_when_they_were_read(
    runs: dict[str, Any],
) -> None:
    """On a loaded host the readers fall behind at times (one GIL for simulators and daemon); the grid must not care.

    Before the fix (wrenches stamped on arrival, a free-slope MVN clock fit) the wrench delay had a median of
    84-934 ms in bad runs and MVN samples were stamped 0.3-0.65 s late. The RFT80 frames carry their sample
    time, so a wrench's error is the mapping's alone. An MVN sample has only its device clock: the host maps it
    onto the lower envelope of the arrivals, so its error also holds the least delay with which the receiver
    saw any datagram (on a host with both cores busy, its wake-up takes ~10 ms); what must not be there is a
    delay that grows and shrinks with the receive queue, hence the bound on the spread.
    """
    key = "timed"
    run = runs[key]
    if not run["on_sim_clock"]:
        pytest.skip("the drivers do not stamp with daq.clock: no simulated time base to compare with")
    for kind, errors in run["timing"].items():
        err = np.asarray(errors)
        assert err.size > 100, f"{key}: too few {kind} samples probed ({err.size})"
        median, p95 = float(np.median(np.abs(err))), float(np.percentile(np.abs(err), 95))
        spread = float(np.percentile(err, 95) - np.percentile(err, 5))
        print(
            f"{key}: {kind} timing error median {median * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms, "
            f"spread (p95 - p5) {spread * 1e3:.2f} ms, n {err.size}"
        )
        bound = 0.005 if kind == "wrench" else 0.050  # the bug: 84-934 ms, 0.3-0.65 s
        assert median < bound, f"{key}: {kind} samples timed {median * 1e3:.1f} ms off (median)"
        assert spread < 4 * bound, f"{key}: {kind} timing error spreads over {spread * 1e3:.1f} ms (p5-p95)"
