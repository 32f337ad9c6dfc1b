"""Benchmark of `rhhi evaluate`: the full protocol on the synthetic 14-pair cohort with both learners.

Generates the cohort once (hw_sim.cohort.write_cohort) if COHORT_DIR has no session files, then runs
learners.evaluation.run_evaluate with --workers N into a fresh report directory (no resume, unless
--resume), and prints: dataset-building time, fit time, total, seconds per fit, and an in-process
baseline (the median time of one fit of each learner in this process, times the number of fits:
what a serial run would take). Prints the ANOVA table at the end.

    .venv/bin/python bench/evaluate.py [--cohort DIR] [--out DIR] [--pairs 14] [--workers 2]
        [--tpgmm-k 3] [--tpgmm-max-iter 30] [--tpgmm-tol 1e-3] [--defaults]

TP-GMM runs with a fixed K (n_components) unless --defaults is given: then with the plugin's defaults
(the paper's BIC on all samples, bracketing its minimum up to k_cap 30, EM tol 1e-4 / max_iter 300),
which costs the sum of the fits over every K searched; the bench says which in its output.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import time
from pathlib import Path

# bench/learners.py would shadow the `learners` package: drop this script's directory from the path
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cohort", default="/tmp/rhhi-bench-cohort", help="cohort directory (generated if empty)")
    ap.add_argument("--out", default="/tmp/rhhi-bench-report", help="report directory (emptied first)")
    ap.add_argument("--pairs", type=int, default=14, help="pairs of the cohort to evaluate (default 14)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tpgmm-k", type=int, default=3)
    ap.add_argument("--tpgmm-max-iter", type=int, default=30)
    ap.add_argument("--tpgmm-tol", type=float, default=1e-3)
    ap.add_argument("--defaults", action="store_true", help="TP-GMM with the plugin's defaults (K by BIC)")
    ap.add_argument("--resume", action="store_true", help="keep the report directory (resume a run)")
    args = ap.parse_args(argv)

    from learners.dataset import PairTaskDataset
    from learners.evaluation import fit_learner, run_evaluate
    from learners.report import markdown_table
    from learners.splits import generalisation_combinations, monte_carlo_samplings

    cohort = Path(args.cohort)
    if not list(cohort.glob("*.mcap")):
        from hw_sim.cohort import write_cohort
        from rhhi.wiring import CalibrationProcedures

        t = time.perf_counter()
        write_cohort(cohort, pairs=args.pairs, seed=0, jobs=args.workers, calibrator=CalibrationProcedures())
        print(f"cohort: {args.pairs} pairs written in {time.perf_counter() - t:.0f} s (not counted below)")
    out = Path(args.out)
    if out.exists() and not args.resume:
        shutil.rmtree(out)
    fixed = {"n_components": args.tpgmm_k, "max_iter": args.tpgmm_max_iter, "tol": args.tpgmm_tol}
    params: dict[str, dict[str, object]] = {"tpgmm": {} if args.defaults else fixed, "lut": {}}
    wanted = [str(i) for i in range(1, args.pairs + 1)]
    result = run_evaluate(
        cohort, out, ("tpgmm", "lut"), params, seed=0, workers=args.workers, pairs=wanted, progress=True
    )
    t = result["timings"]
    n_fits = result["n_fits"]

    # in-process baseline: one fit (and its 12 reconstructions) of each learner, median of 3
    ds: PairTaskDataset = result["datasets"][0]
    combo = generalisation_combinations(ds.levels())[0]
    sampling = monte_carlo_samplings(combo, ds.repetitions(), 4, 0)[0]
    from learners.evaluation import FitTask, run_fit

    per_fit = {}
    for name in ("tpgmm", "lut"):
        fit_learner(ds, name, params[name], combo, sampling)  # warm-up (registry, imports)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            run_fit(FitTask("bench", ds.key, "", name, params[name], combo, sampling), ds)
            times.append(time.perf_counter() - t0)
        per_fit[name] = statistics.median(times)
    serial = sum(per_fit[name] for name in per_fit) * n_fits / 2

    print()
    print(
        f"evaluate: {len(result['datasets'])} pair-tasks, {n_fits} fits, {len(result['results'])} trial "
        f"evaluations, --workers {args.workers}"
    )
    if args.defaults:
        print("  tpgmm with the plugin's defaults (K by BIC on all samples, bracketing, k_cap 30)")
    else:
        print(
            f"  tpgmm with fixed K = {args.tpgmm_k}, max_iter {args.tpgmm_max_iter}, tol {args.tpgmm_tol} "
            "(no BIC search)"
        )
    print(f"  datasets (read + process + DTW, cached): {t['datasets_s']:.0f} s")
    print(f"  fits: {t['fits_s']:.0f} s ({t['fits_s'] / max(n_fits, 1):.2f} s per fit wall)")
    print(f"  total (incl. statistics, figures): {t['total_s']:.0f} s = {t['total_s'] / 60:.1f} min")
    print(
        f"  in-process baseline, one fit + 12 reconstructions: tpgmm {per_fit['tpgmm']:.2f} s, "
        f"lut {per_fit['lut']:.2f} s -> serial fits ≈ {serial:.0f} s; parallel speed-up "
        f"{serial / max(t['fits_s'], 1e-9):.2f}x"
    )
    print()
    anova = result["anova"]
    cols = ["measure", "case"] + [c for c in anova.columns if c.split(" ")[-1] in ("F", "p", "sig")]
    print(markdown_table(anova[cols]) if len(anova) else "no ANOVA")
    print()
    summary = result["summary"]
    cols = ["persona", "method", "case", "n", "epsilon mean", "delta_peak mean", "coverage mean"]
    print(markdown_table(summary[cols]))
    print(f"\nreport: {result['paths']['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
