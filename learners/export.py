"""`rhhi dataset`: the processed, aligned demonstrations of session files, exported for researchers (.npz, .csv).

Each session becomes the demonstrations `learners.dataset.dataset_from_file` builds — the one road
`rhhi train`, `rhhi evaluate`, `rhhi demo` and the benchmarks take — written as one ``.npz`` per
session (layout in docs/evaluation.md, "Exported datasets") and, with ``--csv``, one ``.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from daq import cli_values
from daq.output import atomic_output, check_output
from learners.dataset import PairTaskDataset, dataset_from_file
from learners.errors import DatasetError, LearnerError

USER_ERRORS: tuple[type[BaseException], ...] = (LearnerError,)
EXPORT_FORMAT = "rhhi-demonstrations"
EXPORT_FORMAT_VERSION = 1


def trials_of(ds: PairTaskDataset) -> list[dict[str, Any]]:
    """Every aligned trial of a dataset, variation by variation, as plain values (arrays (J, 10))."""
    out = []
    for label in sorted(ds.variations):
        var = ds.variations[label]
        for k, demo in enumerate(var.demos):
            out.append(
                {
                    "variation": label,
                    "levels": list(var.levels),
                    "repetition": demo.repetition,
                    "t": demo.t,
                    "q": demo.q,
                    "qdot": demo.qdot,
                    "tau": demo.tau,
                    "task_points": np.asarray(demo.task_points, dtype=np.int64),
                    "tau_true": None if var.tau_true is None else var.tau_true[k],
                }
            )
    return out


MCAP_MAGIC = b"\x89MCAP0\r\n"  # the first 8 bytes of every MCAP file (the MCAP specification)


def export_npz(ds: PairTaskDataset, path: str | Path, force: bool = True) -> Path:
    """One session's demonstrations as .npz: per trial k ``trialKK_{t,q,qdot,tau,task_points[,tau_true]}``
    and ``trialKK_variation`` / ``trialKK_repetition``; ``pair``, ``persona``, ``task``, ``source``
    as strings; ``meta`` the JSON of everything else. Readable with ``allow_pickle=False``."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "pair": np.array(ds.pair),
        "persona": np.array(ds.persona),
        "task": np.array(ds.task),
        "source": np.array(ds.chain),
    }
    listing = []
    for k, tr in enumerate(trials_of(ds)):
        p = f"trial{k:02d}"
        for name in ("t", "q", "qdot", "tau", "task_points"):
            arrays[f"{p}_{name}"] = np.asarray(tr[name])
        if tr["tau_true"] is not None:
            arrays[f"{p}_tau_true"] = np.asarray(tr["tau_true"])
        arrays[f"{p}_variation"] = np.array(tr["variation"])
        arrays[f"{p}_repetition"] = np.array(tr["repetition"], dtype=np.int64)
        listing.append(
            {"prefix": p, "variation": tr["variation"], "levels": tr["levels"], "repetition": tr["repetition"]}
        )
    meta = {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_FORMAT_VERSION,
        "pair": ds.pair,
        "persona": ds.persona,
        "task": ds.task,
        "session": ds.source,
        "source": ds.chain,
        "processing": ds.processing,
        "factors": list(ds.factors),
        "ground_truth": ds.has_ground_truth,
        "trials": listing,
        "excluded": ds.excluded,
        "notes": ds.notes,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, force=force) as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return path


def export_csv(ds: PairTaskDataset, path: str | Path, force: bool = True) -> Path:
    """One row per aligned sample: pair, persona, task, source, variation, repetition, sample, t,
    task_point (its index at a task point, else empty), q0..q9, qdot0..qdot9, tau0..tau9[, tau_true0..9]."""
    path = Path(path)
    truth = ds.has_ground_truth
    header = ["pair", "persona", "task", "source", "variation", "repetition", "sample", "t", "task_point"]
    for name in ("q", "qdot", "tau") + (("tau_true",) if truth else ()):
        header += [f"{name}{j}" for j in range(10)]
    with atomic_output(path, force=force, text=True) as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for tr in trials_of(ds):
            tps = {int(s): i for i, s in enumerate(tr["task_points"].tolist())}
            blocks = [tr["q"], tr["qdot"], tr["tau"]] + ([tr["tau_true"]] if truth else [])
            values = np.concatenate(blocks, axis=1)
            for j in range(values.shape[0]):
                head = [ds.pair, ds.persona, ds.task, ds.chain, tr["variation"], tr["repetition"], j]
                writer.writerow([*head, f"{tr['t'][j]:.6g}", tps.get(j, ""), *(f"{x:.6g}" for x in values[j])])
    return path


def export_sessions(
    sessions: Sequence[str | Path],
    out: str | Path,
    seed: int = 0,
    with_csv: bool = False,
    progress: bool = True,
    force: bool = False,
) -> list[Path]:
    """Export every session file to `out` (<session stem>.npz [+ .csv]). Returns the paths written.

    Every input and output is checked before the first session is processed: a missing session, a
    directory given as one, or an output that exists (without force) is refused in one line."""
    from tqdm import tqdm

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out: {out}: expected a directory, got a file")
    paths = [Path(s) for s in sessions]
    for session in paths:
        if session.is_dir():
            raise DatasetError(f"{session}: is a directory; expected a session file (.mcap)")
        if not session.is_file():
            raise DatasetError(f"{session}: no such session file")
        try:
            with open(session, "rb") as fh:
                magic = fh.read(len(MCAP_MAGIC))
        except OSError as exc:
            raise DatasetError(f"{session}: cannot read the session file: {exc.strerror or exc}") from None
        if magic != MCAP_MAGIC:
            raise DatasetError(f"{session}: not an MCAP file (it does not start with MCAP's magic bytes)")
        if out.is_dir():
            for suffix in (".npz", ".csv") if with_csv else (".npz",):
                check_output(out / f"{session.stem}{suffix}", force=force)
    written: list[Path] = []
    for session in tqdm(paths, desc="dataset", unit="session", disable=not progress, file=sys.stderr):
        ds = dataset_from_file(session, seed)
        written.append(export_npz(ds, out / f"{session.stem}.npz", force=force))
        if with_csv:
            written.append(export_csv(ds, out / f"{session.stem}.csv", force=force))
        for note in ds.notes:
            print(f"{session.name}: {note}", file=sys.stderr)
    return written


def cmd_dataset(args: argparse.Namespace) -> int:
    paths = export_sessions(
        args.sessions, args.out, seed=args.seed, with_csv=args.csv, progress=not args.no_progress, force=args.force
    )
    print(f"wrote {len(paths)} file(s) to {args.out}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "dataset",
        help="export the processed, aligned demonstrations of session files (.npz, optionally .csv)",
        description="For each session file: the demonstrations rhhi train and rhhi evaluate use (raw device "
        "streams + the attached calibration -> bias, cuff gravity, torque mapping, the paper's zero-phase "
        "filters, DTW alignment; the recorded /interaction only when a session has no raw streams or no "
        "calibration, and then 'source' says so), written as OUT/<session>.npz (and .csv with --csv). "
        "Simulated sessions also carry tau_true, the ground truth through the same filter and warping path. "
        "Layout: docs/evaluation.md.",
    )
    parser.add_argument("sessions", nargs="+", metavar="SESSION", help="session .mcap files")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    parser.add_argument("--csv", action="store_true", help="also write one .csv per session")
    parser.add_argument(
        "--seed", type=cli_values.seed, default=0, help="seed of the DTW references, as rhhi evaluate's (default 0)"
    )
    parser.add_argument("--force", action="store_true", help="overwrite .npz/.csv files already in --out")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.set_defaults(func=cmd_dataset)
