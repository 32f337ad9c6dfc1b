"""Random bad values for every subcommand's options: exit 2, one line on stderr, no traceback (issue 15).

Each case is a subcommand's argv with one option given a value drawn from what that option must refuse
(numbers out of range or not numbers, unknown names, a directory where a file is expected, a file where a
directory is, a missing directory, a socket path over the AF_UNIX limit, deeply nested TOML, ...). The CLI
runs in-process through `rhhi.cli.main(argv)` so that hypothesis stays fast; a handful of real `python -m
rhhi` subprocesses show that the in-process path is the real one (same status, same stderr).
"""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhhi.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
)


# ------------------------------------------------------------------------------------ bad values
def _is_int(text: str, low: int, high: int) -> bool:
    try:
        return low <= int(text, 10) <= high
    except ValueError:
        return False


def _is_number(text: str, low: float, high: float, low_open: bool = False) -> bool:
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) and (value > low if low_open else value >= low) and value <= high


def bad_int(low: int, high: int) -> st.SearchStrategy[str]:
    return st.one_of(
        st.sampled_from(["-1", "x", "1.5", "nan", "", "0x10", "1e3", "9" * 30, " "]),
        st.integers().filter(lambda v: not low <= v <= high).map(str),
        st.text(max_size=12),
    ).filter(lambda t: not _is_int(t, low, high))


def bad_number(low: float, high: float, low_open: bool = True) -> st.SearchStrategy[str]:
    return st.one_of(
        st.sampled_from(["nan", "inf", "-inf", "x", "", "1e400", "-1", "0", "-0"]),
        st.floats().map(repr),
        st.text(max_size=12),
    ).filter(lambda t: not _is_number(t, low, high, low_open))


def bad_name(valid: tuple[str, ...] = ()) -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(["nope", "", "x" * 200, "\x1b[2J"]), st.text(max_size=16)).filter(
        lambda t: t not in valid and not t.startswith("-")
    )


def paths(*kinds: str) -> st.SearchStrategy[str]:
    """Placeholders, filled in by `_fill` with real paths of the test's work directory."""
    return st.sampled_from(["{" + k + "}" for k in kinds])


IN_FILE = paths("dir", "missing", "garbage", "deep")  # a file that is read
OUT_FILE = paths("dir", "missing_dir")  # a file that is written
OUT_DIR = paths("file")  # a directory that is written into

# (argv of the subcommand with its required arguments, the option, what it must refuse); "{@}" marks where a
# positional argument's value goes.
CASES: list[tuple[list[str], str, st.SearchStrategy[str]]] = [
    (["model"], "--height", bad_number(0.5, 2.5)),
    (["model"], "--mass", bad_number(10, 300)),
    (["model"], "--q", st.sampled_from(["1,2", "x", "nan,0,0,0,0,0,0,0,0,0", "", ",,,,,,,,,", "1e400" + ",0" * 9])),
    (["model", "--q", "0,0,0,0,0,0,0,0,0,0"], "--wrench", st.sampled_from(["x", "1,2", "forarm=0,0,0,0,0,0", "=1"])),
    (["model"], "--urdf", OUT_FILE),
    (["config", "show", "{@}"], "", IN_FILE),
    (["config", "check", "{@}"], "", IN_FILE),
    (["config", "init"], "--out", OUT_FILE),
    (["dataset", "{@}", "--out", "{tmp}/dataset"], "", IN_FILE),
    (["dataset", "{garbage}"], "--out", OUT_DIR),
    (["dataset", "{garbage}", "--out", "{tmp}/dataset"], "--seed", bad_int(0, 2**32 - 1)),
    (["calibrate", "mvn", "{@}"], "", IN_FILE),
    (["calibrate", "mvn", "{garbage}"], "--config", IN_FILE),
    (["recover", "{@}", "{tmp}/recovered.mcap"], "", IN_FILE),
    (["recover", "{garbage}", "{@}"], "", OUT_FILE),
    (["daq", "run"], "--config", IN_FILE),
    (["daq", "run"], "--calibration", IN_FILE),
    (["daq", "run"], "--model", paths("dir", "missing", "garbage")),
    (["daq", "run"], "--out", OUT_DIR),
    (["daq", "run"], "--socket", paths("long", "file", "dir")),
    (["daq", "run", "--simulate"], "--duration", bad_number(0, math.inf)),
    (["daq", "run", "--simulate"], "--speed", bad_number(0, 1000)),
    (["daq", "run", "--simulate"], "--sensor-rate", bad_int(10, 10).filter(lambda t: not _is_int(t, 10, 1000))),
    (["daq", "run", "--simulate"], "--seed", bad_int(0, 2**32 - 1)),
    (["daq", "run", "--simulate"], "--pair", bad_int(1, 10_000)),
    (["daq", "run", "--simulate"], "--task", bad_name(("reach_cup", "spoon_transport", "jug_pour"))),
    (["daq", "ctl", "--socket", "{missing_dir}/s.sock", "status"], "--timeout", bad_number(0, 86_400)),
    (["daq", "ctl", "status"], "--socket", paths("long", "missing_dir", "file", "dir", "missing")),
    (["daq", "ctl", "status"], "--config", IN_FILE),
    (["daq", "ctl", "--socket", "{missing}", "{@}"], "", bad_name()),
    (["daq", "ctl", "--socket", "{missing}", "mark", "{@}"], "", st.sampled_from(["x", "task_point=a", "=1", "k"])),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--out", OUT_FILE),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--config", IN_FILE),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--seconds", bad_number(0, 60)),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--timeout", bad_number(0, 3600)),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--still-window", bad_number(0, 60)),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--seed", bad_int(0, 2**32 - 1)),
    (["calibrate", "bias", "--simulate", "--variation", "V1"], "--simulator", bad_name(("lab",))),
    (["calibrate", "gravity", "--simulate", "--non-interactive"], "--poses", bad_int(4, 14)),
    (["calibrate", "gravity", "--simulate", "--non-interactive"], "--sensor", bad_name()),
    (["calibrate", "sensors", "--simulate"], "--seed", bad_int(0, 2**32 - 1)),
    (["calibrate", "sensors", "--simulate", "--readdress", "0x64", "0x65", "0x66"], "", bad_int(1, 255)),
    (["sim", "cohort", "--out", "{tmp}/cohort"], "--pairs", bad_int(1, 10_000)),
    (["sim", "cohort", "--out", "{tmp}/cohort"], "--seed", bad_int(0, 2**32 - 1)),
    (["sim", "cohort", "--out", "{tmp}/cohort"], "--jobs", bad_int(1, 64)),
    (["sim", "cohort", "--out", "{tmp}/cohort"], "--tasks", bad_name(("P1", "P2", "P3"))),
    (["sim", "cohort"], "--out", OUT_DIR),
    (["sim", "run", "--config", "{lab}"], "--pair", bad_int(1, 10_000)),
    (["sim", "run", "--config", "{lab}"], "--seed", bad_int(0, 2**32 - 1)),
    (["sim", "run", "--config", "{lab}"], "--speed", bad_number(0, 1000)),
    (["sim", "run", "--config", "{lab}"], "--duration", bad_number(0, math.inf)),
    (["sim", "run", "--config", "{lab}"], "--task", bad_name(("P1", "P2", "P3"))),
    (["sim", "run", "--config", "{lab}"], "--mvn-rate", bad_int(60, 60).filter(lambda t: t not in ("100", "240"))),
    (["sim", "run", "--config", "{lab}"], "--ports-json", OUT_FILE),
    (["sim", "run"], "--config", IN_FILE),
    (["learners", "check", "{@}"], "", bad_name(("tpgmm", "lut"))),
    (["learners", "check", "lut"], "--param", st.sampled_from(["x", "cutoff_hz=fast", "filter_order=1000000", "a=1"])),
    (TRAIN := ["train", "--learner", "lut", "--sessions", "{garbage}", "--variations", "A"], "--out", OUT_FILE),
    ([*TRAIN, "--out", "{tmp}/m.npz"], "--param", st.sampled_from(["cutoff_hz=fast", "filter_order=-1", "x", "="])),
    ([*TRAIN[:2], "--sessions", "{garbage}", "--variations", "A", "--out", "{tmp}/m.npz"], "--learner", bad_name()),
    ([*TRAIN[:4], "--out", "{tmp}/m.npz"], "--variations", st.sampled_from(["", ",", " , "])),
    ([*TRAIN[:2], "--variations", "A", "--out", "{tmp}/m.npz"], "--sessions", IN_FILE),
    (["evaluate", "{empty}", "--out", "{tmp}/report"], "--learners", st.sampled_from(["nope", "lut,lut", "", ","])),
    (["evaluate", "{empty}", "--out", "{tmp}/report"], "--param", st.sampled_from(["x", "lut.cutoff_hz=fast"])),
    (["evaluate", "{empty}", "--out", "{tmp}/report"], "--workers", bad_int(1, 1024)),
    (["evaluate", "{empty}", "--out", "{tmp}/report"], "--seed", bad_int(0, 2**32 - 1)),
    (["evaluate", "{empty}"], "--out", OUT_DIR),
    (["evaluate", "{@}", "--out", "{tmp}/report"], "", paths("file", "missing")),
    (["demo"], "--speed", bad_number(0, 1000)),
    (["demo"], "--out", OUT_DIR),
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    from daq.config import config_to_toml, load_config

    tmp = tmp_path_factory.mktemp("bad-input")
    (tmp / "a-directory").mkdir()
    (tmp / "empty").mkdir()
    (tmp / "a-file").write_text("not a directory\n")
    (tmp / "garbage").write_bytes(b"\x00\xffnot = [toml, json, mcap or npz\n")
    (tmp / "deep.toml").write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    (tmp / "lab.toml").write_text(config_to_toml(load_config()))
    return {
        "tmp": str(tmp),
        "dir": str(tmp / "a-directory"),
        "empty": str(tmp / "empty"),
        "file": str(tmp / "a-file"),
        "missing": str(tmp / "absent.toml"),
        "missing_dir": str(tmp / "no-such-dir" / "x"),
        "garbage": str(tmp / "garbage"),
        "deep": str(tmp / "deep.toml"),
        "lab": str(tmp / "lab.toml"),
        "long": str(tmp / ("s" * 120)),
    }


def _fill(text: str, places: dict[str, str]) -> str:
    for key, value in places.items():
        text = text.replace("{" + key + "}", value)
    return text


def _argv(case: tuple[list[str], str, st.SearchStrategy[str]], value: str, places: dict[str, str]) -> list[str]:
    base, option, _ = case
    value = _fill(value, places)
    if not option:
        return [value if item == "{@}" else _fill(item, places) for item in base]
    return [*(_fill(item, places) for item in base), f"{option}={value}"]


def run_in_process(argv: list[str]) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            status = main(argv)
        except SystemExit as exc:  # argparse's parse errors
            status = exc.code if isinstance(exc.code, int) else 2
    return status, err.getvalue()


def _assert_refused(argv: list[str], status: int, err: str) -> None:
    shown = f"argv={argv!r}\nstatus={status}\nstderr={err!r}"
    assert "Traceback" not in err, shown
    assert status == 2, shown
    assert err.count("\n") == 1 and err.endswith("\n") and err.strip(), shown


def test_every_subcommand_has_a_case() -> None:
    import argparse

    parser, _ = build_parser()
    leaves: set[tuple[str, ...]] = set()

    def walk(p: argparse.ArgumentParser, path: tuple[str, ...]) -> None:
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            leaves.add(path)
        for action in subs:
            for name, sub in action.choices.items():
                walk(sub, (*path, name))

    walk(parser, ())
    covered = {tuple(item for item in base if not item.startswith(("{", "-")))[:2] for base, _, _ in CASES}
    covered = {c if c[0] in ("daq", "config", "calibrate", "sim", "learners") else c[:1] for c in covered}
    # `learners list` takes no value (only -v); every other subcommand has bad values below
    assert {leaf if leaf[0] in ("daq", "config", "calibrate", "sim", "learners") else leaf[:1] for leaf in leaves} - {
        ("learners", "list")
    } <= covered


@SETTINGS
@given(data=st.data())
def test_a_bad_value_for_any_option_is_one_line_and_exit_2(workdir: dict[str, str], data: st.DataObject) -> None:
    case = data.draw(st.sampled_from(CASES), label="case")
    value = data.draw(case[2], label="value")
    argv = _argv(case, value, workdir)
    status, err = run_in_process(argv)
    _assert_refused(argv, status, err)


@pytest.mark.parametrize("index", range(len(CASES)))
def test_each_option_refuses_its_first_bad_value(workdir: dict[str, str], index: int) -> None:
    """Every case at least once, whatever hypothesis draws: its strategy's simplest bad value."""
    case = CASES[index]
    argv = _argv(case, _simplest(case[2]), workdir)
    status, err = run_in_process(argv)
    _assert_refused(argv, status, err)


def _simplest(strategy: st.SearchStrategy[str]) -> str:
    from hypothesis import find

    return find(strategy, lambda _: True, settings=settings(database=None, max_examples=50))


SUBPROCESS = [
    ["daq", "run", "--simulate", "--speed", "nan"],
    ["daq", "ctl", "--timeout", "-1", "status"],
    ["train", "--learner", "lut", "--sessions", "x.mcap", "--variations", "A", "--out", "{missing_dir}/m.npz"],
    ["config", "check", "{deep}"],
    ["daq", "run", "--socket", "{file}"],
]


@pytest.mark.parametrize("argv", SUBPROCESS, ids=lambda a: " ".join(a[:3]))
def test_the_real_process_says_the_same_as_the_in_process_run(workdir: dict[str, str], argv: list[str]) -> None:
    argv = [_fill(a, workdir) for a in argv]
    status, err = run_in_process(argv)
    proc = subprocess.run(
        [sys.executable, "-m", "rhhi", *argv], capture_output=True, text=True, timeout=120, cwd=workdir["tmp"]
    )
    assert (proc.returncode, proc.stderr) == (status, err)
    _assert_refused(argv, proc.returncode, proc.stderr)


def test_a_closed_output_pipe_is_one_line_not_a_traceback() -> None:
    """`rhhi model ... | head`: the reader is gone before the output is written (here: before it starts)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rhhi", "model", "--q", "0,0,0,0,0,0,0,0,0,0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader leaves at once
    err = proc.stderr.read()
    proc.wait(timeout=120)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert proc.returncode == 2 and err == "rhhi: error: the output pipe was closed before the output ended\n"
