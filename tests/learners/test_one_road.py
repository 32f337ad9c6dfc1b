"""One road from a cohort session to demonstrations: raw streams + calibration, the same demos for train and
evaluate, the `rhhi dataset` export, and the measurement chain's error against the ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from daq.body import JOINT_NAMES
from daq.calibration_file import loads_calibration
from daq.recording import read_session
from hw_sim import wrenches as wr
from learners.cli import demonstrations_from_sessions
from learners.dataset import build_datasets, dataset_from_file
from learners.ground_truth import CHAIN_JOINTS, chain_errors, ground_truth_columns, write_ground_truth
from rhhi.cli import main

SEED = 0  # pair 1 of the default cohort


@pytest.fixture(scope="module")
def cohort(tmp_path_factory) -> dict[str, Path]:
    """One pair, every persona, written by the CLI (calibrated with the calibration package's procedures)."""
    d = tmp_path_factory.mktemp("cohort")
    argv = ["sim", "cohort", "--pairs", "1", "--seed", str(SEED), "--out", str(d), "--jobs", "2", "--no-progress"]
    assert main(argv) == 0
    return {p.name.split("_")[1]: p for p in sorted(d.glob("*.mcap"))}


@pytest.fixture(scope="module")
def datasets(cohort):
    return {persona: dataset_from_file(path, SEED) for persona, path in cohort.items()}


def test_sessions_carry_raw_streams_and_an_identified_calibration(cohort):
    session = read_session(cohort["P1"])
    for s in wr.SENSOR_NAMES:
        assert session.wrench[s]["t_ns"].size > 0 and session.imu[s]["t_ns"].size > 0
    assert session.pose is not None
    # MVN arrives a latency after the sample was taken; its own time code keeps the sample time
    lag_ns = session.pose["t_ns"][0] - (session.pose["time_code_ms"][0] * 1_000_000 + 1_000_000_000_000)
    assert lag_ns == 10_000_000
    cal = loads_calibration(session.calibration_toml.encode(), "calibration.toml")
    for sensor, cuff in zip(wr.SENSOR_NAMES, wr.DEFAULT_CUFFS, strict=True):
        mass = cal.cuff_mass_kg(sensor)
        assert mass != cuff.mass_kg and mass == pytest.approx(cuff.mass_kg, rel=0.05)  # identified, not copied
        assert "least squares" in cal.cuff(sensor).gravity.method
    assert sorted(cal.variations) == sorted({t.variation for t in session.trials})  # a bias per variation
    captured = [e for e in session.events if e.kind == "bias.capture"]
    assert len(captured) == 6
    first = captured[0]
    np.testing.assert_allclose(cal.bias_for(first.fields["variation"]), np.asarray(first.fields["bias"]), atol=1e-9)
    # the recorded kinematics are measured ones, not the truth
    q = session.trials[0].q
    assert np.all(np.isfinite(q))


def test_every_session_is_processed_from_its_raw_streams(datasets):
    for persona, ds in datasets.items():
        assert ds.chain == "raw", (persona, ds.notes)
        assert ds.has_ground_truth and len(ds.variations) == 6


def test_train_and_evaluate_get_identical_demonstrations(cohort):
    path = cohort["P3"]
    ds = build_datasets([path], seed=SEED)[0][1]
    labels = sorted(ds.variations)[:2]
    demos, provenance = demonstrations_from_sessions([path], labels, seed=SEED)
    assert provenance["source"] == "raw" and not provenance["notes"]
    expected = [d for label in labels for d in ds.variations[label].demos]
    assert len(demos) == len(expected) == 8
    for got, want in zip(demos, expected, strict=True):
        assert (got.variation, got.repetition) == (want.variation, want.repetition)
        for name in ("t", "q", "qdot", "tau", "task_points"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))


def test_rhhi_train_fits_the_demonstrations_evaluate_scores(cohort, tmp_path, capsys):
    model = tmp_path / "lut.npz"
    argv = ["train", "--learner", "lut", "--sessions", str(cohort["P1"]), "--variations", "close/none,far/none"]
    assert main([*argv, "--out", str(model), "--no-progress"]) == 0
    assert "source raw" in capsys.readouterr().err
    from learners.registry import load_model

    assert load_model(model).provenance["processing"].startswith("learners.dataset.dataset_from_file")


def test_rhhi_dataset_exports_npz_and_csv_with_the_ground_truth(cohort, datasets, tmp_path, capsys):
    out = tmp_path / "export"
    assert main(["dataset", str(cohort["P2"]), "--out", str(out), "--csv", "--no-progress"]) == 0
    npz = out / f"{cohort['P2'].stem}.npz"
    with np.load(npz, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        assert str(z["source"]) == "raw" and str(z["persona"]) == "P2" and str(z["pair"]) == "1"
        assert meta["ground_truth"] is True and len(meta["trials"]) == 24
        ds = datasets["P2"]
        first = meta["trials"][0]
        var = ds.variations[first["variation"]]
        demo = var.demo(first["repetition"])
        np.testing.assert_array_equal(z["trial00_tau"], demo.tau)
        np.testing.assert_array_equal(z["trial00_tau_true"], var.truth(first["repetition"]))
        assert z["trial00_t"][0] == 0.0 and z["trial00_t"][-1] == 1.0
        assert z["trial00_q"].shape == z["trial00_tau_true"].shape == (z["trial00_t"].size, 10)
    header = (out / f"{cohort['P2'].stem}.csv").read_text().splitlines()[0].split(",")
    assert header[:9] == ["pair", "persona", "task", "source", "variation", "repetition", "sample", "t", "task_point"]
    assert header[-1] == "tau_true9"
    assert main(["dataset", str(out / "missing.mcap"), "--out", str(out)]) == 2
    assert "no such session file" in capsys.readouterr().err
    # an export already there is not overwritten unless asked, and the refusal comes before any work
    before = npz.stat().st_mtime_ns
    assert main(["dataset", str(cohort["P2"]), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists; pass --force" in err and npz.stat().st_mtime_ns == before
    assert main(["dataset", str(cohort["P2"]), "--out", str(out), "--no-progress", "--force"]) == 0
    assert npz.stat().st_mtime_ns != before


# The done-when of the one-road issue: processed measured τ within 10 % (relative RMS) of the processed
# true τ on the arm's main joints, for every persona. P1's shoulder abduction misses it (14.1 %) on this pair:
# its torque is small (RMS 0.56 N·m) next to P1's weight support in flexion (RMS 3.0 N·m), and an error of
# MVN's shoulder-rotation angle turns the abduction axis, mixing flexion torque into abduction (this pair's
# rotation error is 1.3° RMS, -1.0° of it constant: 0.023 rad × 3.0 N·m ≈ 0.07 N·m of the 0.079 N·m error).
# MVN's angle errors are a property of the device (the model's 0.9° RMS is the low end of the "few degrees"
# docs/protocols/xsens.md gives), not of the chain: without them the joint is at 6.4 % (test below).
# The decomposition is in docs/simulation.md ("Where the error comes from").
KNOWN_OVER = {("P1", "shoulder_abduction")}


@pytest.mark.parametrize(
    "persona,joint",
    [
        pytest.param(
            p,
            j,
            marks=pytest.mark.xfail(
                strict=True, reason="MVN's shoulder-rotation angle error x P1's flexion torque; docs/simulation.md"
            ),
        )
        if (p, j) in KNOWN_OVER
        else (p, j)
        for p in ("P1", "P2", "P3")
        for j in CHAIN_JOINTS
    ],
)
def test_the_measurement_chain_is_within_10_percent_of_the_truth(datasets, persona, joint):
    row = next(r for r in chain_errors([datasets[persona]]) if r["joint"] == joint)
    assert row["rms_true_nm"] > 0.1
    assert row["relative"] <= 0.10, row


def test_without_mvn_angle_errors_the_chain_meets_10_percent_on_p1(tmp_path):
    """The xfail's reason, checked: the same P1 session with MVN's joint angles exact (every other device
    error, the identified calibration, the filters and the alignment as in the cohort) is within 10 %."""
    from rhhi.chain_budget import MVN_ANGLES, Case, budget

    [(_, rows)] = list(budget("P1", 1, SEED, [Case("- MVN angle errors", MVN_ANGLES)], out=tmp_path))
    by = {r["joint"]: r for r in rows}
    for joint in CHAIN_JOINTS:
        assert by[joint]["relative"] <= 0.10, by[joint]
    assert by["shoulder_abduction"]["relative"] < 0.08  # 6.4 %: far from the 14.1 % with MVN's errors


def test_ground_truth_columns_and_the_report_section(datasets, tmp_path):
    import pandas as pd

    ds = datasets["P3"]
    rows = []
    for label, var in ds.variations.items():
        for demo in var.demos:
            truth = var.truth(demo.repetition)
            cols = ground_truth_columns(ds, label, demo.repetition, truth)  # a perfect learner of the truth
            assert cols["rmse_true"] == 0.0 and cols["rmse_measured"] == pytest.approx(cols["chain_rmse"])
            rows.append({"persona": ds.persona, "method": "oracle", "case": "generalisation", **cols})
    section = write_ground_truth(tmp_path, [ds], pd.DataFrame(rows))
    assert "measurement chain" in section and "| P3 |" in section
    table = pd.read_csv(tmp_path / "chain_error.csv")
    assert list(table["joint"]) == list(JOINT_NAMES)
    assert write_ground_truth(tmp_path, [], pd.DataFrame(rows)) == ""  # no ground truth, no section


def test_the_chain_budget_tool_refuses_a_bad_pair(capsys):
    from rhhi.chain_budget import main as budget_main

    with pytest.raises(SystemExit) as exc:
        budget_main(["--pair", "0"])
    assert exc.value.code == 2 and "--pair: expected a pair index >= 1" in capsys.readouterr().err
