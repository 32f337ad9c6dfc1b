"""The study's evaluation protocol for any registered learner: fits per combination and sampling, scored trials.

Per pair-task dataset (``learners.dataset``) and learner (paper, section 3;
``learners.splits``):

* 6 generalisation **combinations** (two unseen variations differing in both
  factors, training on the other four) × 4 Monte Carlo **samplings** (one
  repetition held out of every training variation, each held out once) =
  24 fits per learner;
* every fit is trained on the aligned demonstrations of its four training
  variations less the held-out ones (4 × 3 = 12 with 4 repetitions), then
  reconstructs τ̂ from the aligned (q, q̇) of each of the 4 held-out trials
  (case ``validation``) and of each of the 8 trials of the 2 unseen
  variations (case ``generalisation``), conditioned on task frames chosen
  by the protocol option ``conditioning``: ``"trial"`` (default, the
  paper's b_new: the trial's own kinematics at its task points) or
  ``"mean"`` (the mean over all the variation's repetitions,
  ``TaskFrames.mean_of``); see docs/evaluation.md;
* each τ̂ is scored (``learners.metrics.outcome_measures``) against the band of
  all that variation's aligned repetitions: ε, Δτ_peak, C, DOF-averaged and
  per DOF.

So one pair-task gives 24 fits and 24 × 12 = 288 result rows per learner.

Fits run in this process (``workers=1``), in joblib worker processes
(``workers=N``) or on a dask.distributed cluster (``dask_address``); each fit
depends only on its inputs (learners are seeded), and the results file is
sorted and written with 10 significant digits, so it is the same whichever
way it ran. Every finished fit is appended to ``partial.jsonl`` in the output
directory; a rerun with the same settings skips the fits found there.
"""

from __future__ import annotations

import functools
import json
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learners.base import N_DOF, Learner, TaskFrames
from learners.dataset import PairTaskDataset
from learners.errors import DatasetError, LearnerError, PluginError
from learners.ground_truth import GROUND_TRUTH_COLUMNS, ground_truth_columns, write_ground_truth
from learners.metrics import outcome_measures
from learners.params import natural_key
from learners.splits import Combination, Sampling, generalisation_combinations, monte_carlo_samplings

DEFAULT_LEARNERS = ("tpgmm", "lut")
N_SAMPLINGS = 4
MEASURES = ("epsilon", "delta_peak", "coverage")
CONDITIONINGS = ("trial", "mean")
# the protocol's open choices, each named and recorded (report.md, fits.csv, partial.meta.json)
PROTOCOL_DEFAULTS: dict[str, Any] = {
    "conditioning": "trial",  # b_new: the trial's own task-point kinematics (paper), or "mean" of the variation
    "band_rel_floor": 1e-3,  # band half-width floor, relative to the DOF's largest |τ| (learners.metrics)
    "band_abs_floor": 1e-6,  # ... and at least this many N·m
    "peak": "signed value of the largest-|τ| sample per DOF",  # learners.metrics.signed_peak (fixed)
    "dtw_reference": "one repetition per variation drawn at random under --seed",  # learners.dataset (fixed)
}
KEY_COLUMNS = ["pair", "persona", "task", "method", "case", "combination", "sampling", "variation", "repetition"]
DOF_COLUMNS = [f"{m}_{d}" for m in MEASURES for d in range(N_DOF)]
COLUMNS = [*KEY_COLUMNS, *MEASURES, "unseen", *DOF_COLUMNS, *GROUND_TRUTH_COLUMNS]
PARTIAL = "partial.jsonl"
PARTIAL_META = "partial.meta.json"
FLOAT_FORMAT = "%.10g"


@dataclass(frozen=True)
class FitTask:
    """One model to fit and score: a dataset, a learner with its parameters, a combination and a sampling."""

    key: str
    dataset_key: str
    dataset_path: str
    method: str
    params: Mapping[str, Any]
    combination: Combination
    sampling: Sampling
    protocol: Mapping[str, Any] | None = None


def check_protocol(protocol: Mapping[str, Any] | None) -> dict[str, Any]:
    """The protocol options with their defaults filled in; LearnerError for an unknown key or value."""
    out = dict(PROTOCOL_DEFAULTS)
    for key, value in (protocol or {}).items():
        if key not in out:
            raise LearnerError(f"protocol option {key!r}: unknown (known: {', '.join(PROTOCOL_DEFAULTS)})")
        out[key] = value
    if out["conditioning"] not in CONDITIONINGS:
        raise LearnerError(f"--conditioning {out['conditioning']!r}: expected one of {', '.join(CONDITIONINGS)}")
    for key in ("band_rel_floor", "band_abs_floor"):
        if not isinstance(out[key], int | float) or not out[key] >= 0:
            raise LearnerError(f"protocol option {key}: expected a non-negative number, got {out[key]!r}")
    return out


def plan_fits(
    datasets: Sequence[tuple[str, PairTaskDataset]],
    learners: Sequence[str],
    params: Mapping[str, Mapping[str, Any]] | None = None,
    seed: int = 0,
    n_samplings: int = N_SAMPLINGS,
    protocol: Mapping[str, Any] | None = None,
) -> list[FitTask]:
    """Every fit of the protocol, in a fixed order. datasets: (cache path or "", dataset)."""
    params = params or {}
    proto = check_protocol(protocol)
    tasks: list[FitTask] = []
    for path, ds in datasets:
        combos = generalisation_combinations(ds.levels())
        for combo in combos:
            samplings = monte_carlo_samplings(combo, ds.repetitions(), n_samplings, seed)
            for method in learners:
                for s in samplings:
                    key = f"{ds.key}/{method}/c{combo.index}/s{s.index}"
                    tasks.append(FitTask(key, ds.key, path, method, dict(params.get(method, {})), combo, s, proto))
    return tasks


@functools.lru_cache(maxsize=8)
def _load_dataset(path: str) -> PairTaskDataset:
    return PairTaskDataset.load(path)


def variation_band(ds: PairTaskDataset, label: str, protocol: Mapping[str, Any] | None = None) -> Any:
    """The therapist's band of one variation with the protocol's floor (learners.metrics.therapist_band)."""
    from learners.metrics import therapist_band

    proto = check_protocol(protocol)
    reps = np.stack([d.tau for d in ds.variations[label].demos])
    return therapist_band(reps, rel_floor=float(proto["band_rel_floor"]), abs_floor=float(proto["band_abs_floor"]))


def _score_row(
    ds: PairTaskDataset, task: FitTask, case: str, label: str, repetition: int, tau_hat: np.ndarray
) -> dict[str, Any]:
    m = outcome_measures(tau_hat, variation_band(ds, label, task.protocol))
    row: dict[str, Any] = {
        "pair": ds.pair,
        "persona": ds.persona,
        "task": ds.task,
        "method": task.method,
        "case": case,
        "combination": task.combination.index,
        "sampling": task.sampling.index,
        "variation": label,
        "repetition": int(repetition),
        **m.dof_mean(),
        "unseen": "+".join(task.combination.unseen),
    }
    for name, values in (("epsilon", m.epsilon), ("delta_peak", m.delta_peak), ("coverage", m.coverage)):
        for d in range(N_DOF):
            row[f"{name}_{d}"] = float(values[d])
    row.update(ground_truth_columns(ds, label, repetition, tau_hat))
    return row


def fit_learner(
    ds: PairTaskDataset, method: str, params: Mapping[str, Any], combination: Combination, sampling: Sampling
) -> Learner:
    """The learner fitted on the combination's training variations less the sampling's held-out trials."""
    from learners.registry import create_learner

    demos = [
        d for label in combination.train for d in ds.variations[label].demos if d.repetition != sampling.held_out[label]
    ]
    return create_learner(method, **params).fit(demos)


def conditioning_frames(ds: PairTaskDataset, label: str, repetition: int, conditioning: str = "trial") -> TaskFrames:
    """The task frames a trial's reconstruction is conditioned on.

    "trial": the trial's own aligned kinematics at its task points (the paper's b_new, "the required
    joint kinematics at the new task points"); "mean": the mean over all the variation's repetitions."""
    var = ds.variations[label]
    if conditioning == "trial":
        return TaskFrames.from_demonstration(var.demo(repetition))
    if conditioning == "mean":
        return var.frames()
    raise LearnerError(f"conditioning {conditioning!r}: expected one of {', '.join(CONDITIONINGS)}")


def reconstruct(
    learner: Learner, ds: PairTaskDataset, label: str, repetition: int, conditioning: str = "trial"
) -> np.ndarray:
    """τ̂ (J, 10) of one aligned trial, from its (q, q̇), conditioned as `conditioning` says.

    Uses the reproducer's ``predict_offline`` where it has one (the LUT's zero-phase filter), else
    ``predict``."""
    demo = ds.variations[label].demo(repetition)
    reproducer = learner.reproduce(conditioning_frames(ds, label, repetition, conditioning))
    predict = getattr(reproducer, "predict_offline", reproducer.predict)
    return np.asarray(predict(demo.q, demo.qdot))


def run_fit(task: FitTask, dataset: PairTaskDataset | None = None) -> tuple[str, list[dict[str, Any]], dict[str, Any]]:
    """Fit one model and score its held-out and unseen trials: (task key, result rows, fit record).

    The fit record (a row of fits.csv, learners.fitlog): the learner's parameters, the chosen K, the
    BIC curve, whether K is at the search's cap, the fit's seconds."""
    ds = dataset if dataset is not None else _load_dataset(task.dataset_path)
    with _one_blas_thread():
        rows, record = _fit_and_score(ds, task)
    return task.key, rows, record


def _one_blas_thread() -> Any:
    """One BLAS/OpenMP thread per fit: the parallelism is across fits, and a reduction split over
    another number of threads rounds differently, so results would depend on --workers."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)


def _fit_and_score(ds: PairTaskDataset, task: FitTask) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    from learners.fitlog import fit_record

    t0 = time.perf_counter()
    learner = fit_learner(ds, task.method, task.params, task.combination, task.sampling)
    fit_s = time.perf_counter() - t0
    cond = check_protocol(task.protocol)["conditioning"]
    rows = []
    for label in task.combination.train:
        rep = task.sampling.held_out[label]
        rows.append(_score_row(ds, task, "validation", label, rep, reconstruct(learner, ds, label, rep, cond)))
    for label in task.combination.unseen:
        for rep in ds.variations[label].repetitions:
            tau_hat = reconstruct(learner, ds, label, rep, cond)
            rows.append(_score_row(ds, task, "generalisation", label, rep, tau_hat))
    return rows, fit_record(ds, task, learner, fit_s)


def therapist_reference(datasets: Iterable[PairTaskDataset]) -> list[dict[str, Any]]:
    """The therapist's own variability: each aligned repetition scored against its variation's band."""
    rows = []
    for ds in datasets:
        for label, var in sorted(ds.variations.items()):
            band = var.band()
            for demo in var.demos:
                m = outcome_measures(demo.tau, band)
                rows.append(
                    {
                        "pair": ds.pair,
                        "persona": ds.persona,
                        "task": ds.task,
                        "method": "therapist",
                        "variation": label,
                        "repetition": demo.repetition,
                        **m.dof_mean(),
                    }
                )
    return rows


# ---------------------------------------------------------------------- resumable runs


def _settings(tasks: Sequence[FitTask], learners: Sequence[str], params: Mapping[str, Any], seed: int) -> dict:
    return {
        "learners": list(learners),
        "params": {k: dict(v) for k, v in sorted(params.items())},
        "protocol": dict(tasks[0].protocol or {}) if tasks else {},
        "seed": seed,
        "datasets": sorted({t.dataset_key for t in tasks}, key=natural_key),
    }


def read_partial(out_dir: str | Path) -> dict[str, list[dict[str, Any]]]:
    """The fits recorded in out_dir/partial.jsonl: {fit key: rows}. A torn last line is ignored."""
    return {key: rows for key, (rows, _) in _read_partial_records(out_dir).items()}


def _read_partial_records(out_dir: str | Path) -> dict[str, tuple[list[dict[str, Any]], dict[str, Any]]]:
    """{fit key: (rows, fit record)} from out_dir/partial.jsonl (the record {} for older files)."""
    path = Path(out_dir) / PARTIAL
    done: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {}
    if not path.exists():
        return done
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue  # an interrupted write
            if isinstance(record, dict) and isinstance(record.get("fit"), str) and isinstance(record.get("rows"), list):
                info = record.get("info")
                done[record["fit"]] = (record["rows"], info if isinstance(info, dict) else {})
    return done


def _open_partial(out_dir: Path, settings: dict) -> tuple[dict[str, tuple[list[dict[str, Any]], dict[str, Any]]], Any]:
    """Check the settings of an earlier run, keep its complete records, open the file for appending."""
    meta_path = out_dir / PARTIAL_META
    partial = out_dir / PARTIAL
    if meta_path.exists() and partial.exists():
        try:
            earlier = json.loads(meta_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            earlier = None
        if earlier != settings:
            raise LearnerError(
                f"{partial}: partial results of a run with other settings ({json.dumps(earlier)}); "
                f"use another --out or delete {partial.name} and {meta_path.name} to start again"
            )
        done = _read_partial_records(out_dir)
    else:
        done = {}
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path.write_text(json.dumps(settings), encoding="utf-8")
    # rewrite only the complete records, so an append never lands on a torn line
    tmp = partial.with_name(partial.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for key, (rows, info) in done.items():
            fh.write(json.dumps({"fit": key, "rows": rows, "info": info}) + "\n")
    tmp.replace(partial)
    return done, open(partial, "a", encoding="utf-8")


def reconstruction_example(
    datasets: Sequence[PairTaskDataset],
    learners: Sequence[str],
    params: Mapping[str, Mapping[str, Any]],
    seed: int,
    protocol: Mapping[str, Any] | None = None,
) -> dict[str, Any] | None:
    """One unseen trial: the first dataset's combination 0, sampling 0, first unseen variation, first repetition.

    Returns {dataset, variation, repetition, band, tau_true, tau_hat: {learner: (J, 10)}} or None.
    """
    from learners.splits import generalisation_combinations, monte_carlo_samplings

    for ds in sorted(datasets, key=lambda d: (natural_key(d.pair), d.task)):
        combos = generalisation_combinations(ds.levels())
        if not combos:
            continue
        combo = combos[0]
        sampling = monte_carlo_samplings(combo, ds.repetitions(), 4, seed)[0]
        label = combo.unseen[0]
        var = ds.variations[label]
        rep = var.repetitions[0]
        tau_hat = {}
        for name in learners:
            learner = fit_learner(ds, name, params.get(name, {}), combo, sampling)
            tau_hat[name] = reconstruct(learner, ds, label, rep, check_protocol(protocol)["conditioning"])
        return {
            "dataset": ds,
            "variation": label,
            "repetition": rep,
            "band": variation_band(ds, label, protocol),
            "tau_true": var.demo(rep).tau,
            "tau_hat": tau_hat,
        }
    return None


def _iter_local(tasks: Sequence[FitTask], datasets: Mapping[str, PairTaskDataset], workers: int):
    def data_for(task: FitTask) -> PairTaskDataset | None:
        return None if task.dataset_path else datasets[task.dataset_key]

    if workers == 1:
        for task in tasks:
            yield run_fit(task, data_for(task))
        return
    from joblib import Parallel, delayed

    jobs = (delayed(run_fit)(task, data_for(task)) for task in tasks)
    yield from Parallel(n_jobs=workers, return_as="generator_unordered", batch_size=1)(jobs)


def _iter_dask(tasks: Sequence[FitTask], datasets: Mapping[str, PairTaskDataset], address: str):
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise LearnerError("--dask: dask.distributed is not installed (pip install 'rhhi[dask]')") from exc
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise LearnerError(f"--dask {address}: cannot connect to the scheduler ({exc})") from exc
    try:
        # the datasets travel to the workers once each, not with every fit (no shared file system needed)
        scattered = {key: client.scatter(ds) for key, ds in datasets.items()}
        futures = [client.submit(run_fit, task, scattered[task.dataset_key], pure=False) for task in tasks]
        for future in as_completed(futures):
            yield future.result()
            future.release()
    finally:
        client.close()


def check_learners(
    learners: Sequence[str], params: Mapping[str, Mapping[str, Any]] | None
) -> dict[str, dict[str, Any]]:
    """Fail early, in one line, on an unknown learner or parameter: {learner: params} for every learner."""
    from learners.registry import available_learners, create_learner

    installed = available_learners()
    unknown = [name for name in learners if name not in installed]
    if unknown:
        raise PluginError(
            f"--learners: unknown learner(s) {', '.join(unknown)} (available: {', '.join(sorted(installed)) or 'none'})"
        )
    out = {name: dict((params or {}).get(name, {})) for name in learners}
    for name in learners:
        create_learner(name, **out[name])
    return out


def evaluate(
    datasets: Sequence[tuple[str, PairTaskDataset]],
    out_dir: str | Path,
    learners: Sequence[str] = DEFAULT_LEARNERS,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    seed: int = 0,
    workers: int = 1,
    dask_address: str | None = None,
    progress: bool = False,
    on_fit: Callable[[str], None] | None = None,
    protocol: Mapping[str, Any] | None = None,
    fit_records: dict[str, dict[str, Any]] | None = None,
    desc: str = "fits",
) -> list[dict[str, Any]]:
    """Run (or resume) the whole protocol; returns every result row, sorted. See the module docstring.

    datasets: (cache path, dataset) — with a cache path the workers load the dataset from it,
    else it is sent with each fit. on_fit(key) is called after each fit is recorded.
    protocol: the protocol options (PROTOCOL_DEFAULTS). fit_records: filled with {fit key: record}
    (the rows of fits.csv).
    """
    learners = list(learners)
    if workers < 1:
        raise LearnerError(f"--workers {workers}: expected a positive number of workers")
    params = check_learners(learners, params)
    if not datasets:
        raise DatasetError("evaluate: no datasets")
    sources: dict[str, str] = {}
    for _, ds in datasets:
        if ds.key in sources:
            raise DatasetError(
                f"{ds.source}: pair {ds.pair!r} task {ds.task!r} is also in {sources[ds.key]}; "
                f"one session file per pair and task"
            )
        sources[ds.key] = ds.source
    tasks = plan_fits(datasets, learners, params, seed, protocol=protocol)
    if not tasks:
        raise DatasetError(
            "evaluate: no fits to run (every pair-task has fewer than two usable variations differing in both factors)"
        )
    out_dir = Path(out_dir)
    done, fh = _open_partial(out_dir, _settings(tasks, learners, params, seed))
    todo = [t for t in tasks if t.key not in done]
    by_key = {ds.key: ds for _, ds in datasets}
    from learners.fitlog import FitProgress

    try:
        with FitProgress(len(tasks), len(tasks) - len(todo), desc=desc, enabled=progress) as bar:
            if todo:
                stream = _iter_dask(todo, by_key, dask_address) if dask_address else _iter_local(todo, by_key, workers)
                for key, rows, record in stream:
                    fh.write(json.dumps({"fit": key, "rows": rows, "info": record}) + "\n")
                    fh.flush()
                    os.fsync(fh.fileno())
                    done[key] = (rows, record)
                    bar.update(1)
                    if on_fit is not None:
                        on_fit(key)
    finally:
        fh.close()
    wanted = {t.key for t in tasks}
    if fit_records is not None:
        fit_records.update({key: info for key, (_, info) in done.items() if key in wanted})
    rows = [row for key, (fit_rows, _) in done.items() if key in wanted for row in fit_rows]
    return sort_rows(rows)


def sort_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: tuple(natural_key(r[c]) for c in KEY_COLUMNS))


def write_results(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """results.csv: the columns of COLUMNS, floats with 10 significant digits (identical across runs)."""
    import pandas as pd

    frame = pd.DataFrame(list(rows), columns=COLUMNS)
    path = Path(path)
    frame.to_csv(path, index=False, float_format=FLOAT_FORMAT)
    return path


# ---------------------------------------------------------------------- the command


def run_evaluate(
    sessions: str | Path,
    out: str | Path,
    learners: Sequence[str] = ("tpgmm", "lut"),
    params: Mapping[str, Mapping[str, Any]] | None = None,
    seed: int = 0,
    workers: int = 1,
    dask_address: str | None = None,
    pairs: Sequence[str] | None = None,
    progress: bool = True,
    datasets: Sequence[tuple[str, PairTaskDataset]] | None = None,
    protocol: Mapping[str, Any] | None = None,
    sensitivity: bool = False,
    sensitivity_k: Sequence[int | None] | None = None,
) -> dict[str, Any]:
    """Datasets (cached in out/datasets), the protocol (resumable), statistics, tables, figures, report.md.

    datasets: already built (cache path, dataset) pairs instead of reading `sessions`.
    protocol: the protocol options (PROTOCOL_DEFAULTS); sensitivity: also rerun the method
    comparison over the choices that matter (learners.sensitivity) into out/sensitivity/, with K
    among `sensitivity_k` (None = by BIC; default BIC, 3, 6).
    Returns {"results": DataFrame, "analysis": learners.stats.Analysis, "paths": {name: Path}, ...}.
    """
    import pandas as pd

    from learners.dataset import build_datasets, session_files
    from learners.report import (
        anova_wide,
        plot_outcomes,
        plot_reconstruction,
        posthoc_wide,
        summary_table,
        write_markdown,
    )
    from learners.stats import analyse

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if workers < 1:
        from learners.errors import LearnerError

        raise LearnerError(f"--workers {workers}: expected a positive number of workers")
    params = check_learners(learners, params)
    protocol = check_protocol(protocol)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if datasets is None:
        files = session_files(sessions)
        built = build_datasets(files, seed=seed, cache_dir=out / "datasets", workers=workers, progress=progress)
    else:
        built = list(datasets)
    if pairs:
        wanted = {str(p) for p in pairs}
        built = [(p, ds) for p, ds in built if ds.pair in wanted]
        if not built:
            from learners.errors import DatasetError

            raise DatasetError(f"--pairs {','.join(pairs)}: no session of these pairs in {sessions}")
    timings["datasets_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    records: dict[str, dict[str, Any]] = {}
    rows = evaluate(
        built, out, learners, params, seed, workers, dask_address, progress, protocol=protocol, fit_records=records
    )
    timings["fits_s"] = time.perf_counter() - t1
    n_fits = len({(r["pair"], r["task"], r["method"], r["combination"], r["sampling"]) for r in rows})
    from learners.fitlog import write_fits

    paths: dict[str, Path] = {"results": write_results(rows, out / "results.csv")}
    paths["fits"] = write_fits(records, out / "fits.csv")
    results = pd.read_csv(paths["results"])
    results["pair"] = results["pair"].astype(str)
    ds_list = [ds for _, ds in built]
    therapist = pd.DataFrame(therapist_reference(ds_list))
    therapist.to_csv(out / "therapist.csv", index=False, float_format="%.10g")
    paths["therapist"] = out / "therapist.csv"
    analysis = analyse(results)
    anova, posthoc = anova_wide(analysis.anova), posthoc_wide(analysis.posthoc)
    summary = summary_table(results, therapist)
    for name, frame in (
        ("summary", summary),
        ("anova", anova),
        ("posthoc", posthoc),
        ("anova_long", analysis.anova),
        ("posthoc_long", analysis.posthoc),
        ("normality", analysis.normality),
        ("excluded", analysis.excluded),
    ):
        frame.to_csv(out / f"{name}.csv", index=False, float_format="%.10g")
        paths[name] = out / f"{name}.csv"
    example = reconstruction_example(ds_list, learners, params, seed, protocol)
    if example is not None:
        paths["reconstruction"] = plot_reconstruction(example, out / "reconstruction.png")
    paths["outcomes"] = plot_outcomes(results, therapist, out / "outcomes.png")
    sens = None
    if sensitivity:
        from learners.sensitivity import DEFAULT_K_CHOICES, run_sensitivity

        t2 = time.perf_counter()
        ks = DEFAULT_K_CHOICES if sensitivity_k is None else tuple(sensitivity_k)
        sens = run_sensitivity(
            built, out, learners, params, seed, workers, dask_address, progress, protocol, results, ks
        )
        paths["sensitivity"] = sens["path"]
        timings["sensitivity_s"] = time.perf_counter() - t2
    timings["total_s"] = time.perf_counter() - t0
    info = {
        "learners": list(learners),
        "params": params,
        "seed": seed,
        "workers": workers,
        "dask": dask_address,
        "n_fits": n_fits,
        "timings": timings,
        "protocol": protocol,
    }
    paths["report"] = write_markdown(
        out / "report.md", ds_list, results, analysis, anova, posthoc, summary, example, info
    )
    from learners.fitlog import append_report_sections

    append_report_sections(paths["report"], records, info, sens)
    section = write_ground_truth(out, ds_list, results)  # empty without ground truth
    if section:
        with open(paths["report"], "a", encoding="utf-8") as fh:
            fh.write("\n" + section)
        paths["chain_error"] = out / "chain_error.csv"
    return {
        "results": results,
        "analysis": analysis,
        "anova": anova,
        "posthoc": posthoc,
        "summary": summary,
        "paths": paths,
        "n_fits": n_fits,
        "timings": timings,
        "datasets": ds_list,
        "fits": records,
        "sensitivity": sens,
    }


__all__ = [
    "COLUMNS",
    "DEFAULT_LEARNERS",
    "FitTask",
    "check_learners",
    "evaluate",
    "fit_learner",
    "reconstruction_example",
    "run_evaluate",
    "plan_fits",
    "read_partial",
    "reconstruct",
    "run_fit",
    "therapist_reference",
    "write_results",
]
