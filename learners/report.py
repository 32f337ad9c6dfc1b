"""Rendering of `rhhi evaluate`'s outputs: tables, figures and report.md (the computing is in learners.evaluation).

Writes into REPORT_DIR (see docs/evaluation.md for every column):

* ``results.csv`` — one row per trial evaluation (learners.evaluation.COLUMNS);
* ``therapist.csv`` — each aligned repetition scored against its own variation's band (the reference);
* ``summary.csv`` — per persona, method and case: mean, SD, median of the participant means;
* ``anova.csv`` / ``posthoc.csv`` — the study's table layout: one row per measure and case, the
  RM-ANOVA's SS, df1, df2, MS, F, p per source; the Holm-corrected post-hoc T, df, p per contrast;
  ``anova_long.csv``, ``posthoc_long.csv``, ``normality.csv``, ``excluded.csv`` — the same in full;
* ``reconstruction.png`` — the therapist's band and each learner's τ̂ for one unseen trial, all ten joints;
* ``outcomes.png`` — the participant means per persona, method and case as points with mean ± 95 % CI,
  the therapist's own as reference;
* ``fits.csv`` (learners.fitlog) — one row per fit: parameters, chosen K, BIC curve, at the cap, seconds;
* ``sensitivity.csv`` (learners.sensitivity, with --sensitivity) — TP-GMM − LUT per variant with 95 % CIs;
* ``report.md`` — everything together; ``datasets/`` — the cached aligned datasets;
  ``partial.jsonl`` — the fits done so far (a rerun resumes from it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from learners.dataset import PairTaskDataset
from learners.params import natural_key

JOINT_LABELS = (
    "trunk flexion",
    "trunk lateral",
    "trunk rotation",
    "clavicle protraction",
    "clavicle elevation",
    "shoulder flexion",
    "shoulder abduction",
    "shoulder rotation",
    "elbow flexion",
    "forearm pronation",
)
MEASURE_LABELS = {"epsilon": "ε", "delta_peak": "Δτ_peak", "coverage": "C (%)"}
SOURCES = ("persona", "method", "persona * method")


def _stars(p: float) -> str:
    if not isinstance(p, float | int) or math.isnan(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


def _fmt(value: Any, digits: int = 3) -> str:
    if isinstance(value, float | np.floating):
        if math.isnan(value):
            return "-"
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(frame: Any, float_digits: int = 3) -> str:
    """A pandas DataFrame as a GitHub markdown table."""
    cols = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt(v, float_digits) for v in row) + " |")
    return "\n".join(lines)


def anova_wide(anova: Any) -> Any:
    """The RM-ANOVA as in the study's table: one row per measure and case; SS, df1, df2, MS, F, p per source."""
    import pandas as pd

    rows = []
    if len(anova):
        for (measure, case), g in anova.groupby(["measure", "case"], sort=False):
            row: dict[str, Any] = {"measure": measure, "case": case}
            for source in SOURCES:
                s = g[g["Source"] == source]
                for col, name in (
                    ("SS", "SS"),
                    ("ddof1", "df1"),
                    ("ddof2", "df2"),
                    ("MS", "MS"),
                    ("F", "F"),
                    ("p", "p"),
                ):
                    row[f"{source} {name}"] = float(s[col].iloc[0]) if len(s) else np.nan
                row[f"{source} sig"] = _stars(row[f"{source} p"])
                row[f"{source} correction"] = str(s["correction"].iloc[0]) if len(s) else ""
            rows.append(row)
    frame = pd.DataFrame(rows)
    if len(frame):
        order = {m: i for i, m in enumerate(MEASURE_LABELS)}
        frame = frame.sort_values(
            ["measure", "case"],
            key=lambda c: c.map(order) if c.name == "measure" else c.map({"validation": 0, "generalisation": 1}),
        ).reset_index(drop=True)
    return frame


def posthoc_wide(posthoc: Any) -> Any:
    """Holm-corrected post-hoc tests as in the study's table: T, df, p per contrast; '-' where not run."""
    import pandas as pd

    if not len(posthoc):
        return pd.DataFrame()
    labels: list[str] = []

    def label(r: Any) -> str:
        within = ""
        if r["Contrast"] == "persona * method":
            within = f" in {r.get('persona', '')}"
            name = f"method {r['A']}-{r['B']}{within}"
        else:
            name = f"{r['Contrast']} {r['A']}-{r['B']}"
        return name

    ph = posthoc.copy()
    ph["label"] = [label(r) for _, r in ph.iterrows()]
    for name in ph["label"]:
        if name not in labels:
            labels.append(name)
    labels.sort(key=lambda s: (not s.startswith("persona"), natural_key(s)))
    rows = []
    for (measure, case), g in ph.groupby(["measure", "case"], sort=False):
        row: dict[str, Any] = {"measure": measure, "case": case}
        for name in labels:
            s = g[g["label"] == name]
            row[f"{name} T"] = float(s["T"].iloc[0]) if len(s) else np.nan
            row[f"{name} df"] = float(s["dof"].iloc[0]) if len(s) else np.nan
            row[f"{name} p"] = float(s["p_corr"].iloc[0]) if len(s) else np.nan
            row[f"{name} sig"] = _stars(row[f"{name} p"])
        rows.append(row)
    order = {m: i for i, m in enumerate(MEASURE_LABELS)}
    frame = pd.DataFrame(rows)
    return frame.sort_values(
        ["measure", "case"],
        key=lambda c: c.map(order) if c.name == "measure" else c.map({"validation": 0, "generalisation": 1}),
    ).reset_index(drop=True)


def summary_table(results: Any, therapist: Any) -> Any:
    """Per persona, method and case: mean, SD, median of the participant means (n = pairs); therapist rows too."""
    import pandas as pd

    from learners.stats import MEASURES, participant_means

    means = participant_means(results, MEASURES)
    parts = [means]
    if len(therapist):
        ref = therapist.groupby(["pair", "persona"], as_index=False)[list(MEASURES)].mean()
        ref["method"] = "therapist"
        ref["case"] = "reference"
        parts.append(ref)
    allm = pd.concat(parts, ignore_index=True)
    rows = []
    for (persona, method, case), g in allm.groupby(["persona", "method", "case"]):
        row: dict[str, Any] = {"persona": persona, "method": method, "case": case, "n": int(len(g))}
        for m in MEASURES:
            row[f"{m} mean"] = float(g[m].mean())
            row[f"{m} sd"] = float(g[m].std(ddof=1)) if len(g) > 1 else np.nan
            row[f"{m} median"] = float(g[m].median())
        rows.append(row)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------- figures


AXIS_LABELS = {
    "epsilon": r"$\varepsilon$ (dimensionless)",
    "delta_peak": r"$\Delta\tau_{\mathrm{peak}}$ (dimensionless)",
    "coverage": r"$C$ (%)",
}
MATH_TITLES = {
    "epsilon": r"normalised error $\varepsilon$",
    "delta_peak": r"normalised peak difference $\Delta\tau_{\mathrm{peak}}$",
    "coverage": r"coverage $C$",
}


def plot_reconstruction(example: Mapping[str, Any], path: str | Path) -> Path:
    """All ten joints of one unseen trial: the therapist's band and mid-range, the trial's τ, each learner's τ̂."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    band = example["band"]
    t = np.linspace(0.0, 1.0, band.n_samples)
    n_dof = band.mid.shape[1]
    n_cols = 5
    n_rows = int(math.ceil(n_dof / n_cols))
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.3 * n_cols, 2.9 * n_rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for d in range(n_rows * n_cols):
        ax = axes[d // n_cols][d % n_cols]
        if d >= n_dof:
            ax.set_visible(False)
            continue
        ax.fill_between(t, band.lo[:, d], band.hi[:, d], color="0.85", label="therapist band (min–max of repetitions)")
        ax.plot(t, band.mid[:, d], "k:", lw=1.2, label=r"mid-range $m_\zeta$")
        if example.get("tau_true") is not None:
            ax.plot(t, example["tau_true"][:, d], color="0.4", lw=0.9, label=r"this trial's $\tau$")
        for k, name in enumerate(sorted(example["tau_hat"])):  # the colours of plot_outcomes (sorted methods)
            tau_hat = example["tau_hat"][name]
            ax.plot(t, tau_hat[:, d], color=colours[k % len(colours)], lw=1.4, label=rf"{name} $\hat{{\tau}}$")
        ax.set_title(JOINT_LABELS[d] if d < len(JOINT_LABELS) else f"joint {d}", fontsize=9)
        ax.set_xlabel("normalised time (–)", fontsize=8)
        ax.set_ylabel(r"$\tau$ (N·m)", fontsize=8)
        ax.tick_params(labelsize=7)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    ds = example["dataset"]
    fig.suptitle(
        f"pair {ds.pair}, {ds.persona} {ds.task.replace('_', ' ')}, unseen variation {example['variation']}, "
        f"repetition {example['repetition']}",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mean_ci95(values: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95 % t confidence interval (nan for n < 2)."""
    from scipy import stats as st

    n = values.size
    if n == 0:
        return math.nan, math.nan
    if n < 2:
        return float(values.mean()), math.nan
    return float(values.mean()), float(st.t.ppf(0.975, n - 1) * values.std(ddof=1) / math.sqrt(n))


def plot_outcomes(results: Any, therapist: Any, path: str | Path) -> Path:
    """Participant means per persona as points, with mean ± 95 % CI over participants; therapist in grey.

    Points rather than box plots: the study has 14 participants, a test cohort two; a box of two
    points says nothing a pair of points does not."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from learners.stats import MEASURES, participant_means

    means = participant_means(results, MEASURES)
    ref = therapist.groupby(["pair", "persona"], as_index=False)[list(MEASURES)].mean() if len(therapist) else None
    personas = sorted(means["persona"].unique(), key=natural_key)
    methods = sorted(means["method"].unique())
    cases = ("validation", "generalisation")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(1, len(MEASURES), figsize=(5.2 * len(MEASURES), 4.4), squeeze=False)
    groups: list[tuple[str, str | None, Any, str]] = []  # (label, case, colour, marker)
    if ref is not None:
        groups.append(("therapist (own variability)", None, "0.55", "s"))
    for k, method in enumerate(methods):
        for case in cases:
            groups.append((f"{method} {case}", case, colours[k % len(colours)], "o" if case == "validation" else "^"))
    width = 0.8 / max(len(groups), 1)
    rng = np.random.default_rng(0)
    for ax, measure in zip(axes[0], MEASURES, strict=True):
        for i, persona in enumerate(personas):
            for g, (label, case, colour, marker) in enumerate(groups):
                if case is None:
                    assert ref is not None
                    vals = ref.loc[ref["persona"] == persona, measure].to_numpy()
                else:
                    method = label[: -len(case) - 1]
                    sel = (means["persona"] == persona) & (means["method"] == method) & (means["case"] == case)
                    vals = means.loc[sel, measure].to_numpy()
                if not vals.size:
                    continue
                pos = i - 0.4 + width * (g + 0.5)
                jitter = rng.uniform(-0.15, 0.15, vals.size) * width
                filled = case != "generalisation"
                ax.scatter(
                    pos + jitter,
                    vals,
                    s=14,
                    marker=marker,
                    facecolors=colour if filled else "none",
                    edgecolors=colour,
                    alpha=0.7,
                    lw=0.8,
                    zorder=2,
                )
                mean, half = _mean_ci95(vals)
                ax.errorbar(
                    [pos],
                    [mean],
                    yerr=None if math.isnan(half) else [[half], [half]],
                    fmt="_",
                    color="k",
                    ms=12,
                    capsize=3,
                    lw=1.2,
                    zorder=3,
                )
        ax.set_xticks(range(len(personas)))
        ax.set_xticklabels(personas)
        ax.set_xlabel("patient persona")
        ax.set_ylabel(AXIS_LABELS[measure])
        ax.set_title(MATH_TITLES[measure], fontsize=10)
        if measure != "coverage":
            ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="", marker=m, color=c, markerfacecolor=c if case != "generalisation" else "none", label=lab)
        for lab, case, c, m in groups
    ]
    handles.append(Line2D([], [], ls="", marker="_", color="k", ms=12, label="mean ± 95 % CI over participants"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), fontsize=8, frameon=False)
    n = means["pair"].nunique()
    fig.suptitle(f"participant means (one point per participant, n = {n}); dashed: the band's bound", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 0.95))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- the command


def write_markdown(
    path: Path,
    datasets: Sequence[PairTaskDataset],
    results: Any,
    analysis: Any,
    anova: Any,
    posthoc: Any,
    summary: Any,
    example: Mapping[str, Any] | None,
    info: Mapping[str, Any],
) -> Path:
    lines = ["# Evaluation report", ""]
    lines += [
        f"Learners: {', '.join(info['learners'])}; parameters: "
        + ("; ".join(f"{k} {v}" for k, v in info["params"].items() if v) or "defaults")
        + f"; seed {info['seed']}; workers {info['workers']}"
        + (f"; dask {info['dask']}" if info["dask"] else ""),
        "",
    ]
    t = info["timings"]
    lines += [
        f"{len(datasets)} pair-task datasets, {info['n_fits']} fits, {len(results)} trial evaluations. "
        f"Time: datasets {t['datasets_s']:.0f} s, fits {t['fits_s']:.0f} s, total {t['total_s']:.0f} s.",
        "",
    ]
    counts = results.groupby(["method", "case"]).size().reset_index(name="evaluations")
    lines += ["Evaluations per method and case:", "", markdown_table(counts), ""]
    excluded = [(ds.key, label, reason) for ds in datasets for label, reason in sorted(ds.excluded.items())]
    lines += ["## Datasets", ""]
    procs = sorted({ds.processing for ds in datasets})
    lines += [f"Processing: {'; '.join(procs)}.", ""]
    if excluded:
        lines += ["Excluded variations:", ""] + [f"- {k}: `{label}` — {reason}" for k, label, reason in excluded]
    else:
        lines += ["No variation was excluded (every one had at least 4 usable trials)."]
    notes = [f"- {ds.key}: {n}" for ds in datasets for n in ds.notes]
    if notes:
        lines += ["", "Notes:", ""] + notes[:50] + ([f"- … {len(notes) - 50} more"] if len(notes) > 50 else [])
    lines += ["", "## Repeated-measures ANOVA (persona × method)", ""]
    if len(anova):
        show = anova[
            ["measure", "case"]
            + [c for c in anova.columns if c.split(" ")[-1] in ("SS", "df1", "df2", "MS", "F", "p", "sig")]
        ]
        lines += [markdown_table(show), ""]
        lines += [
            "p is Greenhouse–Geisser corrected where Mauchly's test rejects sphericity "
            "(see anova_long.csv, columns correction, p_spher).",
            "",
        ]
    else:
        lines += ["No ANOVA could be run (it needs at least 3 complete participants).", ""]
    lines += ["## Post-hoc tests (Holm-corrected, paired)", ""]
    lines += [markdown_table(posthoc) if len(posthoc) else "None.", ""]
    if len(analysis.excluded):
        lines += ["Participants left out of an analysis:", "", markdown_table(analysis.excluded), ""]
    lines += ["## Summary (participant means)", "", markdown_table(summary), ""]
    lines += ["## Figures", ""]
    if example is not None:
        ds = example["dataset"]
        lines += [
            "![reconstruction](reconstruction.png)",
            "",
            f"The therapist's band (grey) and mid-range (dotted) for pair {ds.pair}, {ds.task}, unseen "
            f"variation {example['variation']}, repetition {example['repetition']}, with each learner's "
            f"reconstruction (combination 0, sampling 0), all ten joints.",
            "",
        ]
    lines += [
        "![outcomes](outcomes.png)",
        "",
        "Participant means per persona (one point per participant): each method in validation (filled) and "
        "generalisation (open); grey squares: the therapist's own repetitions scored against their band; "
        "black bars: mean ± 95 % CI over participants (t interval).",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


__all__ = [
    "anova_wide",
    "markdown_table",
    "plot_outcomes",
    "plot_reconstruction",
    "posthoc_wide",
    "summary_table",
    "write_markdown",
]
