"""Benchmark of one default TP-GMM fit (the paper's BIC on all samples, bracketing), this tree against another.

For the first fit of the evaluation protocol (combination 0, sampling 0) of each session file, runs the
plugin's default search (k_range 1..12, k_patience 3, k_cap 30, warm starts, EM tol 1e-4 / max_iter 300,
init "time") with this tree's learners.gmm and, with --baseline, with the learners.gmm of another tree
(e.g. `git archive <commit> learners | tar -x -C /tmp/base`), alternating in one process on the same
arrays. Prints per run the wall and thread-CPU seconds, the chosen K, the EM iterations summed over K,
and for the baseline the ratio and the largest BIC difference between the trees.

    .venv/bin/python bench/em_fit.py SESSION.mcap [...] [--baseline /tmp/base] [--repeats 2] [--no-numba]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
# bench/learners.py would shadow the `learners` package: drop this script's directory from the path
_HERE = Path(__file__).resolve().parent
_ROOT = _HERE.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_ROOT))


def _gmm_of(root: Path) -> tuple[Any, Any, Any]:
    """(selection, data, em) modules of learners.gmm from the tree at root, imported afresh."""
    for name in [m for m in sys.modules if m == "learners" or m.startswith("learners.")]:
        del sys.modules[name]
    sys.path.insert(0, str(root))
    try:
        import learners.gmm.data as data
        import learners.gmm.em as em
        import learners.gmm.selection as selection
    finally:
        sys.path.remove(str(root))
    return selection, data, em


def _fit(mods: tuple[Any, Any, Any], arrays: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    selection, data, _ = mods
    d = data.ShiftedData(arrays["data"], arrays["offsets"], arrays["lengths"], time=arrays["time"])
    iters = []
    orig = selection.run_em

    def counted(*a: Any, **k: Any) -> Any:
        res = orig(*a, **k)
        iters.append(int(res.info["n_iter"]))
        return res

    selection.run_em = counted
    try:
        t0, c0 = time.perf_counter(), time.thread_time()
        model, bics = selection.select_tpgmm(d, **params)
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    finally:
        selection.run_em = orig
    info = model.fit_info
    return {"wall": wall, "cpu": cpu, "k": model.n_components, "cap": info["k_at_cap"], "bics": bics, "iters": iters}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="+", help="session files (one pair-task each)")
    ap.add_argument("--baseline", type=Path, help="another tree (holding learners/) to compare in this process")
    ap.add_argument("--repeats", type=int, default=1, help="runs per tree, alternating (default 1)")
    ap.add_argument("--no-numba", action="store_true", help="this tree's numpy path (no compiled EM kernels)")
    args = ap.parse_args(argv)
    if args.baseline is not None and not (args.baseline / "learners" / "gmm").is_dir():
        print(f"em_fit: --baseline: no learners/gmm in {args.baseline}", file=sys.stderr)
        return 2

    import numpy as np

    from learners.dataset import dataset_from_file
    from learners.splits import generalisation_combinations, monte_carlo_samplings
    from plugins.tpgmm import TpGmm, demonstrations_as_frames

    defaults = TpGmm().params
    kr = defaults["k_range"]
    params = {
        "k_range": range(kr[0], kr[1] + 1),
        "tol": defaults["tol"],
        "max_iter": defaults["max_iter"],
        "reg_covar": defaults["reg_covar"],
        "init": defaults["init"],
        "random_state": defaults["random_state"],
        "warm_start": defaults["warm_start"],
        "search_step": defaults["search_step"],
        "refit_max_iter": defaults["refit_max_iter"],
        "patience": defaults["k_patience"],
        "k_cap": defaults["k_cap"],
    }
    print(f"defaults: {params}")
    trees = [("this tree", _ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    for path in args.sessions:
        ds = dataset_from_file(path, seed=0)
        combo = next(iter(generalisation_combinations(ds.levels())))
        sampling = next(iter(monte_carlo_samplings(combo, ds.repetitions(), 4, 0)))
        demos = [
            d for label in combo.train for d in ds.variations[label].demos if d.repetition != sampling.held_out[label]
        ]
        sd = demonstrations_as_frames(demos)
        arrays = {"data": sd.data, "offsets": sd.offsets, "lengths": sd.lengths, "time": np.asarray(sd.time)}
        print(f"{ds.key}: {sd.data.shape[0]} samples x {sd.data.shape[1]}, P = {sd.offsets.shape[1]}", flush=True)
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in trees}
        for _ in range(args.repeats):
            for name, root in trees:
                mods = _gmm_of(root)
                if name == "this tree":
                    mods[2].use_kernels = mods[2].use_kernels and not args.no_numba
                    if mods[2].use_kernels:  # compile (or load from the cache) outside the timing
                        mods[2].em_kernels.load()
                r = _fit(mods, arrays, params)
                runs[name].append(r)
                print(
                    f"  {name:9s}: {r['wall']:7.1f} s wall, {r['cpu']:7.1f} s CPU, K = {r['k']}"
                    f"{' (at the cap)' if r['cap'] else ''}, {len(r['bics'])} K tried, "
                    f"{sum(r['iters'])} EM iterations",
                    flush=True,
                )
        if args.baseline is not None:
            a, b = runs["this tree"], runs["baseline"]
            wall = statistics.median(x["wall"] for x in b) / statistics.median(x["wall"] for x in a)
            cpu = statistics.median(x["cpu"] for x in b) / statistics.median(x["cpu"] for x in a)
            ks = set(a[0]["bics"]) & set(b[0]["bics"])
            diff = max(abs(a[0]["bics"][k] - b[0]["bics"][k]) / abs(b[0]["bics"][k]) for k in ks)
            same = a[0]["k"] == b[0]["k"] and a[0]["iters"] == b[0]["iters"]
            print(
                f"  speed-up (median): {wall:.2f}x wall, {cpu:.2f}x CPU; same K and iterations per K: {same}; "
                f"largest relative BIC difference {diff:.1e}"
            )
    print(f"load average at the end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
