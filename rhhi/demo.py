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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daq.errors import DaqError
from learners.errors import LearnerError
from rhhi.simulated_daemon import (
    PAIR,
    SEED,
    SIM_SENSOR_RATE_HZ,
    SIM_SPEED,
    TASK,
    PredictionReceiver,
    TickCapture,
    first_variation_end_s,
    replay_duration_s,
    run_simulated_daemon,
)

USER_ERRORS: tuple[type[BaseException], ...] = (DaqError, LearnerError)

PLOT_DOFS = (5, 6, 8)  # shoulder flexion, shoulder abduction, elbow flexion
OVERRUN_TOLERANCE = 3


@dataclass(frozen=True)
class DemoSettings:
    """How big the demo is. quick: CI's shortened mode (fixed K, coarser subsampling, fewer samplings)."""

    quick: bool
    speed: float
    subsample: int
    k_range: tuple[int, int]
    n_samplings: int
    replay_speed: float

    @classmethod
    def make(cls, quick: bool, speed: float | None = None) -> DemoSettings:
        if quick:
            return cls(quick=True, speed=speed or SIM_SPEED, subsample=8, k_range=(3, 3), n_samplings=2,
                       replay_speed=SIM_SPEED)
        return cls(quick=False, speed=speed or SIM_SPEED, subsample=4, k_range=(2, 8), n_samplings=4,
                   replay_speed=SIM_SPEED)


@dataclass
class DemoResult:
    """Where everything went and the figures the demo reports."""

    out: Path
    session: Path | None = None
    session_source: str = ""
    models: dict[str, Path] = field(default_factory=dict)
    table: list[dict[str, Any]] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    replay: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)


def _say(text: str) -> None:
    print(text, flush=True)


# --------------------------------------------------------------------------- recording


def usable_session(path: Path, n_trials: int = 24) -> str | None:
    """None when the session has `n_trials` trials with task points and samples; else why not."""
    from daq.recording import read_session

    session = read_session(path, raw=False)
    good = [t for t in session.trials if t.t_ns.size >= 10 and t.task_points.size >= 2]
    if len(good) < n_trials:
        return (f"{len(good)} of {len(session.trials)} recorded trials have samples and task-point marks "
                f"({session.message_counts.get('/interaction', 0)} /interaction ticks)")
    return None


def stage_record(result: DemoResult, settings: DemoSettings, progress: bool) -> None:
    out = result.out / "session"
    out.mkdir(parents=True, exist_ok=True)
    if settings.quick:
        _say(f"[1/5] recording pair {PAIR}, task {TASK} through the daemon on the simulated lab "
             f"(speed ×{settings.speed:g}; --quick: the first variation's 4 trials only, the 6 × 4 session "
             f"for learning is written by hw_sim.cohort)")
    else:
        _say(f"[1/5] recording pair {PAIR}, task {TASK}: 6 variations × 4 repetitions through the daemon on the "
             f"simulated lab (speed ×{settings.speed:g})")
    t0 = time.perf_counter()
    reason = None
    duration = first_variation_end_s() if settings.quick else None
    try:
        reply, _, _ = run_simulated_daemon(out, settings.speed, duration, progress=progress)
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
            note = (f"the daemon's session was not usable ({reason}); wrote the same scripted session with "
                    f"hw_sim.cohort")
            source = "hw_sim.cohort (the daemon's recording was unusable)"
        result.notes.append(note)
        _say(f"      note: {note}")
        from hw_sim import cohort
        from hw_sim import scenario as sc

        pair = sc.make_pair(SEED, PAIR)
        spec = sc.task_spec("P1")
        body = sc.patient_body(pair)
        session = cohort.build_session(pair, spec.persona, body)
        result.session = cohort.write_session(session, out / cohort.session_filename(PAIR, spec), body)
        result.session_source = source
    result.timings_s["record"] = time.perf_counter() - t0
    _say(f"      {result.session} ({result.session.stat().st_size / 1e6:.1f} MB, "
         f"{result.timings_s['record']:.0f} s)")


# --------------------------------------------------------------------------- dataset, training, evaluation


def subsample(demo: Any, step: int) -> Any:
    """Every `step`-th sample of an aligned demonstration (task points mapped to the kept samples)."""
    import numpy as np

    from learners.base import Demonstration

    if step <= 1:
        return demo
    idx = np.arange(0, demo.n_samples, step)
    tp = np.minimum(np.searchsorted(idx, demo.task_points), idx.size - 1)
    return Demonstration(t=demo.t[idx], q=demo.q[idx], qdot=demo.qdot[idx], tau=demo.tau[idx], task_points=tp,
                         variation=demo.variation, repetition=demo.repetition, meta=demo.meta)


def stage_dataset(result: DemoResult, settings: DemoSettings) -> Any:
    """The session's aligned PairTaskDataset, every `subsample`-th aligned sample kept."""
    import dataclasses

    from learners.dataset import VariationData, dataset_from_file

    _say("[2/5] dataset: zero-phase processing, segmentation at the task points, DTW alignment, [0, 1] time")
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
    _say(f"      {len(variations)} variations × 4 repetitions ({ds.processing}); every "
         f"{settings.subsample}th aligned sample kept: {sizes} ({result.timings_s['dataset']:.0f} s)")
    result.notes.extend(ds.notes)
    return ds


def _params(name: str, k: int | None, k_range: tuple[int, int]) -> dict[str, Any]:
    if name != "tpgmm":
        return {}
    params: dict[str, Any] = {"tol": 1e-3, "max_iter": 100}
    params.update({"n_components": k} if k is not None else {"k_range": list(k_range)})
    return params


def _fit(name: str, demos: list[Any], k: int | None, k_range: tuple[int, int]) -> Any:
    from learners.registry import create_learner
    from learners.task_frames import store_task_frames

    learner = create_learner(name, **_params(name, k, k_range))
    learner.fit(demos)
    store_task_frames(learner, demos)
    return learner


def evaluation_rows(ds: Any, combos: list[Any], n_samplings: int, params: dict[str, dict[str, Any]],
                    progress: bool) -> list[dict[str, Any]]:
    """Scored trials of the study's protocol restricted to `combos` and the first n_samplings samplings,
    by learners.evaluation (plan_fits / run_fit: the study's own fits and scoring)."""
    from tqdm import tqdm

    from learners.evaluation import plan_fits, run_fit

    wanted = {c.index for c in combos}
    rows: list[dict[str, Any]] = []
    tasks = [t for t in plan_fits([("", ds)], ["tpgmm", "lut"], params, SEED)
             if t.combination.index in wanted and t.sampling.index < n_samplings]
    for task in tqdm(tasks, desc="evaluation fits", unit="fit", file=sys.stderr, disable=not progress):
        rows.extend(run_fit(task, ds)[1])
    return rows


def stage_train_evaluate(result: DemoResult, settings: DemoSettings, ds: Any, first_variation: str,
                         progress: bool) -> dict[str, Any]:
    from learners.splits import generalisation_combinations

    combos = generalisation_combinations(ds.levels())
    combo = next((c for c in combos if first_variation in c.unseen), combos[0])
    train_labels, unseen = list(combo.train), list(combo.unseen)
    lo, hi = settings.k_range
    k_text = f"K = {lo}" if settings.quick else f"K by BIC over {lo}..{hi}"
    _say(f"[3/5] training TP-GMM ({k_text}) and LUT on {', '.join(train_labels)}; unseen: {', '.join(unseen)}")
    t0 = time.perf_counter()
    train = [d for label in train_labels for d in ds.variations[label].demos]
    models_dir = result.out / "models"
    fitted = {}
    for name in ("tpgmm", "lut"):
        learner = _fit(name, train, settings.k_range[0] if settings.quick else None, settings.k_range)
        learner.provenance.update({"pair": ds.pair, "task": ds.task, "variations": train_labels,
                                   "session": str(result.session), "subsample": settings.subsample})
        fitted[name] = learner
        result.models[name] = learner.save(models_dir / f"{name}.npz")
    k_chosen = fitted["tpgmm"].model.n_components
    result.timings_s["train"] = time.perf_counter() - t0
    _say(f"      TP-GMM K = {k_chosen}; models in {models_dir} ({result.timings_s['train']:.1f} s)")

    evaluated = [combo] if settings.quick else combos
    _say(f"[4/5] evaluating ({len(evaluated)} generalisation combination(s) × {settings.n_samplings} Monte Carlo "
         f"samplings × 2 learners; TP-GMM at K = {k_chosen}): validation on held-out trials, generalisation on "
         f"the unseen variations")
    t0 = time.perf_counter()
    params = {"tpgmm": _params("tpgmm", k_chosen, settings.k_range), "lut": {}}
    rows = evaluation_rows(ds, evaluated, settings.n_samplings, params, progress)
    used = "learners.evaluation"
    result.timings_s["evaluate"] = time.perf_counter() - t0
    result.table = summarise(rows)
    (result.out / "results.json").write_text(json.dumps(
        {"per_trial": rows, "summary": result.table, "evaluated_by": used, "tpgmm_k": k_chosen,
         "combinations": [{"train": list(c.train), "unseen": list(c.unseen)} for c in evaluated]},
        indent=1, default=float))
    print_table(result.table)
    _say(f"      ({len(rows)} scored trials by {used}, {result.timings_s['evaluate']:.1f} s)")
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
    _say("")
    _say(f"      {'split':<15} {'method':<7} {'n':>3}   {'ε':>13}   {'Δτ_peak':>13}   {'C (%)':>13}")
    for e in table:
        _say(f"      {e['split']:<15} {e['method']:<7} {e['n']:>3}   "
             f"{e['epsilon']:6.2f} ± {e['epsilon_sd']:<4.2f}   {e['delta_peak']:6.2f} ± {e['delta_peak_sd']:<4.2f}   "
             f"{e['coverage']:6.1f} ± {e['coverage_sd']:<4.1f}")
    _say("      (ε: normalised error to the therapist's mid-range, 1 = on a bound; C: % of samples inside the "
         "therapist's band)")
    _say("")


# --------------------------------------------------------------------------- on-line replay


def stage_replay(result: DemoResult, settings: DemoSettings, evaluation: dict[str, Any], replay_label: str,
                 progress: bool) -> None:
    import numpy as np

    from daq.control import ControlClient
    from learners.online import install_predictor
    from learners.online.output import INVALID_FLAGS
    from learners.registry import load_model

    model_path = result.models["tpgmm"]
    frames = evaluation["ds"].variations[replay_label].frames()
    _say(f"[5/5] on-line: replaying the first trial of unseen variation {replay_label!r} through the daemon "
         f"with {model_path.name} loaded (model.load over the control socket, the variation's task frames)")
    t0 = time.perf_counter()
    out = result.out / "replay"
    out.mkdir(parents=True, exist_ok=True)
    receiver = PredictionReceiver()
    receiver.start()
    capture = TickCapture()
    holder: dict[str, Any] = {}

    def load(daemon: Any, socket_path: Path) -> None:
        # this host is shared: a few late steps in a row only zero their own ticks (counted, reported)
        holder["predictor"] = install_predictor(daemon, overrun_tolerance=OVERRUN_TOLERANCE)
        with ControlClient(socket_path) as client:
            reply = client.request("model.load", path=str(model_path),
                                   frames={"q": frames.q.tolist(), "qdot": frames.qdot.tolist(),
                                           "variation": replay_label})
        if not reply.get("ok"):
            raise DaqError(f"model.load refused: {reply.get('error')}")

    duration, expected_ticks = replay_duration_s()
    source = "daemon + simulated lab (live)"
    try:
        reply, _, lab = run_simulated_daemon(out, settings.replay_speed, duration, progress=progress,
                                             before_script=load, consumers=(capture,),
                                             prediction_port=receiver.port)
        truth_at = lab.ground_truth_tau
        failure = ""
    except Exception as exc:  # fall back below; the note says why
        reply, truth_at, failure = None, None, f" ({type(exc).__name__}: {exc})"
    finally:
        time.sleep(0.2)
        receiver.close()
    predictor = holder.get("predictor")
    valid = [d for d in receiver.datagrams if not d.flags & INVALID_FLAGS]
    if predictor is None or len(valid) < expected_ticks // 2 or not all(d.t_ns in capture.q for d in valid):
        state = "" if predictor is None else f", predictor {predictor.state}"
        if predictor is not None and predictor.disabled_reason:
            state += f": {predictor.disabled_reason}"
        note = (f"replay: the live daemon run gave {len(valid)} on-line predictions of a {expected_ticks}-tick "
                f"trial{failure}{state}; replayed the recorded trial's ticks through the Predictor consumer instead")
        result.notes.append(note)
        _say(f"      note: {note}")
        source = "recorded trial replayed into the Predictor consumer (the live daemon run was unusable)"
        receiver, capture, predictor, truth_at, replay_path = replay_recorded_trial(
            result.session, replay_label, model_path, frames, out)
        reply = {"path": str(replay_path)}
        valid = [d for d in receiver.datagrams if not d.flags & INVALID_FLAGS]
    replay: dict[str, Any] = {
        "variation": replay_label, "source": source, "datagrams": len(receiver.datagrams), "valid": len(valid),
        "bad_datagrams": receiver.bad, "session": reply.get("path") if reply else None,
        "predictor": predictor.counters(),
        "in_order": [d.sequence for d in receiver.datagrams] == sorted(d.sequence for d in receiver.datagrams),
    }
    if valid:
        q = np.array([capture.q[d.t_ns] for d in valid])
        qdot = np.array([capture.qdot[d.t_ns] for d in valid])
        online = np.array([d.tau_hat for d in valid])
        learner = load_model(model_path)
        batch = learner.reproduce(frames).predict(q, qdot)
        truth = np.array([truth_at(d.t_ns) for d in valid])
        rms_truth = float(np.sqrt(np.mean(truth**2)))
        replay.update({
            "ticks_predicted": len(valid),
            "max_abs_online_minus_batch_nm": float(np.abs(online - batch).max()),
            "rmse_vs_truth_nm": float(np.sqrt(np.mean((online - truth) ** 2))),
            "rms_truth_nm": rms_truth,
            "clamped_ticks": int(sum(1 for d in valid if d.flags & 1)),
        })
        holder.update(online=online, batch=batch, truth=truth, t=np.array([d.t_ns for d in valid]))
    else:
        result.notes.append("replay: no valid on-line predictions were received (see the predictor counters)")
    result.replay = replay
    result.timings_s["replay"] = time.perf_counter() - t0
    lat = replay["predictor"].get("tick_to_send_us", {})
    step = replay["predictor"].get("step_us", {})
    _say(f"      {replay['datagrams']} datagrams received in order: {replay['in_order']}; "
         f"{replay['valid']} carried a prediction (the trial), state now {replay['predictor']['state']}")
    if "rmse_vs_truth_nm" in replay:
        _say(f"      on-line vs batch predict on the same ticks: max |Δτ̂| = "
             f"{replay['max_abs_online_minus_batch_nm']:.2e} N·m")
        _say(f"      on-line vs ground truth: RMSE {replay['rmse_vs_truth_nm']:.3f} N·m "
             f"(ground-truth RMS {replay['rms_truth_nm']:.3f} N·m)")
    if lat:
        _say(f"      latency tick → datagram sent: p50 {lat['p50']:.0f} µs, p99 {lat['p99']:.0f} µs "
             f"(learner step p50 {step.get('p50', float('nan')):.0f} µs, p99 {step.get('p99', float('nan')):.0f} µs)")
    counters = replay["predictor"]
    _say(f"      steps over the step budget: {counters.get('overruns', 0)} "
         f"(tolerated: {OVERRUN_TOLERANCE} in a row); safety stops: {counters.get('safety_stops', 0)}"
         + (f" ({counters.get('disabled_reason')})" if counters.get("disabled_reason") else ""))
    evaluation["replay_arrays"] = holder


def replay_recorded_trial(session_path: Path, label: str, model_path: Path, frames: Any,
                          out_dir: Path) -> tuple[Any, ...]:
    """The first recorded trial of `label`, tick by tick at 100 Hz, into a Predictor (UDP to a loopback receiver).

    Writes out_dir/replay.mcap (/interaction, /events, /ground_truth/tau, /prediction/<learner>).
    Returns (receiver, capture, predictor, ground_truth(t_ns), mcap path).
    """
    import dataclasses

    import numpy as np

    from daq.config import PredictionConfig
    from daq.consumers import ConsumerSet
    from daq.recording import SessionWriter, read_session
    from daq.samples import InteractionSample
    from learners.online import Predictor

    session = read_session(session_path, raw=False)
    trial = next(t for t in session.trials if str(t.variation) == label and t.t_ns.size)
    receiver = PredictionReceiver()
    receiver.start()
    capture = TickCapture()
    path = out_dir / "replay.mcap"
    meta = {**session.metadata, "notes": f"rhhi demo: trial {trial.index} of {session_path} replayed on-line"}
    with SessionWriter(path, meta) as writer:
        predictor = Predictor(dataclasses.replace(PredictionConfig(), host="127.0.0.1", port=receiver.port),
                              recorder=writer, overrun_tolerance=OVERRUN_TOLERANCE)
        fan = ConsumerSet([capture, predictor])
        predictor.handle({"cmd": "model.load", "path": str(model_path),
                          "frames": {"q": frames.q.tolist(), "qdot": frames.qdot.tolist(), "variation": label}})
        start_ns = int(trial.t_ns[0]) - 1
        writer.write_event("trial.start", start_ns, variation=label, repetition=trial.repetition)
        fan.event("trial.start", start_ns, {"variation": label, "repetition": trial.repetition})
        start = time.perf_counter()
        for i, t_ns in enumerate(trial.t_ns):
            due = start + i * 0.01  # at the daemon's 100 Hz
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
            sample = InteractionSample(t_ns=int(t_ns), q=trial.q[i].copy(), qdot=trial.qdot[i].copy(),
                                       tau=trial.tau[i].copy(), wrenches=trial.wrenches[i].copy())
            fan.interaction(sample)
            writer.write_interaction(sample)
            if trial.tau_true is not None:
                writer.write_ground_truth(int(t_ns), trial.tau_true[i])
        stop_ns = int(trial.t_ns[-1]) + 1
        fan.event("trial.stop", stop_ns, {})
        writer.write_event("trial.stop", stop_ns)
        time.sleep(0.2)
        receiver.close()
        predictor.close()
    truth = {int(t): trial.tau_true[i] for i, t in enumerate(trial.t_ns)}
    return receiver, capture, predictor, lambda t_ns: truth.get(int(t_ns), np.full(10, np.nan)), path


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
    for ax, (key, title) in zip(axes, (("epsilon", "ε (normalised error)"), ("delta_peak", "Δτ_peak"),
                                       ("coverage", "coverage C (%)")), strict=True):
        for i, split in enumerate(("validation", "generalisation")):
            for j, method in enumerate(("tpgmm", "lut")):
                e = next((r for r in result.table if r["split"] == split and r["method"] == method), None)
                if e is None:
                    continue
                ax.bar(i + 0.35 * j, e[key], 0.33, yerr=e[key + "_sd"], capsize=3,
                       color=("tab:blue", "tab:orange")[j], label=method if i == 0 else None)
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


def run_demo(out: str | Path, quick: bool = False, speed: float | None = None, progress: bool = True) -> DemoResult:
    """Run every stage; returns where the outputs are. Raises DaqError / LearnerError on failures."""
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the daemon's threads need the other core
    settings = DemoSettings.make(quick, speed)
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
    (result.out / "summary.json").write_text(json.dumps(
        {"session": str(result.session), "session_source": result.session_source,
         "models": {k: str(v) for k, v in result.models.items()}, "table": result.table,
         "replay": result.replay, "figures": [str(f) for f in result.figures], "notes": result.notes,
         "timings_s": result.timings_s, "quick": quick}, indent=1, default=str))
    print_outputs(result)
    return result


def first_variation_label(path: Path) -> str:
    from daq.recording import read_session

    session = read_session(path, raw=False)
    return str(next(e.fields.get("variation") for e in session.events if e.kind == "trial.start"))


def print_outputs(result: DemoResult) -> None:
    _say(f"\ndone in {result.timings_s['total']:.0f} s "
         + "(" + ", ".join(f"{k} {v:.0f} s" for k, v in result.timings_s.items() if k != "total") + ")")
    _say("outputs:")
    _say(f"  session (MCAP)      {result.session}   [{result.session_source}]")
    if result.replay.get("session"):
        _say(f"  on-line replay      {result.replay['session']}   (with /prediction/tpgmm)")
    for name, path in result.models.items():
        _say(f"  model {name:<13} {path}")
    _say(f"  table               {result.out / 'results.json'}")
    for path in result.figures:
        _say(f"  figure              {path}")
    _say(f"  summary             {result.out / 'summary.json'}")
    for note in result.notes:
        if note.startswith(("the daemon", "replay", "--quick")):
            _say(f"  note: {note}")
    _say("open an MCAP in Foxglove: https://app.foxglove.dev (or Foxglove desktop) > Open local file > the .mcap;")
    _say("  add a Plot panel with /interaction.tau[8] and /prediction/tpgmm.tau_hat[8] (elbow flexion),")
    _say("  a 3D panel on /tf for the arm, a Raw Messages panel on /events.")


def _cmd_demo(args: argparse.Namespace) -> int:
    run_demo(args.out, quick=args.quick, speed=args.speed, progress=not args.no_progress)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    demo = subparsers.add_parser(
        "demo", help="the whole study in one command on simulated hardware (record, learn, evaluate, predict)",
        description=(
            "On the simulated lab, in this process: record one pair's session of one task (6 variations x 4 "
            "repetitions) with the daemon, build the aligned dataset, train TP-GMM and LUT on four variations, "
            "evaluate them on the two unseen variations and on held-out trials (epsilon, delta tau_peak, "
            "coverage), write the table and figures, then replay an unseen-variation trial through the daemon "
            "with the TP-GMM loaded and report the on-line prediction error and latency. A few minutes; "
            "--quick is the shortened mode for CI."
        ),
    )
    demo.add_argument("--out", default="rhhi-demo", metavar="DIR", help="output directory (default ./rhhi-demo)")
    demo.add_argument("--quick", action="store_true",
                      help="shortened mode for CI: fixed K, coarser subsampling, fewer validation samplings, "
                           "faster simulation")
    demo.add_argument("--speed", type=float, default=None, metavar="X",
                      help=f"simulated seconds per real second while recording (default {SIM_SPEED:g}; the "
                           f"simulated sensors run at {SIM_SENSOR_RATE_HZ} Hz; much faster and this host "
                           "cannot keep up, and the demo falls back to the cohort writer)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.set_defaults(func=_cmd_demo)


__all__ = ["DemoResult", "DemoSettings", "USER_ERRORS", "register", "run_demo"]
