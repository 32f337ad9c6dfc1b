"""Benchmark of TP-GMM's BIC search: does the subsampled search (search_step) choose the full data's K?

For the first N fits of the protocol (combination, sampling) of each given session file, fits TP-GMM
with the default bracketing search (k_range 1..12, patience 3, cap 30, warm starts) once per
search step, and prints per fit: the K each step chose, whether it is at the cap, the seconds; then
the agreement of each step with step 1 (the full data, the paper's BIC).

    .venv/bin/python bench/bic_search.py SESSION.mcap [SESSION.mcap ...] [--fits 1] [--steps 8,4,1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# bench/learners.py would shadow the `learners` package: drop this script's directory from the path
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="+", help="session files (one pair-task each)")
    ap.add_argument("--fits", type=int, default=1, help="fits per session (combination 0.., sampling 0..)")
    ap.add_argument("--steps", default="8,4,1", help="search steps to compare (1 = all samples)")
    args = ap.parse_args(argv)

    from threadpoolctl import threadpool_limits

    from learners.dataset import dataset_from_file
    from learners.splits import generalisation_combinations, monte_carlo_samplings
    from plugins.tpgmm import TpGmm

    steps = [int(s) for s in args.steps.split(",")]
    chosen: dict[int, list[int]] = {s: [] for s in steps}
    for path in args.sessions:
        ds = dataset_from_file(path, seed=0)
        done = 0
        for combo in generalisation_combinations(ds.levels()):
            for sampling in monte_carlo_samplings(combo, ds.repetitions(), 4, 0):
                if done >= args.fits:
                    break
                done += 1
                demos = [
                    d
                    for label in combo.train
                    for d in ds.variations[label].demos
                    if d.repetition != sampling.held_out[label]
                ]
                n = sum(d.n_samples for d in demos)
                for step in steps:
                    t0 = time.perf_counter()
                    with threadpool_limits(1):
                        info = TpGmm(search_step=step).fit(demos).search_info
                    dt = time.perf_counter() - t0
                    chosen[step].append(int(info["k"]))
                    print(
                        f"{ds.key} c{combo.index} s{sampling.index} ({n} samples) step {step}: K = {info['k']}"
                        f"{' (at the cap)' if info['k_at_cap'] else ''}"
                        f"{'' if info['bracketed'] else ' (not bracketed)'}, "
                        f"{len(info['bic_curve'])} K tried, {dt:.1f} s",
                        flush=True,
                    )
    if 1 in chosen and chosen[1]:
        for step in steps:
            if step == 1:
                continue
            same = sum(a == b for a, b in zip(chosen[step], chosen[1], strict=True))
            print(f"step {step}: same K as the full data in {same}/{len(chosen[1])} fits")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
