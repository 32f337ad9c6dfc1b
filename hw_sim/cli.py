"""`rhhi sim ...` subcommands: write the synthetic cohort, run the simulated lab hardware live."""

from __future__ import annotations

import argparse
import sys

from hw_sim.errors import SimError

USER_ERRORS: tuple[type[BaseException], ...] = (SimError,)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="simulated hardware and synthetic cohort",
        description="Simulated RFT80 / Xsens hardware and a synthetic therapist-patient cohort.",
    )
    actions = parser.add_subparsers(dest="sim_command", metavar="ACTION")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    cohort = actions.add_parser(
        "cohort",
        help="write a synthetic cohort as session files (MCAP)",
        description=(
            "Generate a synthetic therapist-patient cohort with a known ground-truth torque "
            "policy and write it as session files in the daemon's MCAP format: one file per "
            "pair and task (pairNN_P#_<task>.mcap), the same topics and events as a recorded "
            "session plus the ground-truth torques on /ground_truth/tau. Deterministic: the "
            "same --seed gives the same cohort."
        ),
    )
    cohort.add_argument("--pairs", type=int, default=14, help="number of therapist-patient pairs (default 14)")
    cohort.add_argument("--seed", type=int, default=0, help="cohort seed (default 0)")
    cohort.add_argument("--out", required=True, help="output directory (created if missing)")
    cohort.add_argument(
        "--tasks",
        nargs="+",
        default=["P1", "P2", "P3"],
        metavar="TASK",
        help="personas/tasks to generate: P1 (reach_cup), P2 (spoon_transport), P3 (jug_pour); default all",
    )
    cohort.add_argument("--jobs", type=int, default=None,
                        help="worker processes, one session file each at a time (default: CPU count, at most 4)")
    cohort.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    cohort.set_defaults(func=_run_cohort)


def _run_cohort(args: argparse.Namespace) -> int:
    import os
    from pathlib import Path

    from hw_sim.cohort import write_cohort
    from hw_sim.scenario import task_spec

    if args.pairs < 1:
        raise SimError(f"--pairs: expected a positive number of pairs, got {args.pairs}")
    jobs = min(4, os.cpu_count() or 1) if args.jobs is None else args.jobs
    if jobs < 1:
        raise SimError(f"--jobs: expected a positive number of workers, got {jobs}")
    tasks = [task_spec(t).persona for t in args.tasks]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise SimError(f"--out: {out}: expected a directory, got a file")
    paths = write_cohort(out, pairs=args.pairs, seed=args.seed, tasks=tasks, jobs=jobs,
                         progress=not args.no_progress)
    print(f"wrote {len(paths)} session files to {out}", file=sys.stderr)
    return 0
