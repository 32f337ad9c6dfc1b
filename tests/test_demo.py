"""`rhhi demo --quick`: every stage runs and leaves non-trivial outputs (session, models, table, figures, replay)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "rhhi", "demo", "--quick", "--no-progress", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    return proc, out


def test_demo_quick_runs_every_stage(demo_run):
    proc, _ = demo_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    for stage in ("[1/5] recording", "[2/5] dataset", "[3/5] training", "[4/5] evaluating", "[5/5] on-line"):
        assert stage in proc.stdout
    assert "Foxglove" in proc.stdout and "outputs:" in proc.stdout


def test_demo_outputs_exist_and_are_not_trivial(demo_run):
    from daq.recording import read_session
    from learners.registry import load_model
    from learners.task_frames import stored_task_frames

    proc, out = demo_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())

    session = read_session(summary["session"], raw=False)
    assert len([t for t in session.trials if t.t_ns.size > 100 and t.task_points.size]) == 24

    for name in ("tpgmm", "lut"):
        learner = load_model(summary["models"][name])
        assert len(stored_task_frames(learner.provenance)) == 4  # the four training variations

    table = summary["table"]
    assert {(r["method"], r["split"]) for r in table} == {
        (m, s) for m in ("tpgmm", "lut") for s in ("validation", "generalisation")
    }
    for row in table:
        assert row["n"] >= 4
        assert np.isfinite([row["epsilon"], row["delta_peak"], row["coverage"]]).all()
        assert 0.0 <= row["coverage"] <= 100.0 and row["epsilon"] > 0.0
    per_trial = json.loads((out / "results.json").read_text())["per_trial"]
    assert len(per_trial) == sum(r["n"] for r in table)

    figures = [Path(f) for f in summary["figures"]]
    assert len(figures) == 3
    for figure in figures:
        assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 20_000

    replay = summary["replay"]
    assert replay["in_order"] and replay["bad_datagrams"] == 0
    assert replay["valid"] > 100  # a whole trial of on-line predictions reached the UDP receiver
    assert replay["max_abs_online_minus_batch_nm"] < 1e-9
    assert replay["rmse_vs_truth_nm"] < replay["rms_truth_nm"]  # the prediction explains most of the torque
    lat = replay["predictor"]["tick_to_send_us"]
    assert 0 < lat["p50"] <= lat["p99"]
    replayed = read_session(replay["session"], raw=False)
    assert replayed.predictions["tpgmm"]["t_ns"].size >= replay["valid"]
