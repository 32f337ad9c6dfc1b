"""`rhhi calibrate ...` end to end: simulated hardware, the daemon path, bad input, and the guided flow on a pty."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.calibration_file import load_calibration
from daq.control import ControlServer
from daq.errors import ControlError
from rhhi.cli import main
from tests.calibration.simlab import SENSORS, TRUE_CUFFS

REPO = Path(__file__).resolve().parents[2]
RHHI = Path(sys.executable).with_name("rhhi")


def register_pose_provider(directory: Path) -> Path:
    """A dist-info that registers tests.calibration.simlab:PoseProvider as the simulator 'calibtest'."""
    info = directory / "calibtest_provider-0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: calibtest-provider\nVersion: 0\n")
    (info / "entry_points.txt").write_text(
        "[rhhi.simulators]\ncalibtest = tests.calibration.simlab:PoseProvider\n"
        "calibtest-no-poses = tests.calibration.test_cli:ProviderWithoutPoses\n"
    )
    return directory


class ProviderWithoutPoses:
    """A simulated-hardware provider without a static-pose mode (no hold_pose): gravity must refuse it."""

    def __init__(self, config, **_ignored) -> None:
        raise AssertionError("calibrate gravity must refuse this provider before starting it")


def test_bias_with_the_simulated_lab_writes_every_sensor_for_the_variation(tmp_path, capsys) -> None:
    out = tmp_path / "cal.toml"
    argv = [
        "calibrate",
        "bias",
        "--simulate",
        "--variation",
        "V3",
        "--seconds",
        "1",
        "--still-window",
        "0.5",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "waiting for stillness" in printed and "still: recording 1 s" in printed
    cal = load_calibration(out)
    assert set(cal.variations["V3"]) == set(SENSORS)
    bias = cal.bias_for("V3", SENSORS)
    assert np.all(np.abs(bias[:, :3]) < 20.0) and np.any(bias != 0.0)
    assert cal.variations["V3"]["forearm"].measured.method.endswith("1 s")


def test_gravity_non_interactive_prints_each_prompt_and_writes_the_cuffs(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(register_pose_provider(tmp_path / "site")))
    out = tmp_path / "cal.toml"
    argv = [
        "calibrate",
        "gravity",
        "--simulate",
        "--simulator",
        "calibtest",
        "--non-interactive",
        "--poses",
        "4",
        "--seconds",
        "0.5",
        "--still-window",
        "0.5",
        "--sensor",
        "forearm",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for k in range(1, 5):
        assert f"pose {k}/4: hold the cuff still with its" in printed
    assert "press Enter" not in printed  # the non-interactive equivalent does not wait
    assert "[####################] 4/4" in printed and "forearm: mass 0.2" in printed
    cal = load_calibration(out)
    assert list(cal.cuffs) == ["forearm"]  # --sensor: only that cuff is stored
    assert cal.cuff_mass_kg("forearm") == pytest.approx(TRUE_CUFFS[2].mass_kg, rel=0.01)


def test_gravity_with_the_default_lab_simulator_recovers_its_cuffs(tmp_path, capsys) -> None:
    """hw_sim.lab.SimulatedLab.hold_pose turns every cuff to each prompted pose; the fit finds its cuffs."""
    from daq.config import load_config
    from hw_sim.lab import SimulatedLab

    out = tmp_path / "cal.toml"
    argv = [
        "calibrate",
        "gravity",
        "--simulate",
        "--non-interactive",
        "--poses",
        "6",
        "--seconds",
        "0.5",
        "--still-window",
        "0.5",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "[####################] 6/6" in printed and "held away from the prompted pose" not in printed
    cal = load_calibration(out)
    lab = SimulatedLab(load_config(None), seed=0, duration_s=1.0)  # the same seed's cuffs and offsets
    for name, (mass, com) in lab.cuff_gravity().items():
        assert cal.cuff_mass_kg(name) == pytest.approx(mass, rel=0.01)
        np.testing.assert_allclose(cal.cuff_com_m(name), com, atol=2e-3)  # m
        np.testing.assert_allclose(cal.offset(name), lab.held_offsets()[name], atol=0.05)


def test_gravity_refuses_a_simulator_without_a_static_pose_mode(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(register_pose_provider(tmp_path / "site")))
    argv = ["calibrate", "gravity", "--simulate", "--simulator", "calibtest-no-poses", "--non-interactive"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "has no hold_pose()" in err and err.count("\n") == 0


def test_bias_via_daemon_sends_bias_capture_on_the_control_socket(tmp_path, capsys) -> None:
    socket_path = tmp_path / "d.sock"
    config = tmp_path / "lab.toml"
    config.write_text(f'[control]\nsocket_path = "{socket_path}"\n')
    seen = []

    def handler(request):
        seen.append(request)
        if request.get("variation") == "busy":
            raise ControlError("bias.capture: not during a trial (the wearer must be still); send trial.stop first")
        return {"variation": request["variation"], "samples": 500}

    server = ControlServer(socket_path, handler)
    server.start()
    try:
        argv = ["calibrate", "bias", "--via-daemon", "--config", str(config), "--variation", "V2", "--seconds", "2.5"]
        assert main(argv) == 0
        assert "bias captured by the daemon" in capsys.readouterr().out
        assert seen[-1] == {"cmd": "bias.capture", "seconds": 2.5, "variation": "V2"}
        assert main(["calibrate", "bias", "--via-daemon", "--config", str(config), "--variation", "busy"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "daemon refused bias.capture: bias.capture: not during a trial" in err
    finally:
        server.stop()
    assert main(["calibrate", "bias", "--via-daemon", "--config", str(config)]) == 2
    assert "cannot reach the daemon" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["calibrate", "bias", "--simulate"], "--variation: expected the variation"),
        (["calibrate", "gravity", "--poses", "2", "--simulate"], "--poses: expected 4-14 poses, got 2"),
        (["calibrate", "bias", "--simulate", "--simulator", "nosuch", "--variation", "V1"], "no provider named"),
        (["calibrate", "bias", "--config", "/nonexistent/lab.toml", "--variation", "V1"], "/nonexistent/lab.toml"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(argv, message, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0


def test_bad_flags_are_refused_by_the_parser(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "sensors", "--readdress", "0x64", "0x100", "1", "2"])
    assert exc.value.code == 2 and "expected a CAN ID 1-255" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["calibrate", "bias", "--seconds", "0"])
    assert "expected seconds in (0, 60]" in capsys.readouterr().err


def test_sensors_with_the_simulated_lab(capsys) -> None:
    assert main(["calibrate", "sensors", "--simulate"]) == 0
    printed = capsys.readouterr().out
    for name in SENSORS:
        assert f"{name} (command ID" in printed
    assert printed.count("RFT80-6A01, serial SIM0000") == 3 and "output rate 500 Hz, filter 100 Hz" in printed


def test_the_guided_gravity_flow_on_a_pseudo_terminal(tmp_path) -> None:
    """An operator at a terminal: each pose is prompted, Enter answers it, progress and the fit are shown."""
    site = register_pose_provider(tmp_path / "site")
    out = tmp_path / "cal.toml"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(REPO)]))
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [
            str(RHHI),
            "calibrate",
            "gravity",
            "--simulate",
            "--simulator",
            "calibtest",
            "--poses",
            "5",
            "--seconds",
            "0.5",
            "--still-window",
            "0.5",
            "--out",
            str(out),
        ],
        stdin=slave,
        stdout=slave,
        stderr=slave,
        cwd=REPO,
        env=env,
        close_fds=True,
    )
    os.close(slave)
    transcript = b""
    answered = 0
    deadline = time.monotonic() + 90.0
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    chunk = os.read(master, 4096)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not chunk:
                    break
                transcript += chunk
            if transcript.count(b"press Enter when ready") > answered:
                answered += 1
                os.write(master, b"\n")
            if proc.poll() is not None and not ready:
                break
        rc = proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    text = transcript.decode("utf-8", errors="replace")
    assert rc == 0, text
    assert answered == 5
    for k in range(1, 6):
        assert f"pose {k}/5: hold the cuff still with its" in text
    assert "\rstill " in text  # the live readout redraws one line
    assert "[####################] 5/5" in text and "wrote cuff gravity of clavicle, upper_arm, forearm" in text
    cal = load_calibration(out)
    for name, cuff in zip(SENSORS, TRUE_CUFFS, strict=True):
        assert cal.cuff_mass_kg(name) == pytest.approx(cuff.mass_kg, rel=0.02)


@given(st.text(max_size=12))
def test_a_can_id_argument_is_a_byte_or_a_parser_error(text) -> None:
    import argparse

    from calibration.cli import _can_id

    try:
        value = _can_id(text)
    except argparse.ArgumentTypeError as exc:
        assert "expected a CAN ID" in str(exc)
    else:
        assert 1 <= value <= 255 and value == int(text, 0)


def test_an_interactive_prompt_whose_input_closes_is_a_clear_error() -> None:
    import io

    from calibration.errors import CalibrationError
    from calibration.guided import Operator

    answered = Operator(interactive=True, out=io.StringIO(), read_line=io.StringIO("\n").readline)
    answered.prompt("pose 1/4: hold the cuff still")
    assert "pose 1/4: hold the cuff still — press Enter when ready" in answered.out.getvalue()
    closed = Operator(interactive=True, out=io.StringIO(), read_line=io.StringIO("").readline)
    with pytest.raises(CalibrationError, match=r"input closed .*\(use --non-interactive in scripts\)"):
        closed.prompt("pose 1/4")
