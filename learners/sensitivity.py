"""`rhhi evaluate --sensitivity`: does the verdict TP-GMM vs LUT hold under the choices the paper leaves open?

The method comparison is rerun with one choice changed at a time, the rest as in the main run:

* **K**: chosen by BIC vs fixed K = 3 and K = 6 (only TP-GMM is refitted);
* **LUT filter**: zero-phase vs causal (only the LUT is refitted);
* **conditioning**: the trial's own task frames vs the variation's mean (both refitted).

For each variant, case and measure: per participant (pair) the difference TP-GMM − LUT of the
participant means (learners.stats.participant_means), averaged over the personas; then its mean
over participants with a 95 % t confidence interval (n − 1 degrees of freedom). A negative ε or
Δτ_peak difference, a positive C difference, favour TP-GMM. Each variant's fits run through
learners.evaluation.evaluate into REPORT_DIR/sensitivity/<variant>/ (resumable like the main run);
the table is REPORT_DIR/sensitivity.csv.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from learners.errors import LearnerError

MEASURES = ("epsilon", "delta_peak", "coverage")
LOWER_IS_BETTER = {"epsilon": True, "delta_peak": True, "coverage": False}
MEASURE_NAMES = {"epsilon": "ε", "delta_peak": "Δτ_peak", "coverage": "C (%)"}


DEFAULT_K_CHOICES: tuple[int | None, ...] = (None, 3, 6)


def parse_k_choices(text: str) -> tuple[int | None, ...]:
    """`bic,3,6` -> (None, 3, 6); LearnerError for anything else."""
    out: list[int | None] = []
    for item in (t.strip() for t in text.split(",")):
        if item.lower() == "bic":
            out.append(None)
        elif item.isdigit() and int(item) >= 1:
            out.append(int(item))
        else:
            raise LearnerError(f"--sensitivity-k {text!r}: expected a comma-separated list of 'bic' and positive K")
    if not out:
        raise LearnerError(f"--sensitivity-k {text!r}: expected at least one choice")
    return tuple(dict.fromkeys(out))


def variants(
    params: Mapping[str, Mapping[str, Any]],
    protocol: Mapping[str, Any],
    k_choices: Sequence[int | None] = DEFAULT_K_CHOICES,
) -> list[dict[str, Any]]:
    """The variants to run besides the main one: {name, choice, refit (learner names), params, protocol}."""
    from learners.registry import create_learner

    tp = create_learner("tpgmm", **dict(params.get("tpgmm", {}))).get_params()
    lut = create_learner("lut", **dict(params.get("lut", {}))).get_params()
    out: list[dict[str, Any]] = []
    base_k = tp.get("n_components")
    for k in k_choices:
        if k == base_k:
            continue
        p = {**dict(params.get("tpgmm", {})), "n_components": k}
        name = "K by BIC" if k is None else f"K = {k} (fixed)"
        out.append({"name": name, "choice": "K", "refit": ["tpgmm"], "params": {"tpgmm": p}, "protocol": {}})
    other = "causal" if lut.get("filter", "zero_phase") == "zero_phase" else "zero_phase"
    out.append(
        {
            "name": f"LUT filter {other.replace('_', '-')}",
            "choice": "LUT filter",
            "refit": ["lut"],
            "params": {"lut": {**dict(params.get("lut", {})), "filter": other}},
            "protocol": {},
        }
    )
    cond = "mean" if protocol.get("conditioning", "trial") == "trial" else "trial"
    out.append(
        {
            "name": f"conditioning {cond}",
            "choice": "conditioning",
            "refit": ["tpgmm", "lut"],
            "params": {},
            "protocol": {"conditioning": cond},
        }
    )
    return out


def baseline_name(params: Mapping[str, Mapping[str, Any]], protocol: Mapping[str, Any]) -> str:
    from learners.registry import create_learner

    tp = create_learner("tpgmm", **dict(params.get("tpgmm", {}))).get_params()
    lut = create_learner("lut", **dict(params.get("lut", {}))).get_params()
    k = tp.get("n_components")
    return (
        f"main run (K {'by BIC' if k is None else f'= {k}'}, LUT filter "
        f"{str(lut.get('filter', 'zero_phase')).replace('_', '-')}, conditioning {protocol.get('conditioning')})"
    )


def method_differences(results: Any, variant: str, choice: str) -> list[dict[str, Any]]:
    """TP-GMM − LUT per case and measure: mean over participants and its 95 % t interval."""
    import numpy as np
    from scipy import stats as st

    from learners.stats import participant_means

    means = participant_means(results, MEASURES)
    rows = []
    for case in ("validation", "generalisation"):
        c = means[means["case"] == case]
        wide = c.pivot_table(index=["pair", "persona"], columns="method", values=list(MEASURES))
        for m in MEASURES:
            if (m, "tpgmm") not in wide.columns or (m, "lut") not in wide.columns:
                continue
            d = (wide[(m, "tpgmm")] - wide[(m, "lut")]).dropna()
            per_pair = d.groupby(level="pair").mean().to_numpy()
            n = int(per_pair.size)
            mean = float(per_pair.mean()) if n else math.nan
            if n >= 2:
                half = float(st.t.ppf(0.975, n - 1) * per_pair.std(ddof=1) / np.sqrt(n))
            else:
                half = math.nan
            lo, hi = mean - half, mean + half
            better = -1.0 if LOWER_IS_BETTER[m] else 1.0
            if not (math.isfinite(lo) and math.isfinite(hi)):
                verdict = "n < 2"
            elif better * lo > 0 and better * hi > 0:
                verdict = "TP-GMM better"
            elif better * lo < 0 and better * hi < 0:
                verdict = "LUT better"
            else:
                verdict = "no difference (CI includes 0)"
            rows.append(
                {
                    "variant": variant,
                    "choice": choice,
                    "case": case,
                    "measure": m,
                    "n": n,
                    "tpgmm": float(wide[(m, "tpgmm")].groupby(level="pair").mean().mean()),
                    "lut": float(wide[(m, "lut")].groupby(level="pair").mean().mean()),
                    "diff": mean,
                    "ci_lo": lo,
                    "ci_hi": hi,
                    "verdict": verdict,
                }
            )
    return rows


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def run_sensitivity(
    datasets: Sequence[tuple[str, Any]],
    out: Path,
    learners: Sequence[str],
    params: Mapping[str, Mapping[str, Any]],
    seed: int,
    workers: int,
    dask_address: str | None,
    progress: bool,
    protocol: Mapping[str, Any],
    results: Any,
    k_choices: Sequence[int | None] = DEFAULT_K_CHOICES,
) -> dict[str, Any]:
    """Run every variant (reusing the main run's fits of the learner a variant does not change)."""
    import pandas as pd

    from learners.evaluation import evaluate

    if "tpgmm" not in learners or "lut" not in learners:
        raise LearnerError("--sensitivity compares tpgmm with lut: evaluate both (--learners tpgmm,lut)")
    main = results[results["method"].isin(["tpgmm", "lut"])]
    rows = method_differences(main, baseline_name(params, protocol), "main run")
    runs = []
    for v in variants(params, protocol, k_choices):
        p = {name: dict(params.get(name, {})) for name in v["refit"]}
        for name, override in v["params"].items():
            p[name] = dict(override)
        proto = {**dict(protocol), **v["protocol"]}
        fitted = evaluate(
            datasets,
            out / "sensitivity" / _slug(v["name"]),
            v["refit"],
            p,
            seed,
            workers,
            dask_address,
            progress,
            protocol=proto,
            desc=f"sensitivity: {v['name']}",
        )
        frame = pd.DataFrame(fitted)
        frame["pair"] = frame["pair"].astype(str)
        kept = main[~main["method"].isin(v["refit"])]
        combined = pd.concat([kept, frame[[c for c in kept.columns if c in frame.columns]]], ignore_index=True)
        rows += method_differences(combined, v["name"], v["choice"])
        runs.append({"name": v["name"], "refit": v["refit"], "params": p, "protocol": proto})
    table = pd.DataFrame(rows)
    path = out / "sensitivity.csv"
    table.to_csv(path, index=False, float_format="%.6g")
    return {"table": table, "path": path, "runs": runs}


def sensitivity_markdown(sens: Mapping[str, Any]) -> list[str]:
    """The report's sensitivity section: one row per variant and case, the three differences with CIs."""
    table = sens["table"]
    lines = ["## Sensitivity of the verdict (TP-GMM − LUT)", ""]
    lines += [
        "Per variant one choice differs from the main run. Cells: mean difference TP-GMM − LUT over "
        "participants [95 % CI]; negative ε and Δτ_peak, positive C favour TP-GMM. "
        "Bold: the CI excludes 0.",
        "",
    ]
    header = ["variant", "case", *(MEASURE_NAMES[m] for m in MEASURES), "n"]
    lines += ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    if len(table):
        for (variant, case), g in table.groupby(["variant", "case"], sort=False):
            cells = []
            for m in MEASURES:
                r = g[g["measure"] == m]
                if not len(r):
                    cells.append("-")
                    continue
                r0 = r.iloc[0]
                text = f"{r0['diff']:+.3f} [{r0['ci_lo']:+.3f}, {r0['ci_hi']:+.3f}]"
                cells.append(f"**{text}**" if str(r0["verdict"]).endswith("better") else text)
            lines.append("| " + " | ".join([str(variant), str(case), *cells, str(int(g["n"].iloc[0]))]) + " |")
    lines += ["", "Variants run (sensitivity/<variant>/, resumable):", ""]
    for run in sens.get("runs", []):
        lines.append(f"- {run['name']}: refitted {', '.join(run['refit'])}; `{json.dumps(run['params'])}`")
    lines += ["", "Table: sensitivity.csv (with each method's mean and the verdict per row).", ""]
    return lines


__all__ = [
    "DEFAULT_K_CHOICES",
    "parse_k_choices",
    "method_differences",
    "run_sensitivity",
    "sensitivity_markdown",
    "variants",
]
