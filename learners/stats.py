"""The study's statistics: per-participant means, 1.5 IQR outliers, normality, two-way RM-ANOVA, Holm post-hoc.

Input: one row per trial evaluation with the DOF-averaged measures (columns
``pair, persona, method, case, epsilon, delta_peak, coverage`` and any
others). Steps (paper, section 3, Statistical Analysis):

1. average over combinations, samplings and trials → one value per
   participant (pair), persona, method and case;
2. per measure and case, remove outliers beyond 1.5 IQR of their
   persona × method cell; because a repeated-measures design needs every
   participant in every cell, a participant with an outlier in any cell is
   left out of that measure's analysis (listwise), and the report lists who;
3. Shapiro–Wilk normality per cell (reported, not a gate: the study ran the
   ANOVA after checking);
4. two-way repeated-measures ANOVA (persona × method) with Mauchly's test;
   the Greenhouse–Geisser corrected p is the one reported where sphericity
   is rejected (p_spher < 0.05);
5. Holm-corrected paired post-hoc tests of persona and of method where the
   interaction is not significant, of method within persona where it is.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from learners.errors import LearnerError

MEASURES = ("epsilon", "delta_peak", "coverage")
FACTORS = ("persona", "method")
SUBJECT = "pair"
ALPHA = 0.05


def participant_means(results: pd.DataFrame, measures: Iterable[str] = MEASURES) -> pd.DataFrame:
    """One row per pair, persona, method, case: the mean of each measure over all its evaluations."""
    missing = {SUBJECT, *FACTORS, "case", *measures} - set(results.columns)
    if missing:
        raise LearnerError(f"results: missing columns {sorted(missing)}")
    return results.groupby([SUBJECT, *FACTORS, "case"], as_index=False)[list(measures)].mean()


def iqr_outliers(values: pd.Series, k: float = 1.5) -> pd.Series:
    """Boolean mask of values outside [Q1 − k·IQR, Q3 + k·IQR]."""
    q1, q3 = np.nanpercentile(values, [25, 75])
    iqr = q3 - q1
    return (values < q1 - k * iqr) | (values > q3 + k * iqr)


def remove_outliers(means: pd.DataFrame, measure: str) -> tuple[pd.DataFrame, list]:
    """Drop the participants with a 1.5 IQR outlier in any persona × method cell (listwise, see module doc)."""
    mask = means.groupby(list(FACTORS), group_keys=False)[measure].apply(iqr_outliers)
    removed = sorted(means.loc[mask.reindex(means.index, fill_value=False), SUBJECT].unique().tolist())
    clean = means[~means[SUBJECT].isin(removed)]
    # participants missing a cell cannot enter a repeated-measures design either
    cells = clean.groupby(SUBJECT)[list(FACTORS)].apply(lambda g: len(g.drop_duplicates()))
    n_cells = clean[list(FACTORS)].drop_duplicates().shape[0]
    incomplete = sorted(cells[cells < n_cells].index.tolist())
    return clean[~clean[SUBJECT].isin(incomplete)], removed + incomplete


def normality(means: pd.DataFrame, measure: str) -> pd.DataFrame:
    """Shapiro–Wilk per persona × method cell: columns persona, method, W, pval, normal."""
    import pingouin as pg

    rows = []
    for (persona, method), cell in means.groupby(list(FACTORS)):
        values = cell[measure].to_numpy()
        if len(values) > 3 and np.ptp(values) > 0:  # pingouin asserts more than 3 samples
            res = pg.normality(values)
            rows.append(
                {
                    "persona": persona,
                    "method": method,
                    "W": float(res["W"].iloc[0]),
                    "pval": float(res["pval"].iloc[0]),
                    "normal": bool(res["normal"].iloc[0]),
                }
            )
        else:
            rows.append({"persona": persona, "method": method, "W": np.nan, "pval": np.nan, "normal": False})
    return pd.DataFrame(rows)


def rm_anova(means: pd.DataFrame, measure: str) -> pd.DataFrame:
    """Two-way RM-ANOVA (persona × method) of one measure; columns as pingouin's plus `p` (the one to report)."""
    import pingouin as pg

    if means[SUBJECT].nunique() < 3:
        n = means[SUBJECT].nunique()
        raise LearnerError(f"rm-anova of {measure}: needs at least 3 complete participants, got {n}")
    for factor in FACTORS:
        levels = sorted(map(str, means[factor].unique()))
        if len(levels) < 2:
            raise LearnerError(f"rm-anova of {measure}: {factor} has one level ({', '.join(levels)}); needs two")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = pg.rm_anova(
            data=means, dv=measure, within=list(FACTORS), subject=SUBJECT, correction=True, detailed=True
        )
    # pingouin < 0.6 spells its columns with hyphens
    table = table.rename(
        columns={"p-unc": "p_unc", "p-GG-corr": "p_GG_corr", "p-spher": "p_spher", "W-spher": "W_spher"}
    )
    if "p_GG_corr" not in table:
        table["p_GG_corr"] = table["p_unc"]
    if "p_spher" not in table:
        table["p_spher"] = np.nan
    violated = table["p_spher"].fillna(1.0) < ALPHA
    table["p"] = np.where(violated, table["p_GG_corr"], table["p_unc"])
    table["correction"] = np.where(violated, "Greenhouse-Geisser", "none")
    table.insert(0, "measure", measure)
    return table


def posthoc(means: pd.DataFrame, measure: str, interaction_significant: bool) -> pd.DataFrame:
    """Holm-corrected paired t-tests (see module doc for which contrasts)."""
    import pingouin as pg

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if interaction_significant:
            table = pg.pairwise_tests(
                data=means, dv=measure, within=["persona", "method"], subject=SUBJECT, padjust="holm"
            )
            table = table[table["Contrast"] == "persona * method"]
        else:
            parts = [
                pg.pairwise_tests(data=means, dv=measure, within=factor, subject=SUBJECT, padjust="holm")
                for factor in FACTORS
            ]
            table = pd.concat(parts, ignore_index=True)
    table = table.rename(columns={"p-unc": "p_unc", "p-corr": "p_corr", "p-adjust": "p_adjust"})
    if "p_corr" not in table:
        table["p_corr"] = table["p_unc"]
    table["p_corr"] = table["p_corr"].fillna(table["p_unc"])  # a single comparison needs no correction
    table.insert(0, "measure", measure)
    return table.reset_index(drop=True)


@dataclass
class Analysis:
    """Everything the report shows: per case and measure."""

    means: pd.DataFrame
    anova: pd.DataFrame
    posthoc: pd.DataFrame
    normality: pd.DataFrame
    excluded: pd.DataFrame  # case, measure, pair, reason


def analyse(results: pd.DataFrame, measures: Iterable[str] = MEASURES) -> Analysis:
    """The whole statistics step over both cases (validation, generalisation) and every measure."""
    measures = tuple(measures)
    means = participant_means(results, measures)
    anovas, posthocs, norms = [], [], []
    excluded: list[dict[str, Any]] = []
    for case, case_means in means.groupby("case"):
        for measure in measures:
            clean, removed = remove_outliers(case_means, measure)
            excluded.extend(
                {"case": case, "measure": measure, "pair": p, "reason": "1.5 IQR outlier or incomplete"}
                for p in removed
            )
            norm = normality(clean, measure)
            norm.insert(0, "measure", measure)
            norm.insert(0, "case", case)
            norms.append(norm)
            try:
                table = rm_anova(clean, measure)
            except LearnerError as exc:
                excluded.append({"case": case, "measure": measure, "pair": "-", "reason": str(exc)})
                continue
            table.insert(0, "case", case)
            anovas.append(table)
            inter = table[table["Source"] == "persona * method"]
            significant = bool(len(inter) and inter["p"].iloc[0] < ALPHA)
            ph = posthoc(clean, measure, significant)
            ph.insert(0, "case", case)
            posthocs.append(ph)
    cat = lambda parts: pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()  # noqa: E731
    return Analysis(
        means=means,
        anova=cat(anovas),
        posthoc=cat(posthocs),
        normality=cat(norms),
        excluded=pd.DataFrame(excluded, columns=["case", "measure", "pair", "reason"]),
    )
