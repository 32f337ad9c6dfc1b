"""learners.report and `rhhi evaluate`: the study's tables from planted results, the command end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from learners.evaluation import COLUMNS
from learners.report import anova_wide, markdown_table, plot_outcomes, posthoc_wide, summary_table
from learners.stats import analyse
from rhhi.cli import main
from tests.learners.test_dataset import write_session_file
from tests.learners.test_evaluation import cohort_session


def planted_results(n_pairs: int = 6, seed: int = 0) -> pd.DataFrame:
    """Rows as evaluate writes them: persona P1 worse (higher epsilon), tpgmm better in generalisation."""
    rng = np.random.default_rng(seed)
    rows = []
    for pair in range(1, n_pairs + 1):
        for persona, shift in (("P1", 0.3), ("P2", 0.0), ("P3", 0.0)):
            for method in ("lut", "tpgmm"):
                for case in ("validation", "generalisation"):
                    gain = -0.2 if (method == "tpgmm" and case == "generalisation") else 0.0
                    for k in range(4):
                        eps = 0.8 + shift + gain + rng.normal(0, 0.05)
                        rows.append(
                            {
                                "pair": str(pair),
                                "persona": persona,
                                "task": f"task{persona}",
                                "method": method,
                                "case": case,
                                "combination": k,
                                "sampling": 0,
                                "variation": "a/b",
                                "repetition": 1,
                                "epsilon": eps,
                                "delta_peak": eps + rng.normal(0, 0.05),
                                "coverage": 100 - 40 * eps + rng.normal(0, 1),
                                "unseen": "",
                            }
                        )
    return pd.DataFrame(rows)


def test_tables_laid_out_like_the_study() -> None:
    results = planted_results()
    analysis = analyse(results)
    anova = anova_wide(analysis.anova)
    canonical = [(m, c) for m in ("epsilon", "delta_peak", "coverage") for c in ("validation", "generalisation")]
    got = list(anova[["measure", "case"]].itertuples(index=False, name=None))
    # in the study's order; a measure-case whose ANOVA could not run (too few participants left after
    # the outlier removal) is missing here and listed in analysis.excluded
    assert got == [mc for mc in canonical if mc in got] and got[:2] == canonical[:2]
    for mc in set(canonical) - set(got):
        assert ((analysis.excluded["measure"] == mc[0]) & (analysis.excluded["case"] == mc[1])).any()
    for source in ("persona", "method", "persona * method"):
        for col in ("SS", "df1", "df2", "MS", "F", "p"):
            assert f"{source} {col}" in anova.columns
    row = anova[(anova["measure"] == "epsilon") & (anova["case"] == "validation")].iloc[0]
    assert row["persona df1"] == 2 and row["method df1"] == 1
    assert row["persona p"] < 0.001 and row["persona sig"] == "***"  # the planted persona effect
    long = analysis.anova[(analysis.anova["measure"] == "epsilon") & (analysis.anova["case"] == "validation")]
    assert row["persona F"] == pytest.approx(float(long.loc[long["Source"] == "persona", "F"].iloc[0]))
    gen = anova[(anova["measure"] == "epsilon") & (anova["case"] == "generalisation")].iloc[0]
    assert gen["method p"] < 0.001
    posthoc = posthoc_wide(analysis.posthoc)
    assert {"persona P1-P2 T", "persona P1-P3 p", "persona P2-P3 df", "method lut-tpgmm T"} <= set(posthoc.columns)
    p12 = posthoc[(posthoc["measure"] == "epsilon") & (posthoc["case"] == "validation")]["persona P1-P2 p"].iloc[0]
    assert p12 < 0.05
    text = markdown_table(anova)
    assert text.count("\n") == len(anova) + 1 and "persona F" in text


def test_summary_and_outcome_figure(tmp_path: Path) -> None:
    results = planted_results(4)
    therapist = pd.DataFrame(
        [
            {
                "pair": str(p),
                "persona": s,
                "task": "t",
                "method": "therapist",
                "variation": "a",
                "repetition": 1,
                "epsilon": 0.7,
                "delta_peak": 0.7,
                "coverage": 100.0,
            }
            for p in range(1, 5)
            for s in ("P1", "P2", "P3")
        ]
    )
    summary = summary_table(results, therapist)
    assert len(summary) == 3 * (2 * 2 + 1)
    ref = summary[summary["method"] == "therapist"]
    assert set(ref["case"]) == {"reference"} and np.allclose(ref["coverage mean"], 100.0)
    cell = results[(results["persona"] == "P1") & (results["method"] == "lut") & (results["case"] == "validation")]
    got = summary[(summary["persona"] == "P1") & (summary["method"] == "lut") & (summary["case"] == "validation")]
    assert got["epsilon mean"].iloc[0] == pytest.approx(cell.groupby("pair")["epsilon"].mean().mean())
    path = plot_outcomes(results, therapist, tmp_path / "outcomes.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rhhi_evaluate_end_to_end(tmp_path: Path, capsys) -> None:
    sessions = tmp_path / "sessions"
    sessions.mkdir()
    write_session_file(cohort_session(1), sessions / "pair01_P1.mcap")
    out = tmp_path / "report"
    status = main(
        [
            "evaluate",
            str(sessions),
            "--out",
            str(out),
            "--learners",
            "lut,tpgmm",
            "--param",
            "tpgmm.n_components=1",
            "--param",
            "tpgmm.max_iter=5",
            "--no-progress",
            "--sensitivity",
            "--sensitivity-k",
            "2",
        ]
    )
    assert status == 0
    printed = capsys.readouterr().out
    assert "48 fits, 576 trial evaluations" in printed
    assert "Summary" in printed and "| persona | method | case |" in printed  # the table, not only a line
    assert "Sensitivity, TP-GMM − LUT" in printed
    fits = pd.read_csv(out / "fits.csv")
    assert list(fits.columns)[:13] == [
        "pair", "task", "persona", "method", "combination", "sampling", "params", "protocol",
        "k", "k_at_cap", "bracketed", "bic", "fit_seconds",
    ]  # fmt: skip
    assert len(fits) == 48 and set(fits["method"]) == {"lut", "tpgmm"}
    tp = fits[fits["method"] == "tpgmm"]
    assert set(tp["k"]) == {1} and not tp["k_at_cap"].any()
    assert all(json.loads(p)["n_components"] == 1 for p in tp["params"])
    assert fits[fits["method"] == "lut"]["k"].isna().all()
    assert json.loads(fits["protocol"].iloc[0])["conditioning"] == "trial"
    sens = pd.read_csv(out / "sensitivity.csv")
    assert set(sens["variant"]) >= {"K = 2 (fixed)", "LUT filter causal", "conditioning mean"}
    assert set(sens["measure"]) == {"epsilon", "delta_peak", "coverage"}
    results = pd.read_csv(out / "results.csv")
    assert list(results.columns) == COLUMNS and len(results) == 2 * 288
    for name in (
        "summary.csv",
        "anova.csv",
        "posthoc.csv",
        "therapist.csv",
        "report.md",
        "reconstruction.png",
        "outcomes.png",
    ):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "No ANOVA could be run" in report  # one participant: reported, not a crash
    assert "no raw device topics" in report
    assert "## Sensitivity of the verdict (TP-GMM − LUT)" in report and "## Parameters of every fit" in report
    assert "## Model selection (TP-GMM K)" in report
    # a second run resumes: nothing to fit, same results
    before = (out / "results.csv").read_bytes()
    assert (
        main(
            [
                "evaluate",
                str(sessions),
                "--out",
                str(out),
                "--learners",
                "lut,tpgmm",
                "--param",
                "tpgmm.n_components=1",
                "--param",
                "tpgmm.max_iter=5",
                "--no-progress",
            ]
        )
        == 0
    )
    assert (out / "results.csv").read_bytes() == before


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--learners", "nope"], "unknown learner"),
        (["--param", "lut.bogus=1"], "bogus"),
        (["--param", "tpgmm.n_components=2", "--learners", "lut"], "not evaluated"),
        (["--workers", "0"], "--workers"),
        (["--sensitivity-k", "bic,zero"], "--sensitivity-k"),
    ],
)
def test_rhhi_evaluate_bad_input_is_one_line_and_status_2(tmp_path: Path, capsys, args, says) -> None:
    sessions = tmp_path / "s"
    sessions.mkdir()
    (sessions / "x.mcap").write_bytes(b"")
    try:
        status = main(["evaluate", str(sessions), "--out", str(tmp_path / "r"), *args])
    except SystemExit as exc:  # --workers 0: refused by the parser itself
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1


def test_rhhi_evaluate_empty_directory(tmp_path: Path, capsys) -> None:
    assert main(["evaluate", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no .mcap session files" in capsys.readouterr().err
