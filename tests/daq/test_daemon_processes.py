"""`rhhi daq run --simulate` as a process: SIGTERM gives a valid file, kill -9 then recover loses at most the last
second, a full disk (RLIMIT_FSIZE) stops recording and not acquisition. The three runs go concurrently."""

from __future__ import annotations

import dataclasses
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from daq.config import config_to_toml, load_config
from daq.control import ControlClient
from daq.recording import read_session, recover

FSIZE_LIMIT = 150_000  # bytes: reached a few seconds into the session


def _config_file(tmp: Path, name: str) -> Path:
    cfg = load_config()
    cfg = dataclasses.replace(
        cfg,
        sensors=tuple(dataclasses.replace(s, output_rate_hz=100) for s in cfg.sensors),
        control=dataclasses.replace(cfg.control, socket_path=tmp / f"{name}.sock"),
    )
    path = tmp / f"{name}.toml"
    path.write_text(config_to_toml(cfg))
    return path


def _start(tmp: Path, name: str, duration: float, speed: float, fsize: int | None = None) -> dict[str, Any]:
    out = tmp / name
    cmd = [
        sys.executable,
        "-m",
        "rhhi",
        "daq",
        "run",
        "--simulate",
        "--config",
        str(_config_file(tmp, name)),
        "--out",
        str(out),
        "--duration",
        str(duration),
        "--speed",
        str(speed),
        "--no-progress",
    ]

    def limit() -> None:  # the session file can grow to `fsize` bytes; past it write() fails with EFBIG
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=limit)
    return {"proc": proc, "out": out, "socket": tmp / f"{name}.sock"}


def _wait_for_file(run: dict[str, Any], timeout_s: float = 120.0) -> Path:  # start-up on a loaded host
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        files = sorted(run["out"].glob("*.mcap")) if run["out"].exists() else []
        if files and files[0].stat().st_size > 0:
            return files[0]
        if run["proc"].poll() is not None:
            break
        time.sleep(0.05)
    out, err = run["proc"].communicate(timeout=60)
    raise AssertionError(f"no session file appeared; rc={run['proc'].returncode}\n{out}\n{err}")


def _wait_for_ticks(run: dict[str, Any], ticks: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    status: dict[str, Any] = {}
    while time.monotonic() < deadline and run["proc"].poll() is None:
        with ControlClient(run["socket"], timeout_s=30) as client:
            status = client.request("status")
        if status.get("ticks", 0) >= ticks:
            return
        time.sleep(0.2)
    raise AssertionError(f"fewer than {ticks} ticks in {timeout_s} s (rc={run['proc'].poll()}): {status}")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("procs")
    runs = {
        "term": _start(tmp, "term", duration=60, speed=1.0),
        "kill": _start(tmp, "kill", duration=60, speed=1.0),
        "disk": _start(tmp, "disk", duration=14, speed=2.0, fsize=FSIZE_LIMIT),
    }
    try:
        for name in ("term", "kill"):
            runs[name]["file"] = _wait_for_file(runs[name])
        for name in ("term", "kill"):
            _wait_for_ticks(runs[name], 400)  # ~4 s of session in each file, however slow the start-up
        runs["term"]["proc"].send_signal(signal.SIGTERM)
        with ControlClient(runs["kill"]["socket"], timeout_s=30) as client:
            runs["kill"]["status"] = client.request("status")  # how far processing had got, just before the kill
        runs["kill"]["killed_wall_ns"] = time.time_ns()
        runs["kill"]["proc"].kill()
        for run in runs.values():
            run["stdout"], run["stderr"] = run["proc"].communicate(timeout=60)
            run["rc"] = run["proc"].returncode
        runs["disk"]["file"] = _wait_for_file(runs["disk"], timeout_s=1)
    finally:
        for run in runs.values():
            if run["proc"].poll() is None:
                run["proc"].kill()
    return runs


def test_sigterm_finishes_the_file_cleanly(runs: dict[str, dict[str, Any]]) -> None:
    run = runs["term"]
    assert run["rc"] == 143, run["stderr"]
    s = read_session(run["file"])  # a complete file: summary and footer present
    assert s.events[-1].kind == "session.stop" and s.events[-1].fields["reason"] == "SIGTERM"
    assert s.interaction["t_ns"].shape[0] > 200
    assert f"session recorded: {run['file']}" in run["stdout"]


def test_kill_9_then_recover_loses_at_most_the_last_second(runs: dict[str, dict[str, Any]], tmp_path: Path) -> None:
    run = runs["kill"]
    assert run["rc"] == -signal.SIGKILL
    with pytest.raises(Exception):  # noqa: B017 - not a valid file until recovered
        read_session(run["file"])
    fixed = tmp_path / "fixed.mcap"
    report = recover(run["file"], fixed)
    assert report["messages"] > 0
    s = read_session(fixed)
    last_ns = int(s.interaction["t_ns"][-1])
    # The recorder's promise: of what processing had handed it, at most the last chunk (1 s) is lost, plus
    # the time the status reply and the kill took. A loaded host's processing lag comes on top of that
    # for the wall clock; it is measured, not bounded, here (status `processing_lag_ms`).
    status = run["status"]
    assert status["ok"] and status["processed_ns"] is not None, status
    lost_s = (status["processed_ns"] - last_ns) / 1e9
    lag_s = status["processing_lag_ms"] / 1e3
    behind_wall_s = (run["killed_wall_ns"] - (last_ns + s.wall_minus_monotonic_ns)) / 1e9
    detail = f"lost {lost_s:.3f} s of what was processed; lag {lag_s:.3f} s; {behind_wall_s:.3f} s behind the kill"
    assert lost_s <= 1.25, detail
    assert lag_s >= 0 and behind_wall_s >= lost_s, detail
    print(detail)
    assert s.interaction["t_ns"].shape[0] > 200


def test_full_disk_stops_recording_keeps_what_was_written_and_acquisition_goes_on(
    runs: dict[str, dict[str, Any]], tmp_path: Path
) -> None:
    run = runs["disk"]
    assert run["rc"] == 1, run["stderr"]  # issue 15 item 8: data was lost, so not a success
    assert "recording stopped" in run["stderr"] and "acquisition continues" in run["stderr"]
    assert "the session was not fully recorded" in run["stderr"]
    assert "recording stopped early" in run["stdout"] and "rhhi recover" in run["stdout"]
    saved = next(line for line in run["stdout"].splitlines() if line.strip().startswith("saved:"))
    assert f"{os.path.getsize(run['file'])} bytes in {run['file']}" in saved
    assert "onto a disk with free space" in run["stdout"] and "OTHER_DISK/" in run["stdout"]
    assert os.path.getsize(run["file"]) <= FSIZE_LIMIT
    fixed = tmp_path / "disk-fixed.mcap"
    recover(run["file"], fixed)
    s = read_session(fixed)
    recorded_ticks = s.interaction["t_ns"].shape[0]
    processed = int(next(line for line in run["stdout"].splitlines() if "ticks processed" in line).split()[1])
    assert recorded_ticks > 50
    assert processed > recorded_ticks + 300  # the daemon went on after the disk filled
