"""The lab PC needs acquisition only: its commands run without the `study` extra, the others say which to install."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDY = ("dtaidistance", "pingouin", "pandas", "matplotlib", "joblib", "threadpoolctl")

# run `rhhi ARGS` in a fresh interpreter where the study extra's packages cannot be imported
BLOCKED = f"""
import importlib.abc, sys
class NoStudy(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {STUDY!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, NoStudy())
from rhhi.cli import main
sys.exit(main(sys.argv[1:]))
"""


def rhhi_without_study(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", BLOCKED, *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout, check=False
    )


@pytest.mark.parametrize(
    "args",
    [
        ("model", "--q", "0,0,0,0,0,0.3,0.2,0,1.0,0", "--wrench", "forearm=1,2,3,0,0,0"),
        ("recover", "--help"),
        ("calibrate", "bias", "--help"),
        ("calibrate", "gravity", "--help"),
        ("config", "show"),
        ("config", "init"),
        ("daq", "run", "--help"),
    ],
)
def test_acquisition_commands_need_no_study_extra(args: tuple[str, ...]) -> None:
    done = rhhi_without_study(*args)
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
def test_a_simulated_daemon_session_records_without_the_study_extra(tmp_path: Path) -> None:
    done = rhhi_without_study(
        "daq",
        "run",
        "--simulate",
        "--duration",
        "3",
        "--speed",
        "1",
        "--sensor-rate",
        "100",
        "--no-progress",
        "--out",
        str(tmp_path),
        "--socket",
        str(tmp_path / "ctl.sock"),
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert list(tmp_path.glob("*.mcap")), done.stdout


def test_a_study_command_names_the_extra_it_needs(tmp_path: Path) -> None:
    done = rhhi_without_study("evaluate", str(tmp_path), "--out", str(tmp_path / "report"))
    assert done.returncode == 2
    assert "optional extra 'study'" in done.stderr and "pip install 'rhhi[study]'" in done.stderr
    assert "Traceback" not in done.stderr
