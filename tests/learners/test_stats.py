"""learners.stats: the RM-ANOVA matches pingouin called directly and statsmodels' AnovaRM; outliers; post-hoc."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from learners.stats import analyse, iqr_outliers, participant_means, remove_outliers, rm_anova


def planted(seed=0, n_pairs=12, outlier=None):
    rng = np.random.default_rng(seed)
    rows = []
    for pair in range(n_pairs):
        subject = rng.normal(scale=0.2)
        for persona, p_eff in (("P1", 0.8), ("P2", 0.0), ("P3", 0.1)):
            for method, m_eff in (("tpgmm", 0.0), ("lut", 0.3)):
                for case in ("validation", "generalisation"):
                    for k in range(3):  # three evaluations to average
                        eps = 1.0 + subject + p_eff + m_eff + rng.normal(scale=0.1)
                        rows.append(
                            {
                                "pair": f"A{pair:02d}",
                                "persona": persona,
                                "method": method,
                                "case": case,
                                "combination": k,
                                "epsilon": eps,
                                "delta_peak": eps * 0.5,
                                "coverage": 80 - 10 * eps,
                            }
                        )
    df = pd.DataFrame(rows)
    if outlier is not None:
        df.loc[(df.pair == outlier) & (df.persona == "P2") & (df.method == "lut"), "epsilon"] = 50.0
    return df


def test_anova_matches_pingouin_and_statsmodels():
    import pingouin as pg
    from statsmodels.stats.anova import AnovaRM

    means = participant_means(planted())
    val = means[means.case == "validation"]
    ours = rm_anova(val, "epsilon").set_index("Source")
    direct = pg.rm_anova(
        data=val, dv="epsilon", within=["persona", "method"], subject="pair", correction=True, detailed=True
    ).set_index("Source")
    np.testing.assert_allclose(ours["F"], direct["F"])
    sm = AnovaRM(val, depvar="epsilon", subject="pair", within=["persona", "method"]).fit().anova_table
    np.testing.assert_allclose(ours.loc["persona", "F"], sm.loc["persona", "F Value"], rtol=1e-9)
    np.testing.assert_allclose(ours.loc["method", "F"], sm.loc["method", "F Value"], rtol=1e-9)
    np.testing.assert_allclose(ours.loc["persona * method", "F"], sm.loc["persona:method", "F Value"], rtol=1e-9)
    # the planted effects are found
    assert ours.loc["persona", "p"] < 1e-6 and ours.loc["method", "p"] < 1e-6


def test_iqr_outliers_flags_only_the_far_value():
    mask = iqr_outliers(pd.Series([1.0, 1.1, 0.9, 1.05, 0.95, 9.0]))
    assert mask.tolist() == [False] * 5 + [True]


def test_an_outlier_removes_that_participant_from_that_measure_only():
    means = participant_means(planted(outlier="A03"))
    val = means[means.case == "validation"]
    clean, removed = remove_outliers(val, "epsilon")
    assert "A03" in removed
    assert "A03" not in set(clean.pair)
    # every remaining participant has all six cells
    assert (clean.groupby("pair").size() == 6).all()
    _, removed_cov = remove_outliers(val, "coverage")
    assert "A03" not in removed_cov


def test_analyse_reports_every_case_and_measure_with_posthoc():
    result = analyse(planted(outlier="A05"))
    assert set(result.anova["case"]) == {"validation", "generalisation"}
    assert set(result.anova["measure"]) == {"epsilon", "delta_peak", "coverage"}
    assert len(result.anova) == 2 * 3 * 3  # three sources per ANOVA
    assert not result.posthoc.empty and (result.posthoc["p_corr"] >= result.posthoc["p_unc"] - 1e-12).all()
    assert {"A05"} <= set(result.excluded["pair"])
    assert result.anova["p"].between(0, 1).all()


def test_missing_columns_are_a_clear_error():
    from learners.errors import LearnerError

    with pytest.raises(LearnerError, match="missing columns"):
        participant_means(pd.DataFrame({"pair": [1]}))
