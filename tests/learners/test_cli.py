"""`rhhi learners list|check` and `rhhi train` end to end, on session files written by daq.recording."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.recording import SessionWriter
from learners import registry
from learners.base import Demonstration
from learners.cli import demonstrations_from_sessions
from learners.errors import PluginError
from learners.params import parse_param
from learners.testing import synthetic_demonstrations
from rhhi.cli import main

TICK_NS = 10_000_000  # 100 Hz


def write_session(path: Path, demos: Sequence[Demonstration], pair: str = "P01", task: str = "cup") -> Path:
    """One session file holding `demos` as trials, with trial.start/stop and task-point marks."""
    with SessionWriter(path, {"pair": pair, "task": task}, wall_minus_monotonic_ns=0) as writer:
        t0 = 1_000_000_000
        for demo in demos:
            t_ns = t0 + np.arange(demo.n_samples, dtype=np.int64) * TICK_NS
            writer.write_event("trial.start", int(t_ns[0]), variation=demo.variation, repetition=demo.repetition)
            writer.write_interaction_batch(t_ns, demo.q, demo.qdot, demo.tau, np.zeros((demo.n_samples, 3, 6)))
            for index, k in enumerate(demo.task_points):
                writer.write_event("mark", int(t_ns[k]), index=index)
            writer.write_event("trial.stop", int(t_ns[-1]))
            t0 = int(t_ns[-1]) + 5 * 10**9
    return path


@pytest.fixture(scope="module")
def demos() -> list[Demonstration]:
    return synthetic_demonstrations(variations=("near", "far", "mid"), n_repetitions=2, n_samples=80)


@pytest.fixture
def sessions(tmp_path: Path, demos) -> list[Path]:
    return [write_session(tmp_path / "s1.mcap", demos[:3]), write_session(tmp_path / "s2.mcap", demos[3:])]


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_parse_param() -> None:
    assert parse_param("k_range=[1, 4]") == ("k_range", [1, 4])
    assert parse_param("n_components=null") == ("n_components", None)
    assert parse_param("reg_covar=1e-6") == ("reg_covar", 1e-6)
    assert parse_param("init=kmeans++") == ("init", "kmeans++")
    assert parse_param('label="3"') == ("label", "3")
    with pytest.raises(PluginError, match="expected key=value"):
        parse_param("no_equals_sign")


def test_demonstrations_from_sessions(sessions, demos) -> None:
    from learners.dataset import dataset_from_file

    got, provenance = demonstrations_from_sessions(sessions, ["near", "mid"])
    expected = [d for d in demos if d.variation in ("near", "mid")]
    assert [(d.variation, d.repetition) for d in got] == [(d.variation, d.repetition) for d in expected]
    # the one road: exactly the demonstrations learners.dataset builds (processed, aligned, t in [0, 1])
    built = [dataset_from_file(p, 0, min_repetitions=1, require_levels=False) for p in sessions]
    for g in got:
        ds = next(ds for ds in built if g.meta["session"] == ds.source)
        want = ds.variations[g.variation].demo(g.repetition)
        for name in ("t", "q", "qdot", "tau", "task_points"):
            np.testing.assert_array_equal(getattr(g, name), getattr(want, name))
        assert g.t[0] == 0.0 and g.t[-1] == 1.0
        assert g.task_points.size == next(e for e in expected if e.repetition == g.repetition).task_points.size
    assert provenance["pair"] == "P01" and provenance["task"] == "cup"
    assert provenance["variations"] == ["near", "mid"]
    assert len(provenance["trials"]) == 4
    # no raw streams in these files: the recorded /interaction, and the provenance says so
    assert provenance["source"] == "interaction" and any("/interaction" in n for n in provenance["notes"])


def test_train_writes_a_loadable_model(ridge_plugin, sessions, tmp_path, capsys) -> None:
    out = tmp_path / "ridge.npz"
    code, stdout, err = run(
        [
            "train",
            "--learner",
            "ridge",
            "--sessions",
            *map(str, sessions),
            "--variations",
            "near,far",
            "--out",
            str(out),
            "--param",
            "alpha=0.5",
        ],
        capsys,
    )
    assert code == 0, err
    assert str(out) in stdout
    model = registry.load_model(out)
    assert model.get_params() == {"alpha": 0.5}
    assert model.provenance["sessions"] == [str(s) for s in sessions]
    assert model.provenance["variations"] == ["near", "far"]
    assert {t["variation"] for t in model.provenance["trials"]} == {"near", "far"}
    assert "4 demonstrations" in err
    # the daemon's predictor conditions on these at trial.start
    from learners.task_frames import stored_task_frames

    frames = stored_task_frames(model.provenance)
    assert set(frames) == {"near", "far"} and frames["near"].q.shape[1] == 10


def test_train_shows_progress_over_the_bic_search(clean_registry, sessions, tmp_path, capsys) -> None:
    out = tmp_path / "tpgmm.npz"
    code, printed, err = run(
        [
            "train",
            "--learner",
            "tpgmm",
            "--sessions",
            *map(str, sessions),
            "--variations",
            "near,far,mid",
            "--out",
            str(out),
            "--param",
            "k_range=[1,3]",
            "--param",
            "k_cap=3",
        ],
        capsys,
    )
    assert code == 0, err
    assert "fitting tpgmm" in err and "3/3" in err and "BIC" in err
    model = registry.load_model(out)
    assert model.name == "tpgmm"
    selection = model.provenance["model_selection"]
    assert selection["k"] == model.model.n_components and selection["k_cap"] == 3
    assert f"K = {selection['k']} chosen by BIC over K = 1..3" in printed
    # the flag is in the output whenever K is at the cap
    assert ("WARNING" in printed) == bool(selection["k_at_cap"])


def test_describe_selection_flags_a_k_at_the_cap() -> None:
    from learners.cli import describe_selection

    class Fake:
        search_info = {"k": 30, "bic_curve": {1: 0.0, 30: -1.0}, "k_at_cap": True, "k_cap": 30, "bracketed": False}

    assert "WARNING: K is at the search's cap (30)" in describe_selection(Fake())
    Fake.search_info = {"k": 4, "bic_curve": {1: 0.0, 4: -1.0, 7: 0.0}, "k_at_cap": False, "bracketed": True}
    assert describe_selection(Fake()) == "K = 4 chosen by BIC over K = 1..7"
    Fake.search_info = {"k": 3}
    assert describe_selection(Fake()) == "K = 3 (fixed)"
    assert describe_selection(object()) == ""


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--learner", "nope"], "unknown learner 'nope'"),
        (["--learner", "ridge", "--param", "beta=1"], "unknown parameter(s) beta (accepted: alpha)"),
        (["--learner", "ridge", "--param", "alpha"], "expected key=value"),
        (["--learner", "ridge", "--variations", "moon"], "variations present: far, mid, near"),
        (["--learner", "ridge", "--pair", "P99"], "pair 'P99'"),
    ],
)
def test_train_bad_input_is_one_line_and_status_2(ridge_plugin, sessions, tmp_path, capsys, extra, says) -> None:
    argv = ["train", "--sessions", *map(str, sessions), "--out", str(tmp_path / "m.npz")]
    if "--variations" not in extra:
        argv += ["--variations", "near"]
    code, _, err = run(argv + extra, capsys)
    assert code == 2
    lines = [line for line in err.splitlines() if line.startswith("rhhi: error:")]
    assert len(lines) == 1 and says in lines[0], err
    assert not (tmp_path / "m.npz").exists()


def test_train_refuses_mixed_pairs(ridge_plugin, demos, tmp_path, capsys) -> None:
    a = write_session(tmp_path / "a.mcap", demos[:2], pair="P01")
    b = write_session(tmp_path / "b.mcap", demos[2:4], pair="P02")
    code, _, err = run(
        [
            "train",
            "--learner",
            "ridge",
            "--sessions",
            str(a),
            str(b),
            "--variations",
            "near,far",
            "--out",
            str(tmp_path / "m.npz"),
        ],
        capsys,
    )
    assert code == 2 and "several pairs (P01, P02)" in err and "--pair" in err
    code, _, err = run(
        [
            "train",
            "--learner",
            "ridge",
            "--sessions",
            str(a),
            str(b),
            "--variations",
            "far",
            "--pair",
            "P02",
            "--out",
            str(tmp_path / "m.npz"),
            "--no-progress",
        ],
        capsys,
    )
    assert code == 0, err


def test_train_unreadable_session(ridge_plugin, tmp_path, capsys) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n garbage")
    code, _, err = run(
        [
            "train",
            "--learner",
            "ridge",
            "--sessions",
            str(bad),
            "--variations",
            "near",
            "--out",
            str(tmp_path / "m.npz"),
        ],
        capsys,
    )
    assert code == 2 and str(bad) in err and len(err.strip().splitlines()) == 1


def test_learners_list(ridge_plugin, make_plugin, capsys) -> None:
    make_plugin("broken-dist", {"broken_plugin": "raise ImportError('needs libfoo')\n"}, {"broken": "broken_plugin"})
    code, out, err = run(["learners", "list"], capsys)
    assert code == 0
    rows = {line.split()[0]: line for line in out.splitlines()}
    assert "rhhi-ridge-example 0.1.0" in rows["ridge"] and "Ridge regression" in rows["ridge"]
    assert "rhhi 0.1.0" in rows["tpgmm"] and "rhhi" in rows["lut"]
    assert err.strip() == (
        "rhhi: skipped learner plugin 'broken' (entry point 'broken_plugin' of broken-dist 1.0): "
        "ImportError: needs libfoo"
    )
    code, out, _ = run(["learners", "list", "--verbose"], capsys)
    assert "--param alpha=0.001" in out


def test_learners_list_duplicate_names(make_plugin, capsys) -> None:
    source = (
        "from learners.hookspecs import hookimpl\n"
        "import plugins.lut\n"
        "class Lut2(plugins.lut.Lut):\n    pass\n"
        "@hookimpl\ndef rhhi_learners():\n    return [Lut2]\n"
    )
    make_plugin("copycat", {"copycat_plugin": source}, {"copycat": "copycat_plugin"})
    code, _, err = run(["learners", "list"], capsys)
    assert code == 2 and "'lut' is provided twice" in err and "copycat" in err and "plugins.lut" in err


def test_learners_check(ridge_plugin, capsys) -> None:
    code, out, _ = run(["learners", "check", "ridge", "--param", "alpha=0.01"], capsys)
    assert code == 0
    assert out.strip().splitlines()[-1] == "ridge: 10/10 conformance checks passed"


@given(text=st.text(max_size=40))
def test_cli_param_parser_accepts_or_rejects_cleanly(text: str) -> None:
    try:
        key, value = parse_param(text)
    except PluginError as exc:
        assert "--param" in str(exc) and "\n" not in str(exc)
    else:
        assert key.isidentifier() and text.partition("=")[0].strip() == key


def test_learners_check_reports_a_check_that_raises_something_else_and_goes_on(make_plugin, capsys) -> None:
    """Issue 15 item 11: a plugin raising e.g. KeyError (or calling sys.exit) inside a check is a FAIL line."""
    source = """
import sys
import numpy as np
from learners.base import Learner
from learners.hookspecs import hookimpl

class Broken(Learner):
    name = "broken"
    def __init__(self):
        super().__init__()
        self._w = None
    @property
    def is_fitted(self):
        return self._w is not None
    def fit(self, demos):
        raise KeyError("no such column")
    def reproduce(self, frames):
        sys.exit(3)
    def get_state(self):
        return {"w": self._w}
    def set_state(self, arrays):
        self._w = arrays["w"]

@hookimpl
def rhhi_learners():
    return [Broken]
"""
    make_plugin("broken", {"broken_plugin": source}, {"broken": "broken_plugin"})
    code, out, err = run(["learners", "check", "broken"], capsys)
    lines = out.strip().splitlines()
    assert code == 1 and "Traceback" not in err
    assert any(line.startswith("FAIL ") and "raised KeyError" in line for line in lines)
    assert lines[-1].startswith("broken: ") and "conformance checks passed" in lines[-1]
