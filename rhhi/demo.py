"""`rhhi demo`: the whole study in one command, on simulated hardware — record, learn, evaluate, predict on-line.

Stages (each prints its progress):

1. **record** one pair's session of one task (6 variations × 4 repetitions) with
   the daemon (daq.daemon.Daemon) on the simulated lab (hw_sim.lab.SimulatedLab,
   accelerated); if the daemon's file has no usable trials, the cohort writer
   (hw_sim.cohort, the same scripted session written directly) stands in, and
   the demo says so (with --quick the daemon records only the first
   variation's four trials, checked, and the cohort writer gives the session);
2. **dataset**: learners.dataset — zero-phase processing, segmentation, DTW
   alignment, [0, 1] time (subsampled for the demo's fitting speed);
3. **train** TP-GMM (K by BIC; fixed K with --quick) and LUT on four
   variations, with their task frames stored in the model files;
4. **evaluate** on the two unseen variations (generalisation) and on held-out
   trials (validation: Monte Carlo samplings holding one trial out of each
   training variation) with the study's outcome measures (learners.metrics:
   ε, Δτ_peak, coverage C); print the table; write the figures;
5. **replay** the first trial of an unseen variation through the daemon on the
   simulated lab with the trained TP-GMM loaded over the control socket
   (model.load with the new variation's task frames), catch the UDP datagrams
   the robot controller would get, and report the on-line prediction error
   (vs the batch prediction on the same ticks, vs the ground truth) and the
   tick → datagram latency.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from daq import cli_values
from daq.errors import DaqError
from learners.errors import LearnerError
from rhhi.demo_replay import stage_replay
from rhhi.demo_settings import PLOT_DOFS, DemoResult, DemoSettings, say
from rhhi.simulated_daemon import (
    PAIR,
    SEED,
    SIM_SENSOR_RATE_HZ,
    SIM_SPEED,
    SIM_SPEED_OWN_PROCESS,
    TASK,
    first_variation_end_s,
    run_simulated_daemon,
)

USER_ERRORS: tuple[type[BaseException], ...] = (DaqError, LearnerError)

# --------------------------------------------------------------------------- recording


def usable_session(path: Path, n_trials: int = 24) -> str | None:
    """None when the session has `n_trials` trials with task points and samples; else why not."""
    from daq.recording import read_session

    session = read_session(path, raw=False)
    good = [t for t in session.trials if t.t_ns.size >= 10 and t.task_points.size >= 2]
    if len(good) < n_trials:
        return (
            f"{len(good)} of {len(session.trials)} recorded trials have samples and task-point marks "
            f"({session.message_counts.get('/interaction', 0)} /interaction ticks)"
        )
    return None


def stage_record(result: DemoResult, settings: DemoSettings, progress: bool) -> None:
    out = result.out / "session"
    out.mkdir(parents=True, exist_ok=True)
    if settings.quick:
        say(
            f"[1/5] recording pair {PAIR}, task {TASK} through the daemon on the simulated lab "
            f"(speed ×{settings.speed:g}; --quick: the first variation's 4 trials only, the 6 × 4 session "
            f"for learning is written by hw_sim.cohort)"
        )
    else:
        say(
            f"[1/5] recording pair {PAIR}, task {TASK}: 6 variations × 4 repetitions through the daemon on the "
            f"simulated lab (speed ×{settings.speed:g})"
        )
    t0 = time.perf_counter()
    reason = None
    duration = first_variation_end_s() if settings.quick else None
    try:
        reply, _, _ = run_simulated_daemon(
            out, settings.speed, duration, progress=progress, own_process=settings.own_process
        )
        path = Path(reply["path"]) if reply and reply.get("path") else None
        needed = 4 if settings.quick else 24
        reason = "the daemon returned no session file" if path is None else usable_session(path, needed)
    except Exception as exc:  # the daemon is one stage; the rest of the study can still be shown
        path, reason = None, f"{type(exc).__name__}: {exc}"
    if reason is None and not settings.quick:
        result.session, result.session_source = path, "daemon + simulated lab"
    else:
        if reason is None:
            note = f"--quick: the daemon recorded the first variation's 4 trials usably ({path})"
            source = "hw_sim.cohort (--quick)"
        else:
            note = f"the daemon's session was not usable ({reason}); wrote the same scripted session with hw_sim.cohort"
            source = "hw_sim.cohort (the daemon's recording was unusable)"
        result.notes.append(note)
        say(f"      note: {note}")
        from hw_sim import cohort
        from hw_sim import scenario as sc

        pair = sc.make_pair(SEED, PAIR)
        spec = sc.task_spec("P1")
        body = sc.patient_body(pair)
        session = cohort.build_session(pair, spec.persona, body)
        result.session = cohort.write_session(session, out / cohort.session_filename(PAIR, spec), body)
        result.session_source = source
    result.timings_s["record"] = time.perf_counter() - t0
    say(f"      {result.session} ({result.session.stat().st_size / 1e6:.1f} MB, {result.timings_s['record']:.0f} s)")


# --------------------------------------------------------------------------- dataset, training, evaluation


def subsample(demo: Any, step: int) -> Any:
    """Every `step`-th sample of an aligned demonstration (task points mapped to the kept samples)."""
    import numpy as np

    from learners.base import Demonstration

    if step <= 1:
        return demo
    idx = np.arange(0, demo.n_samples, step)
    tp = np.minimum(np.searchsorted(idx, demo.task_points), idx.size - 1)
    return Demonstration(
        t=demo.t[idx],
        q=demo.q[idx],
        qdot=demo.qdot[idx],
        tau=demo.tau[idx],
        task_points=tp,
        variation=demo.variation,
        repetition=demo.repetition,
        meta=demo.meta,
    )


def stage_dataset(result: DemoResult, settings: DemoSettings) -> Any:
    """The session's aligned PairTaskDataset, every `subsample`-th aligned sample kept."""
    import dataclasses

    from learners.dataset import VariationData, dataset_from_file

    say("[2/5] dataset: zero-phase processing, segmentation at the task points, DTW alignment, [0, 1] time")
    t0 = time.perf_counter()
    ds = dataset_from_file(result.session, seed=SEED)
    if len(ds.variations) < 6:
        raise LearnerError(f"{result.session}: only {len(ds.variations)} usable variations ({ds.excluded})")
    variations = {
        label: VariationData(v.label, v.levels, v.reference, tuple(subsample(d, settings.subsample) for d in v.demos))
        for label, v in ds.variations.items()
    }
    ds = dataclasses.replace(ds, variations=variations)
    result.timings_s["dataset"] = time.perf_counter() - t0
    sizes = ", ".join(f"{label} J={v.demos[0].n_samples}" for label, v in sorted(variations.items()))
    say(
        f"      {len(variations)} variations × 4 repetitions ({ds.processing}); every "
        f"{settings.subsample}th aligned sample kept: {sizes} ({result.timings_s['dataset']:.0f} s)"
    )
    result.notes.extend(ds.notes)
    return ds


def _params(name: str, k: int | None, k_range: tuple[int, int]) -> dict[str, Any]:
    if name != "tpgmm":
        return {}
    params: dict[str, Any] = {"tol": 1e-3, "max_iter": 100}
    # the demo's "K by BIC over lo..hi" is that range only, on every 8th sample (the study's BIC, on all
    # samples and bracketing its minimum, takes minutes per fit: docs/evaluation.md, "Model selection")
    by_bic = {"k_range": list(k_range), "k_patience": None, "search_step": 8}
    params.update({"n_components": k} if k is not None else by_bic)
    return params


def _fit(name: str, demos: list[Any], k: int | None, k_range: tuple[int, int]) -> Any:
    from learners.registry import create_learner
    from learners.task_frames import store_task_frames

    learner = create_learner(name, **_params(name, k, k_range))
    learner.fit(demos)
    store_task_frames(learner, demos)
    return learner


def evaluation_rows(
    ds: Any, combos: list[Any], n_samplings: int, params: dict[str, dict[str, Any]], progress: bool
) -> list[dict[str, Any]]:
    """Scored trials of the study's protocol restricted to `combos` and the first n_samplings samplings,
    by learners.evaluation (plan_fits / run_fit: the study's own fits and scoring)."""
    from tqdm import tqdm

    from learners.evaluation import plan_fits, run_fit

    wanted = {c.index for c in combos}
    rows: list[dict[str, Any]] = []
    tasks = [
        t
        for t in plan_fits([("", ds)], ["tpgmm", "lut"], params, SEED)
        if t.combination.index in wanted and t.sampling.index < n_samplings
    ]
    for task in tqdm(tasks, desc="evaluation fits", unit="fit", file=sys.stderr, disable=not progress):
        rows.extend(run_fit(task, ds)[1])
    return rows


def stage_train_evaluate(
    result: DemoResult, settings: DemoSettings, ds: Any, first_variation: str, progress: bool
) -> dict[str, Any]:
    from learners.splits import generalisation_combinations

    combos = generalisation_combinations(ds.levels())
    combo = next((c for c in combos if first_variation in c.unseen), combos[0])
    train_labels, unseen = list(combo.train), list(combo.unseen)
    lo, hi = settings.k_range
    k_text = f"K = {lo}" if settings.quick else f"K by BIC over {lo}..{hi}"
    say(f"[3/5] training TP-GMM ({k_text}) and LUT on {', '.join(train_labels)}; unseen: {', '.join(unseen)}")
    t0 = time.perf_counter()
    train = [d for label in train_labels for d in ds.variations[label].demos]
    models_dir = result.out / "models"
    fitted = {}
    for name in ("tpgmm", "lut"):
        learner = _fit(name, train, settings.k_range[0] if settings.quick else None, settings.k_range)
        learner.provenance.update(
            {
                "pair": ds.pair,
                "task": ds.task,
                "variations": train_labels,
                "session": str(result.session),
                "subsample": settings.subsample,
            }
        )
        fitted[name] = learner
        result.models[name] = learner.save(models_dir / f"{name}.npz")
    k_chosen = fitted["tpgmm"].model.n_components
    result.timings_s["train"] = time.perf_counter() - t0
    say(f"      TP-GMM K = {k_chosen}; models in {models_dir} ({result.timings_s['train']:.1f} s)")

    evaluated = [combo] if settings.quick else combos
    say(
        f"[4/5] evaluating ({len(evaluated)} generalisation combination(s) × {settings.n_samplings} Monte Carlo "
        f"samplings × 2 learners; TP-GMM at K = {k_chosen}): validation on held-out trials, generalisation on "
        f"the unseen variations"
    )
    t0 = time.perf_counter()
    params = {"tpgmm": _params("tpgmm", k_chosen, settings.k_range), "lut": {}}
    rows = evaluation_rows(ds, evaluated, settings.n_samplings, params, progress)
    used = "learners.evaluation"
    result.timings_s["evaluate"] = time.perf_counter() - t0
    result.table = summarise(rows)
    (result.out / "results.json").write_text(
        json.dumps(
            {
                "per_trial": rows,
                "summary": result.table,
                "evaluated_by": used,
                "tpgmm_k": k_chosen,
                "combinations": [{"train": list(c.train), "unseen": list(c.unseen)} for c in evaluated],
            },
            indent=1,
            default=float,
        )
    )
    print_table(result.table)
    say(f"      ({len(rows)} scored trials by {used}, {result.timings_s['evaluate']:.1f} s)")
    predictions = {}
    for name, learner in fitted.items():
        var = ds.variations[unseen[-1]]
        demo = var.demos[0]
        predictions[name] = (unseen[-1], demo, learner.reproduce(var.frames()).predict(demo.q, demo.qdot))
    return {"fitted": fitted, "unseen": unseen, "ds": ds, "predictions": predictions, "rows": rows, "k": k_chosen}


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and SD of ε, Δτ_peak, C per (method, split), as the study tabulates them."""
    import numpy as np

    table = []
    for split in ("validation", "generalisation"):
        for method in ("tpgmm", "lut"):
            sel = [r for r in rows if r["method"] == method and r["case"] == split]
            if not sel:
                continue
            entry: dict[str, Any] = {"method": method, "split": split, "n": len(sel)}
            for key in ("epsilon", "delta_peak", "coverage"):
                values = np.array([r[key] for r in sel])
                entry[key] = float(values.mean())
                entry[key + "_sd"] = float(values.std(ddof=1)) if values.size > 1 else 0.0
            table.append(entry)
    return table


def print_table(table: list[dict[str, Any]]) -> None:
    say("")
    say(f"      {'split':<15} {'method':<7} {'n':>3}   {'ε':>13}   {'Δτ_peak':>13}   {'C (%)':>13}")
    for e in table:
        say(
            f"      {e['split']:<15} {e['method']:<7} {e['n']:>3}   "
            f"{e['epsilon']:6.2f} ± {e['epsilon_sd']:<4.2f}   {e['delta_peak']:6.2f} ± {e['delta_peak_sd']:<4.2f}   "
            f"{e['coverage']:6.1f} ± {e['coverage_sd']:<4.1f}"
        )
    say(
        "      (ε: normalised error to the therapist's mid-range, 1 = on a bound; C: % of samples inside the "
        "therapist's band)"
    )
    say("")


# --------------------------------------------------------------------------- figures


def stage_figures(result: DemoResult, evaluation: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from daq.body import JOINT_NAMES

    figs = result.out / "figures"
    figs.mkdir(parents=True, exist_ok=True)

    # 1. outcome measures
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    for ax, (key, title) in zip(
        axes,
        (("epsilon", "ε (normalised error)"), ("delta_peak", "Δτ_peak"), ("coverage", "coverage C (%)")),
        strict=True,
    ):
        for i, split in enumerate(("validation", "generalisation")):
            for j, method in enumerate(("tpgmm", "lut")):
                e = next((r for r in result.table if r["split"] == split and r["method"] == method), None)
                if e is None:
                    continue
                ax.bar(
                    i + 0.35 * j,
                    e[key],
                    0.33,
                    yerr=e[key + "_sd"],
                    capsize=3,
                    color=("tab:blue", "tab:orange")[j],
                    label=method if i == 0 else None,
                )
        ax.set_xticks([0.17, 1.17], ["validation", "generalisation"])
        ax.set_title(title)
    axes[0].legend()
    fig.tight_layout()
    path = figs / "outcome_measures.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    result.figures.append(path)

    # 2. an unseen trial: the therapist's band and both reconstructions
    preds = evaluation["predictions"]
    label, demo, _ = preds["tpgmm"]
    band = evaluation["ds"].variations[label].band()
    fig, axes = plt.subplots(len(PLOT_DOFS), 1, figsize=(8, 7), sharex=True)
    for ax, dof in zip(axes, PLOT_DOFS, strict=True):
        ax.fill_between(demo.t, band.lo[:, dof], band.hi[:, dof], color="0.85", label="therapist band")
        ax.plot(demo.t, band.mid[:, dof], color="0.4", lw=1, label="mid-range")
        for name, color in (("tpgmm", "tab:blue"), ("lut", "tab:orange")):
            ax.plot(demo.t, preds[name][2][:, dof], color=color, lw=1.2, label=name)
        ax.set_ylabel(f"{JOINT_NAMES[dof]}\nN·m")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"unseen variation {label}: repetition {demo.repetition}")
    axes[-1].set_xlabel("normalised time")
    fig.tight_layout()
    path = figs / "unseen_variation.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    result.figures.append(path)

    # 3. the on-line replay
    arrays = evaluation.get("replay_arrays", {})
    if "online" in arrays:
        t = (arrays["t"] - arrays["t"][0]) / 1e9
        fig, axes = plt.subplots(len(PLOT_DOFS), 1, figsize=(8, 7), sharex=True)
        for ax, dof in zip(axes, PLOT_DOFS, strict=True):
            ax.plot(t, arrays["truth"][:, dof], color="k", lw=1, label="ground truth")
            ax.plot(t, arrays["batch"][:, dof], color="tab:green", lw=3, alpha=0.5, label="batch predict")
            ax.plot(t, arrays["online"][:, dof], color="tab:blue", lw=1, label="on-line (UDP)")
            ax.set_ylabel(f"{JOINT_NAMES[dof]}\nN·m")
        axes[0].legend(loc="upper right", fontsize=8)
        axes[0].set_title(f"on-line TP-GMM in the daemon, unseen variation {result.replay['variation']}")
        axes[-1].set_xlabel("s since the trial's first prediction")
        fig.tight_layout()
        path = figs / "online_replay.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        result.figures.append(path)


# --------------------------------------------------------------------------- the command


def run_demo(
    out: str | Path,
    quick: bool = False,
    speed: float | None = None,
    progress: bool = True,
    own_process: bool | None = None,
) -> DemoResult:
    """Run every stage; returns where the outputs are. Raises DaqError / LearnerError on failures.

    own_process: the simulated lab in its own process (default: where a private network namespace can be
    made for its CAN bus, daq.netns), else in this one."""
    import os

    from daq import netns

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the daemon's threads need the other core
    if own_process is None:
        why = netns.unavailable_reason()
        own_process = why is None
        if why is not None:
            say(f"note: the simulated lab runs in this process ({why})")
    settings = DemoSettings.make(quick, speed, own_process)
    result = DemoResult(out=Path(out))
    result.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    stage_record(result, settings, progress)
    ds = stage_dataset(result, settings)
    first_variation = first_variation_label(result.session)
    evaluation = stage_train_evaluate(result, settings, ds, first_variation, progress)
    replay_label = first_variation if first_variation in evaluation["unseen"] else evaluation["unseen"][0]
    stage_replay(result, settings, evaluation, replay_label, progress)
    stage_figures(result, evaluation)
    result.timings_s["total"] = time.perf_counter() - t_start
    (result.out / "summary.json").write_text(
        json.dumps(
            {
                "session": str(result.session),
                "session_source": result.session_source,
                "models": {k: str(v) for k, v in result.models.items()},
                "table": result.table,
                "replay": result.replay,
                "figures": [str(f) for f in result.figures],
                "notes": result.notes,
                "timings_s": result.timings_s,
                "quick": quick,
            },
            indent=1,
            default=str,
        )
    )
    print_outputs(result)
    return result


def first_variation_label(path: Path) -> str:
    from daq.recording import read_session

    session = read_session(path, raw=False)
    return str(next(e.fields.get("variation") for e in session.events if e.kind == "trial.start"))


def print_outputs(result: DemoResult) -> None:
    say(
        f"\ndone in {result.timings_s['total']:.0f} s "
        + "("
        + ", ".join(f"{k} {v:.0f} s" for k, v in result.timings_s.items() if k != "total")
        + ")"
    )
    say("outputs:")
    say(f"  session (MCAP)      {result.session}   [{result.session_source}]")
    if result.replay.get("session"):
        say(f"  on-line replay      {result.replay['session']}   (with /prediction/tpgmm)")
    for name, path in result.models.items():
        say(f"  model {name:<13} {path}")
    say(f"  table               {result.out / 'results.json'}")
    for path in result.figures:
        say(f"  figure              {path}")
    say(f"  summary             {result.out / 'summary.json'}")
    for note in result.notes:
        if note.startswith(("the daemon", "replay", "--quick")):
            say(f"  note: {note}")
    say("open an MCAP in Foxglove: https://app.foxglove.dev (or Foxglove desktop) > Open local file > the .mcap;")
    say("  add a Plot panel with /interaction.tau[8] and /prediction/tpgmm.tau_hat[8] (elbow flexion),")
    say("  a 3D panel on /tf for the arm, a Raw Messages panel on /events.")


def _cmd_demo(args: argparse.Namespace) -> int:
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise DaqError(f"--out: {args.out}: expected a directory for the demo's outputs, got a file")
    run_demo(
        args.out,
        quick=args.quick,
        speed=args.speed,
        progress=not args.no_progress,
        own_process=False if args.in_process else None,
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    demo = subparsers.add_parser(
        "demo",
        help="the whole study in one command on simulated hardware (record, learn, evaluate, predict)",
        description=(
            "On the simulated lab (its own process; --in-process for this one): record one pair's session "
            "of one task (6 variations x 4 repetitions) with the daemon, build the aligned dataset, "
            "train TP-GMM and LUT on four variations, "
            "evaluate them on the two unseen variations and on held-out trials (epsilon, delta tau_peak, "
            "coverage), write the table and figures, then replay an unseen-variation trial through the daemon "
            "with the TP-GMM loaded and report the on-line prediction error and latency. A few minutes; "
            "--quick is the shortened mode for CI."
        ),
    )
    demo.add_argument("--out", default="rhhi-demo", metavar="DIR", help="output directory (default ./rhhi-demo)")
    demo.add_argument(
        "--quick",
        action="store_true",
        help="shortened mode for CI: fixed K, coarser subsampling, fewer validation samplings, faster simulation",
    )
    demo.add_argument(
        "--speed",
        type=cli_values.speed_factor,
        default=None,
        metavar="X",
        help=f"simulated seconds per real second while recording (default {SIM_SPEED:g}; the "
        f"simulated sensors run at {SIM_SENSOR_RATE_HZ} Hz; much faster and this host "
        "cannot keep up, and the demo falls back to the cohort writer)",
    )
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.add_argument(
        "--in-process",
        action="store_true",
        help="the simulated lab in this process (default: its own process, CAN in a private network "
        f"namespace; default speed x{SIM_SPEED_OWN_PROCESS:g} there, x{SIM_SPEED:g} here)",
    )
    demo.set_defaults(func=_cmd_demo)


__all__ = ["DemoResult", "DemoSettings", "USER_ERRORS", "register", "run_demo"]
