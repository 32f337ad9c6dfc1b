"""Ground truth in the evaluation: each prediction against the true therapist torque, and the sensor chain's own error.

Simulated sessions carry the therapist's true torque; `learners.dataset` processes it with the
filter the measured τ goes through and takes it along the same warping path (VariationData.tau_true).
So for every scored trial two errors can be told apart:

- the learner's error against the true torque, ``rmse_true`` (and against the measured one,
  ``rmse_measured``, the target it was trained on), N·m, the mean over the DOFs of each DOF's RMS;
- the measurement chain's error, processed measured τ − processed true τ: ``chain_rmse`` per trial,
  and per persona and joint in the chain-error table (RMS and relative RMS = RMS(err) / RMS(true)).

Sessions without ground truth give empty (NaN) columns and no table.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from daq.body import JOINT_NAMES
from learners.dataset import PairTaskDataset

GROUND_TRUTH_COLUMNS = ("rmse_true", "rmse_measured", "chain_rmse")
CHAIN_JOINTS = ("shoulder_flexion", "shoulder_abduction", "shoulder_rotation", "elbow_flexion")
"""The joints the chain's relative error is judged on (the arm's main DOFs; docs/simulation.md)."""


def _rms(x: np.ndarray) -> float:
    return float(np.mean(np.sqrt(np.mean(np.asarray(x) ** 2, axis=0))))


def ground_truth_columns(ds: PairTaskDataset, label: str, repetition: int, tau_hat: np.ndarray) -> dict[str, float]:
    """The ground-truth columns of one scored trial (NaN when the dataset has no ground truth)."""
    var = ds.variations[label]
    demo = var.demo(repetition)
    truth = var.truth(repetition)
    if truth is None:
        return {name: float("nan") for name in GROUND_TRUTH_COLUMNS}
    return {
        "rmse_true": _rms(tau_hat - truth),
        "rmse_measured": _rms(tau_hat - demo.tau),
        "chain_rmse": _rms(demo.tau - truth),
    }


def chain_errors(datasets: Sequence[PairTaskDataset]) -> list[dict[str, Any]]:
    """Per persona and joint: RMS of processed measured − processed true τ over every aligned trial,
    the true τ's RMS, and their ratio. [] when no dataset has ground truth."""
    by_persona: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for ds in datasets:
        for var in ds.variations.values():
            if var.tau_true is None:
                continue
            errs, truths = by_persona.setdefault(ds.persona, ([], []))
            for demo, truth in zip(var.demos, var.tau_true, strict=True):
                errs.append(demo.tau - truth)
                truths.append(truth)
    rows = []
    for persona in sorted(by_persona):
        err = np.concatenate(by_persona[persona][0])
        true = np.concatenate(by_persona[persona][1])
        rms_err = np.sqrt(np.mean(err**2, axis=0))
        rms_true = np.sqrt(np.mean(true**2, axis=0))
        for j, name in enumerate(JOINT_NAMES):
            rows.append(
                {
                    "persona": persona,
                    "joint": name,
                    "rms_error_nm": float(rms_err[j]),
                    "rms_true_nm": float(rms_true[j]),
                    "relative": float(rms_err[j] / rms_true[j]) if rms_true[j] > 0 else float("nan"),
                }
            )
    return rows


def write_ground_truth(out_dir: str | Path, datasets: Sequence[PairTaskDataset], results: Any) -> str:
    """chain_error.csv in out_dir, and the report's ground-truth section (markdown; "" without ground truth).

    results: the evaluation's results (a pandas DataFrame with the GROUND_TRUTH_COLUMNS).
    """
    import pandas as pd

    rows = chain_errors(datasets)
    if not rows:
        return ""
    table = pd.DataFrame(rows)
    table.to_csv(Path(out_dir) / "chain_error.csv", index=False, float_format="%.10g")
    lines = [
        "## Ground truth: the learners and the measurement chain",
        "",
        "These sessions carry the therapist's true torque. It went through the same off-line filter and the same "
        "warping path as the measured τ (`learners.dataset`), so the two errors below add up to what ε sees.",
        "",
        "**Learners against the true torque** (mean over DOFs of the per-DOF RMS, N·m; mean over scored trials): "
        "`rmse_true` against the therapist's true torque, `rmse_measured` against the measured torque the learner "
        "was trained on, `chain_rmse` the measured torque's own error on the same trials.",
        "",
        "| persona | method | case | rmse_true | rmse_measured | chain_rmse |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    cols = [c for c in GROUND_TRUTH_COLUMNS if c in results.columns]
    if len(cols) == len(GROUND_TRUTH_COLUMNS):
        grouped = results.groupby(["persona", "method", "case"])[cols].mean().reset_index()
        for _, r in grouped.iterrows():
            lines.append(
                f"| {r['persona']} | {r['method']} | {r['case']} | {r['rmse_true']:.3f} | "
                f"{r['rmse_measured']:.3f} | {r['chain_rmse']:.3f} |"
            )
    lines += [
        "",
        "**The measurement chain's error per joint** (processed measured − processed true τ over every aligned "
        "trial; `chain_error.csv` has every joint): RMS error N·m / RMS of the true torque N·m (relative).",
        "",
        "| persona | " + " | ".join(CHAIN_JOINTS) + " |",
        "| --- |" + " --- |" * len(CHAIN_JOINTS),
    ]
    for persona in sorted(table["persona"].unique()):
        cells = []
        for joint in CHAIN_JOINTS:
            r = table[(table["persona"] == persona) & (table["joint"] == joint)].iloc[0]
            cells.append(f"{r['rms_error_nm']:.3f} / {r['rms_true_nm']:.3f} ({100 * r['relative']:.1f} %)")
        lines.append(f"| {persona} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
