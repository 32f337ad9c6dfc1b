"""daq.output.atomic_output, and every command that writes an output through it (issue 15 item 7).

Outputs are never clobbered silently (an existing one needs --force, and the message says so) and never
half-written (a temporary file in the same directory, renamed when complete).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from daq.errors import OutputError
from daq.output import atomic_output, check_output
from rhhi.cli import main


def test_complete_content_replaces_the_file_and_a_failure_leaves_it_as_it_was(tmp_path: Path) -> None:
    path = tmp_path / "out.bin"
    with atomic_output(path) as fh:
        fh.write(b"first")
    assert path.read_bytes() == b"first" and stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()
    with pytest.raises(OutputError, match=r"out.bin: exists; pass --force to overwrite it"):
        with atomic_output(path) as fh:
            fh.write(b"second")
    with pytest.raises(RuntimeError), atomic_output(path, force=True) as fh:
        fh.write(b"half of the sec")
        raise RuntimeError("killed half way")
    assert path.read_bytes() == b"first" and sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]
    with atomic_output(path, force=True, text=True) as fh:
        fh.write("second")
    assert path.read_text() == "second"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.mkdir(), "is a directory; expected a file path"),
        (lambda p: None, "does not exist"),
    ],
)
def test_a_directory_or_a_missing_directory_is_one_line(tmp_path: Path, make, message: str) -> None:
    target = tmp_path / "x"
    make(target)
    path = target if message.startswith("is a") else target / "out.bin"
    with pytest.raises(OutputError, match=message):
        check_output(path)


def test_train_refuses_an_existing_model_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "model.npz"
    model.write_bytes(b"yesterday's model")
    argv = ["train", "--learner", "lut", "--sessions", str(tmp_path / "absent.mcap"), "--variations", "A"]
    assert main([*argv, "--out", str(model)]) == 2  # refused before the sessions are even read
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "model.npz: exists; pass --force to overwrite it" in err
    assert model.read_bytes() == b"yesterday's model"
    assert main([*argv, "--out", str(tmp_path / "missing" / "m.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_model_urdf_needs_force_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    urdf = tmp_path / "body.urdf"
    assert main(["model", "--urdf", str(urdf)]) == 0
    first = urdf.read_text()
    urdf.write_text("my edited URDF")
    capsys.readouterr()
    assert main(["model", "--urdf", str(urdf)]) == 2
    assert "body.urdf: exists; pass --force" in capsys.readouterr().err and urdf.read_text() == "my edited URDF"
    assert main(["model", "--urdf", str(urdf), "--force"]) == 0 and urdf.read_text() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["body.urdf"]


def test_sim_cohort_refuses_to_overwrite_a_same_named_session(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cohort"
    out.mkdir()
    existing = out / "pair01_P1_reach_cup.mcap"
    existing.write_bytes(b"a recorded session")
    assert main(["sim", "cohort", "--pairs", "1", "--tasks", "P1", "--out", str(out), "--no-progress"]) == 2
    assert "pair01_P1_reach_cup.mcap: exists; pass --force" in capsys.readouterr().err
    assert existing.read_bytes() == b"a recorded session"


def test_recover_leaves_a_file_named_like_its_temporary_alone(tmp_path: Path, capsys) -> None:
    damaged = tmp_path / "in.mcap"
    damaged.write_bytes(b"not an mcap file at all")
    out = tmp_path / "out.mcap"
    part = tmp_path / "out.mcap.part"  # what recover used to open "wb" and then delete
    part.write_text("somebody's file")
    assert main(["recover", str(damaged), str(out)]) == 2
    assert part.read_text() == "somebody's file" and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.mcap", "out.mcap.part"]
