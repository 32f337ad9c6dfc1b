"""`rhhi learners list|check`, `rhhi train`, `rhhi evaluate`: inspect plugins, fit a model, run the protocol."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from daq import cli_values
from learners.errors import DatasetError, LearnerError
from learners.params import parse_learner_names, parse_learner_params, parse_params, parse_variations

USER_ERRORS: tuple[type[BaseException], ...] = (LearnerError,)


# --------------------------------------------------------------------------- parsing helpers


def _quiet_registry() -> None:
    """Load the plugins with their warnings silenced; the commands report failures in one line each."""
    import warnings

    from learners import registry

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        registry.failed_plugins()


def _report_failed(stream: Any = None) -> None:
    from learners import registry

    for failed in registry.failed_plugins():
        print(
            f"rhhi: skipped learner plugin {failed.name!r} ({failed.source}): {failed.reason}",
            file=stream or sys.stderr,
        )


# --------------------------------------------------------------------------- rhhi learners


def cmd_learners_list(args: argparse.Namespace) -> int:
    from learners import registry

    _quiet_registry()
    infos = registry.learner_infos()
    rows = [(name, f"{i.plugin.package} {i.plugin.version}", i.summary) for name, i in sorted(infos.items())]
    if not rows:
        print("no learners installed")
    width = [max((len(r[c]) for r in rows), default=0) for c in range(2)]
    for name, package, summary in rows:
        print(f"{name:<{width[0]}}  {package:<{width[1]}}  {summary}".rstrip())
        if args.verbose:
            info = infos[name]
            print(
                f"{'':<{width[0]}}  plugin {info.plugin.name!r}, class {info.cls.__module__}."
                f"{info.cls.__qualname__}, version {info.cls.version}"
            )
            for pname, default in _parameter_defaults(info.cls):
                print(f"{'':<{width[0]}}  --param {pname}={default}")
    _report_failed()
    return 0


def _parameter_defaults(cls: type) -> list[tuple[str, str]]:
    import inspect

    out = []
    for p in inspect.signature(cls).parameters.values():
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            default = "(required)" if p.default is p.empty else json.dumps(p.default, default=str)
            out.append((p.name, default))
    return out


def cmd_learners_check(args: argparse.Namespace) -> int:
    from learners import registry
    from learners.testing import CHECKS

    _quiet_registry()
    params = parse_params(args.param)
    registry.create_learner(args.name, **params)  # unknown name or parameter: one line, status 2
    failures = 0
    for check in CHECKS:
        try:
            check(lambda: registry.create_learner(args.name, **params))
        except AssertionError as exc:
            failures += 1
            print(f"FAIL {check.__name__}: {' '.join(str(exc).split())}")
        except (Exception, SystemExit) as exc:  # the plugin broke the check itself: a failure, the run goes on
            failures += 1
            print(f"FAIL {check.__name__}: raised {type(exc).__name__}: {' '.join(str(exc).split())}")
        else:
            print(f"ok   {check.__name__}")
    print(f"{args.name}: {len(CHECKS) - failures}/{len(CHECKS)} conformance checks passed")
    return 1 if failures else 0


# --------------------------------------------------------------------------- rhhi train


def demonstrations_from_sessions(
    paths: Sequence[str | Path],
    variations: Sequence[str],
    pair: str | None = None,
    task: str | None = None,
    seed: int = 0,
) -> tuple[list[Any], dict[str, Any]]:
    """Demonstrations (learners.base.Demonstration) of `variations` from session files, and provenance.

    The one road (learners.dataset.dataset_from_file, as `rhhi evaluate` builds them): raw device
    streams + the attached calibration -> bias, cuff gravity, torque mapping, the paper's
    zero-phase filters, DTW alignment within each variation (reference drawn under `seed`), time in
    [0, 1]; the recorded /interaction only for sessions without raw streams or calibration (the
    provenance's "notes" say so). Raises DatasetError (or daq's RecordingError for unreadable files).
    """
    from learners.dataset import dataset_from_file

    wanted = list(variations)
    demos: list[Any] = []
    used: list[dict[str, Any]] = []
    pairs: set[str] = set()
    tasks: set[str] = set()
    seen_variations: set[str] = set()
    notes: list[str] = []
    processing: set[str] = set()
    for path in paths:
        # every usable trial counts for training (the protocol's 4 repetitions and factor levels are evaluate's)
        ds = dataset_from_file(path, seed, min_repetitions=1, require_levels=False)
        if (pair is not None and ds.pair != pair) or (task is not None and task not in (ds.task, ds.persona)):
            continue
        seen_variations |= set(ds.variations) | set(ds.excluded)
        notes += [f"{Path(path).name}: {n}" for n in ds.notes]
        for label in wanted:
            if label in ds.excluded:
                raise DatasetError(f"{path}: variation {label!r}: excluded ({ds.excluded[label]})")
            var = ds.variations.get(label)
            if var is None:
                continue
            for demo in var.demos:
                demos.append(demo)
                used.append(
                    {
                        "session": str(path),
                        "trial": demo.meta.get("trial"),
                        "variation": label,
                        "repetition": demo.repetition,
                    }
                )
            pairs.add(ds.pair)
            tasks.add(ds.task)
            processing.add(ds.chain)
    if not demos:
        filters = "".join(f" {k} {v!r}" for k, v in (("pair", pair), ("task", task)) if v is not None)
        present = ", ".join(sorted(seen_variations)) or "none"
        raise DatasetError(
            f"--variations {','.join(wanted)}: no trials of these variations{filters} in "
            f"{len(paths)} session file(s) (variations present: {present})"
        )
    missing = [v for v in wanted if v not in {d.variation for d in demos}]
    if missing:
        raise DatasetError(f"--variations: no trials of {', '.join(missing)} in the given sessions")
    for what, values, flag in (("pairs", pairs, "--pair"), ("tasks", tasks, "--task")):
        if len(values) > 1:
            raise DatasetError(
                f"--sessions: the trials come from several {what} ({', '.join(sorted(values))}); "
                f"a model is of one therapist-patient-task: choose one with {flag}"
            )
    provenance = {
        "sessions": [str(p) for p in paths],
        "pair": next(iter(pairs)),
        "task": next(iter(tasks)),
        "variations": wanted,
        "trials": used,
        "seed": seed,
        "source": ",".join(sorted(processing)),
        "processing": "learners.dataset.dataset_from_file (as rhhi evaluate): "
        + ("raw device streams with the attached calibration" if processing == {"raw"} else "see notes"),
        "notes": notes,
    }
    return demos, provenance


def _progress_total(learner: Any) -> int | None:
    """How many progress calls a fit will make, when the learner says or its BIC range tells."""
    total = getattr(learner, "progress_total", None)
    if callable(total):
        total = total()
    if isinstance(total, int):
        return total
    params = learner.get_params()
    k_range = params.get("k_range")
    if params.get("n_components", None) is None and isinstance(k_range, list | tuple) and len(k_range) == 2:
        return int(k_range[1]) - int(k_range[0]) + 1
    return None


def fit_with_progress(learner: Any, demos: Sequence[Any], show: bool = True) -> Any:
    """learner.fit(demos) with a tqdm bar over its progress reports.

    A learner reports progress by either convention (neither is in the
    contract yet): an attribute ``progress`` that `fit` calls as
    ``progress(k, score)`` after each step of its search (plugins/tpgmm.py), or
    a keyword argument ``fit(demos, progress=callable)``. A learner with
    neither gets a one-step bar.
    """
    import inspect

    from tqdm import tqdm

    takes_keyword = "progress" in inspect.signature(learner.fit).parameters
    has_attribute = hasattr(learner, "progress") and not takes_keyword
    reports = takes_keyword or has_attribute
    total = _progress_total(learner) if reports else 1
    unit = "K" if reports and "k_range" in learner.get_params() else "step"
    with tqdm(
        total=total, desc=f"fitting {learner.name}", unit=unit, disable=not show, file=sys.stderr, dynamic_ncols=True
    ) as bar:

        def progress(step: Any, score: Any = None, *_: Any) -> None:
            postfix = {unit: step}
            if isinstance(score, int | float):
                postfix["score" if unit != "K" else "BIC"] = f"{score:.6g}"
            bar.set_postfix(postfix, refresh=False)  # shown by the update that follows
            bar.update(1)

        if takes_keyword:
            learner.fit(demos, progress=progress)
        elif has_attribute:
            learner.progress = progress
            try:
                learner.fit(demos)
            finally:
                learner.progress = None
        else:
            learner.fit(demos)
            bar.update(1)
    return learner


def cmd_train(args: argparse.Namespace) -> int:
    import datetime
    import importlib.metadata

    from daq.output import check_output
    from learners import registry
    from learners.base import model_path

    _quiet_registry()
    out_path = check_output(model_path(args.out), force=args.force)  # before the fit, not after it
    params = parse_params(args.param)
    learner = registry.create_learner(args.learner, **params)  # fail fast on names and parameters
    variations = parse_variations(args.variations)
    demos, provenance = demonstrations_from_sessions(args.sessions, variations, args.pair, args.task, args.seed)
    print(
        f"{len(demos)} demonstrations of {', '.join(variations)} from {len(args.sessions)} "
        f"session file(s) (pair {provenance['pair']!r}, task {provenance['task']!r}, "
        f"source {provenance['source']})",
        file=sys.stderr,
    )
    for note in provenance["notes"]:
        print(f"note: {note}", file=sys.stderr)
    fit_with_progress(learner, demos, show=not args.no_progress)
    try:
        rhhi_version = importlib.metadata.version("rhhi")
    except importlib.metadata.PackageNotFoundError:
        rhhi_version = "?"
    learner.provenance = {
        **provenance,
        "trained_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "rhhi_version": rhhi_version,
    }
    # the daemon conditions a loaded model on a training variation's task frames at trial.start
    from learners.task_frames import store_task_frames

    store_task_frames(learner, demos)
    selection = describe_selection(learner)
    if selection:
        learner.provenance["model_selection"] = dict(getattr(learner, "search_info", {}))
    out = learner.save(out_path, force=args.force)
    print(f"wrote {out} ({learner.name}, {len(demos)} demonstrations)")
    if selection:
        print(selection)
    return 0


def describe_selection(learner: Any) -> str:
    """One line on a learner's model selection (K by BIC), with a warning when K is at the cap; '' if none."""
    info = getattr(learner, "search_info", None)
    if not isinstance(info, dict) or "k" not in info:
        return ""
    curve = info.get("bic_curve") or {}
    if not curve:
        return f"K = {info['k']} (fixed)"
    ks = sorted(int(k) for k in curve)
    line = f"K = {info['k']} chosen by BIC over K = {ks[0]}..{ks[-1]}"
    if info.get("k_at_cap"):
        line += f" — WARNING: K is at the search's cap ({info.get('k_cap')}); the BIC minimum was not found"
    elif not info.get("bracketed", True):
        line += " — WARNING: the BIC minimum is not bracketed (it may lie beyond the last K tried)"
    return line


# --------------------------------------------------------------------------- rhhi evaluate


def cmd_evaluate(args: argparse.Namespace) -> int:
    from learners.evaluation import run_evaluate
    from learners.sensitivity import parse_k_choices

    _quiet_registry()
    learners = parse_learner_names(args.learners)
    params = parse_learner_params(args.param, learners)
    pairs = [p.strip() for p in args.pairs.split(",") if p.strip()] if args.pairs else None
    if args.workers < 1:
        raise LearnerError(f"--workers {args.workers}: expected a positive number of workers")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise LearnerError(f"--out: {args.out}: expected a directory for the report, got a file")
    if not Path(args.sessions).is_dir():
        raise DatasetError(f"{args.sessions}: expected a directory of session files")
    out = run_evaluate(
        args.sessions,
        args.out,
        learners,
        params,
        seed=args.seed,
        workers=args.workers,
        dask_address=args.dask,
        pairs=pairs,
        progress=not args.no_progress,
        protocol={"conditioning": args.conditioning},
        sensitivity=args.sensitivity,
        sensitivity_k=parse_k_choices(args.sensitivity_k),
    )
    print_evaluation_summary(out)
    return 0


def print_evaluation_summary(out: dict[str, Any], stream: Any = None) -> None:
    """The end of `rhhi evaluate`: the summary table (participant means), model selection, sensitivity, timing."""
    from learners.fitlog import selection_summary
    from learners.report import markdown_table

    stream = stream or sys.stdout
    summary = out["summary"]
    cols = [c for c in summary.columns if not c.endswith(" median")]
    print("Summary (mean and SD over participants of the participant means):", file=stream)
    print(markdown_table(summary[cols]), file=stream)
    sel = selection_summary(out.get("fits") or {})
    if len(sel):
        print("\nTP-GMM K per persona:", file=stream)
        print(markdown_table(sel, 2), file=stream)
        flagged = int(sel["at cap"].sum())
        if flagged:
            print(f"WARNING: {flagged} fit(s) chose K at the search's cap (fits.csv, k_at_cap)", file=stream)
    sens = out.get("sensitivity")
    if sens is not None and len(sens["table"]):
        show = sens["table"][["variant", "case", "measure", "diff", "ci_lo", "ci_hi", "verdict"]]
        print("\nSensitivity, TP-GMM − LUT [95 % CI over participants]:", file=stream)
        print(markdown_table(show), file=stream)
    t = out["timings"]
    print(
        f"\n{out['n_fits']} fits, {len(out['results'])} trial evaluations in {t['total_s']:.1f} s "
        f"(datasets {t['datasets_s']:.1f} s, fits {t['fits_s']:.1f} s); report: {out['paths']['report']}",
        file=stream,
    )


# --------------------------------------------------------------------------- registration


def _add_param_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        default=[],
        help="a learner constructor parameter; VALUE is a JSON literal when it parses as one "
        '(3, 1e-6, null, [1,12], "text"), else a string; repeat for several',
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    learners = subparsers.add_parser(
        "learners",
        help="list and check the installed learner plugins",
        description="Learner plugins: the built-ins (tpgmm, lut) and every package declaring an entry "
        "point in group 'rhhi.learners' (filtered by RHHI_LOAD_PLUGINS=name,name,...).",
    )
    sub = learners.add_subparsers(dest="learners_command", metavar="SUBCOMMAND")
    listing = sub.add_parser(
        "list",
        help="each learner: name, providing package and version, summary",
        description="List the available learners; skipped plugins are reported on stderr, one line each.",
    )
    listing.add_argument(
        "-v", "--verbose", action="store_true", help="also show the plugin, class, version and constructor parameters"
    )
    listing.set_defaults(func=cmd_learners_list)
    check = sub.add_parser(
        "check",
        help="run the conformance suite (learners.testing) on a learner",
        description="Run every conformance check of learners.testing on learner NAME "
        "with synthetic demonstrations; exit 1 if any fails.",
    )
    check.add_argument("name", metavar="NAME", help="the learner's registry name")
    _add_param_flag(check)
    check.set_defaults(func=cmd_learners_check)
    learners.set_defaults(func=lambda _args: (learners.print_help(), 2)[1])

    train = subparsers.add_parser(
        "train",
        help="fit a learner on session files and write a model file",
        description="Fit learner NAME on the trials of the given variations in the session files "
        "(one therapist-patient-task) and write the model (.npz + JSON metadata, "
        "loadable by the daemon and by learners.registry.load_model).",
    )
    train.add_argument("--learner", required=True, metavar="NAME", help="registry name, see `rhhi learners list`")
    train.add_argument("--sessions", required=True, nargs="+", metavar="FILE", help="session .mcap files")
    train.add_argument(
        "--variations",
        required=True,
        metavar="V1,V2,...",
        help="the variations to train on (labels as recorded in trial.start events, e.g. close/none); "
        "their demonstrations are built exactly as rhhi evaluate builds them",
    )
    train.add_argument(
        "--out",
        required=True,
        metavar="MODEL",
        help="the model file to write (.npz; written whole or not at all, an existing one needs --force)",
    )
    train.add_argument("--force", action="store_true", help="overwrite MODEL if it exists")
    _add_param_flag(train)
    train.add_argument("--pair", default=None, help="use only sessions of this therapist-patient pair")
    train.add_argument("--task", default=None, help="use only sessions of this task (name or persona, e.g. P1)")
    train.add_argument(
        "--seed", type=int, default=0, help="seed of the DTW references, as rhhi evaluate's --seed (default 0)"
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    train.set_defaults(func=cmd_train)

    ev = subparsers.add_parser(
        "evaluate",
        help="run the study's evaluation protocol on session files and write a report",
        description="From every session file (.mcap) under SESSIONS_DIR: aligned datasets per pair and task, "
        "then for each learner 6 generalisation combinations x 4 Monte Carlo samplings per "
        "pair-task (fits), each scored on its held-out and unseen trials (epsilon, delta_peak, "
        "coverage), the RM-ANOVA and post-hoc tests, tables, figures and report.md in REPORT_DIR. "
        "Resumes from REPORT_DIR/partial.jsonl after an interruption. See docs/evaluation.md.",
    )
    ev.add_argument("sessions", metavar="SESSIONS_DIR", help="directory of session files (searched recursively)")
    ev.add_argument("--out", required=True, metavar="REPORT_DIR", help="where the report is written")
    ev.add_argument(
        "--learners",
        default="tpgmm,lut",
        metavar="NAME,NAME",
        help="learners to evaluate, registry names (default tpgmm,lut)",
    )
    ev.add_argument(
        "--param",
        action="append",
        metavar="LEARNER.KEY=VALUE",
        default=[],
        help="a learner constructor parameter, e.g. tpgmm.n_components=3 (VALUE as for `rhhi train`); "
        "repeat for several",
    )
    ev.add_argument(
        "--workers",
        type=cli_values.integer(1, 1024, "a number of workers"),
        default=1,
        metavar="N",
        help="parallel fits with joblib (default 1)",
    )
    ev.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run the fits on this dask.distributed scheduler (e.g. tcp://10.0.0.5:8786) instead",
    )
    ev.add_argument(
        "--seed", type=cli_values.seed, default=0, help="seed of the DTW references and samplings (default 0)"
    )
    ev.add_argument("--pairs", default=None, metavar="P,P", help="only these pairs (as in the session metadata)")
    ev.add_argument(
        "--conditioning",
        choices=("trial", "mean"),
        default="trial",
        help="task frames a trial's reconstruction is conditioned on: the trial's own kinematics at its task "
        "points (default, the paper's b_new) or the mean over the variation's repetitions",
    )
    ev.add_argument(
        "--sensitivity",
        action="store_true",
        help="also rerun the TP-GMM vs LUT comparison with K fixed at 3 and 6 (or by BIC), the other LUT "
        "filter (causal / zero-phase) and the other conditioning; report.md gets the differences with "
        "95%% CIs (sensitivity.csv)",
    )
    ev.add_argument(
        "--sensitivity-k",
        default="bic,3,6",
        metavar="CHOICES",
        help="the K choices of --sensitivity: 'bic' and fixed K, comma-separated (default bic,3,6); "
        "the main run's own choice is not repeated",
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    ev.set_defaults(func=cmd_evaluate)


__all__ = [
    "USER_ERRORS",
    "cmd_evaluate",
    "demonstrations_from_sessions",
    "describe_selection",
    "fit_with_progress",
    "register",
]
