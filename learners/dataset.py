"""Session files to the study's datasets: per pair and task, processed, segmented and DTW-aligned demonstrations.

Steps, per session file (one pair and task; paper, section 3):

1. **Trials** as ``daq.recording.read_session`` splits them by the recorded
   ``trial.start`` / ``trial.stop`` events, with their task-point marks.
2. **Off-line processing**, zero-phase (``daq.processing``): when the session
   holds the raw device topics (MVN pose, RFT80 wrenches, IMU orientations)
   *and* an attached calibration (cuff masses, centres of mass, offsets,
   mounts), each trial is reprocessed from them, resampled onto the trial's
   100 Hz grid, with the variation's recorded bias capture
   (``daq.processing.process_offline``: 10 Hz on q and wrenches, cuff gravity,
   bias, forward-difference q̇ then 1.5 Hz, τ = Σ Jᵀw). Otherwise (no raw
   topics, or no calibration to remove the cuffs' weight with) the recorded
   ``/interaction`` is used: q and τ through the same 10 Hz zero-phase
   low-pass, q̇ by forward difference of the filtered q then 1.5 Hz — and the
   dataset's ``notes`` say so.
3. **Segmentation** at the marked task points: the demonstration runs from
   the first task point's sub-movement onset to the trial's end; task points
   are ordered by the task-point index each mark named.
4. **Alignment** (``learners.alignment``): within each variation, every
   repetition is aligned by DTW on the joint kinematics to a reference
   repetition drawn at random under ``seed``; q, q̇ and τ are taken along the
   warping path, so every aligned repetition has the reference's J_ζ samples,
   and time is normalised to [0, 1] (t = j / (J_ζ − 1)) for every variation.
5. **Task frames**: the aligned kinematics at each trial's task points
   (``TaskFrames.from_demonstration``; a variation's are ``mean_of`` its trials).

A trial is unusable when it has fewer samples than ``MIN_SAMPLES``, missing
or repeated task points, or non-finite values; a variation with fewer than
``MIN_REPETITIONS`` (4) usable trials is excluded with the reason recorded.

Datasets are cached as ``.npz`` (numeric arrays only, read with
``allow_pickle=False``) plus a JSON member ``__dataset__`` with the labels,
levels, notes and exclusions — see ``PairTaskDataset.save``.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from daq.events import EVENT_BIAS_CAPTURE, EVENT_TRIAL_START
from daq.rotations import quat_to_matrix
from learners.alignment import align_repetitions, aligned_task_points
from learners.base import N_DOF, Demonstration, TaskFrames
from learners.errors import DatasetError, DemonstrationError
from learners.metrics import TherapistBand, therapist_band

MIN_REPETITIONS = 4
MIN_SAMPLES = 10
RATE_HZ = 100.0
DATASET_FORMAT = "rhhi-dataset"
DATASET_FORMAT_VERSION = 1
_META = "__dataset__"
PROCESSING_RAW = "raw device topics, zero-phase (daq.processing.process_offline) with the attached calibration"
PROCESSING_INTERACTION = "recorded /interaction, zero-phase filtered (q, tau 10 Hz; qdot forward difference, 1.5 Hz)"


@dataclass(frozen=True)
class VariationData:
    """One variation's aligned repetitions.

    label: the recorded variation label; levels: (level of factor 1, level of factor 2);
    reference: the repetition number every other one is aligned to;
    demos: the aligned Demonstrations (t in [0, 1], all J_ζ samples), by repetition;
    tau_true: where the session has ground truth (simulated), the true therapist torque of each
    demo, processed by the same filter and taken along the same warping path.
    """

    label: str
    levels: tuple[str, str]
    reference: int
    demos: tuple[Demonstration, ...]
    tau_true: tuple[np.ndarray, ...] | None = None  # (J_ζ, 10) per demo: the ground truth, same filters and path

    @property
    def repetitions(self) -> list[int]:
        return [d.repetition for d in self.demos]

    def demo(self, repetition: int) -> Demonstration:
        for d in self.demos:
            if d.repetition == repetition:
                return d
        raise DatasetError(f"variation {self.label!r}: no repetition {repetition} (have {self.repetitions})")

    def truth(self, repetition: int) -> np.ndarray | None:
        """The processed, aligned ground truth (J_ζ, 10) of a repetition, or None without ground truth."""
        if self.tau_true is None:
            return None
        for d, truth in zip(self.demos, self.tau_true, strict=True):
            if d.repetition == repetition:
                return truth
        raise DatasetError(f"variation {self.label!r}: no repetition {repetition} (have {self.repetitions})")

    def band(self) -> TherapistBand:
        """The therapist's variability over the aligned repetitions (learners.metrics)."""
        return therapist_band(np.stack([d.tau for d in self.demos]))

    def frames(self) -> TaskFrames:
        """The variation's task frames: the mean over its repetitions of the kinematics at the task points."""
        return TaskFrames.mean_of(self.demos)


@dataclass
class PairTaskDataset:
    """The aligned demonstrations of one pair and task, the variation levels, the exclusions.

    factors: the names of the two variation factors; variations: {label: VariationData} of the
    usable variations; excluded: {label: reason}; notes: processing notes (fallbacks, dropped trials).
    """

    pair: str
    persona: str
    task: str
    source: str
    factors: tuple[str, str]
    variations: dict[str, VariationData]
    excluded: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    processing: str = ""

    @property
    def key(self) -> str:
        return f"{self.pair}/{self.task}"

    @property
    def chain(self) -> str:
        """ "raw" (reprocessed from the device topics with the calibration) or "interaction" (the fallback)."""
        return "interaction" if self.processing == PROCESSING_INTERACTION else "raw"

    @property
    def has_ground_truth(self) -> bool:
        return bool(self.variations) and all(v.tau_true is not None for v in self.variations.values())

    def levels(self) -> dict[str, tuple[str, str]]:
        return {label: v.levels for label, v in self.variations.items()}

    def repetitions(self) -> dict[str, list[int]]:
        return {label: v.repetitions for label, v in self.variations.items()}

    # ------------------------------------------------------------------ cache files

    def save(self, path: str | Path) -> Path:
        """Write the dataset to `path` (.npz): per demo q, qdot, tau, task_points; JSON for the rest."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {}
        variations = []
        for v_index, (label, var) in enumerate(sorted(self.variations.items())):
            reps = []
            for k, demo in enumerate(var.demos):
                prefix = f"v{v_index}_r{demo.repetition}"
                arrays[f"{prefix}_q"] = demo.q
                arrays[f"{prefix}_qdot"] = demo.qdot
                arrays[f"{prefix}_tau"] = demo.tau
                arrays[f"{prefix}_tp"] = demo.task_points
                if var.tau_true is not None:
                    arrays[f"{prefix}_tau_true"] = var.tau_true[k]
                reps.append({"repetition": demo.repetition, "prefix": prefix, "meta": dict(demo.meta)})
            variations.append(
                {"label": label, "levels": list(var.levels), "reference": var.reference, "repetitions": reps}
            )
        meta = {
            "format": DATASET_FORMAT,
            "format_version": DATASET_FORMAT_VERSION,
            "pair": self.pair,
            "persona": self.persona,
            "task": self.task,
            "source": self.source,
            "factors": list(self.factors),
            "variations": variations,
            "excluded": self.excluded,
            "notes": self.notes,
            "processing": self.processing,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            # numpy declares savez(*args, allow_pickle: bool, **kwds): mypy matches the arrays against allow_pickle too
            np.savez(fh, **{_META: np.array(json.dumps(meta))}, **arrays)  # type: ignore[arg-type]
        tmp.replace(path)  # a killed run never leaves a half-written cache file
        return path

    @classmethod
    def load(cls, path: str | Path) -> PairTaskDataset:
        """Read a dataset written by `save`; DatasetError naming the file on anything else."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                members = {k: npz[k] for k in npz.files}
            meta = json.loads(str(members.pop(_META)))
            if meta.get("format") != DATASET_FORMAT or meta.get("format_version") != DATASET_FORMAT_VERSION:
                raise DatasetError(f"{path}: format: expected {DATASET_FORMAT} version {DATASET_FORMAT_VERSION}")
            variations = {}
            for v in meta["variations"]:
                n_rep = None
                demos = []
                truths: list[np.ndarray | None] = []
                for r in v["repetitions"]:
                    p = r["prefix"]
                    q = members[f"{p}_q"]
                    n_rep = q.shape[0]
                    demos.append(
                        Demonstration(
                            t=_unit_time(n_rep),
                            q=q,
                            qdot=members[f"{p}_qdot"],
                            tau=members[f"{p}_tau"],
                            task_points=members[f"{p}_tp"],
                            variation=v["label"],
                            repetition=int(r["repetition"]),
                            meta=r.get("meta", {}),
                        )
                    )
                    truths.append(members.get(f"{p}_tau_true"))
                complete = bool(truths) and all(x is not None for x in truths)
                truth = tuple(x for x in truths if x is not None) if complete else None
                variations[v["label"]] = VariationData(
                    v["label"], tuple(v["levels"]), int(v["reference"]), tuple(demos), truth
                )
        except DatasetError:
            raise
        except (OSError, ValueError, KeyError, TypeError, DemonstrationError) as exc:
            raise DatasetError(f"{path}: not a readable dataset cache ({type(exc).__name__}: {exc})") from exc
        return cls(
            pair=meta["pair"],
            persona=meta["persona"],
            task=meta["task"],
            source=meta["source"],
            factors=tuple(meta["factors"]),
            variations=variations,
            excluded=dict(meta["excluded"]),
            notes=list(meta["notes"]),
            processing=meta.get("processing", ""),
        )


def _unit_time(n: int) -> np.ndarray:
    return np.linspace(0.0, 1.0, n)


def stable_seed(*parts: Any) -> int:
    """A seed derived from labels (CRC-32 of their text), the same in every process and Python run."""
    return zlib.crc32("\x1f".join(str(p) for p in parts).encode("utf-8"))


# ---------------------------------------------------------------------- processing


@dataclass(frozen=True)
class SegmentedTrial:
    """One trial after off-line processing and segmentation. q, qdot, tau: (K, 10); task_points: (P,)."""

    variation: str
    repetition: int
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    task_points: np.ndarray
    meta: Mapping[str, Any]
    tau_true: np.ndarray | None = None  # (K, 10) the ground truth, filtered as tau


def filter_true_torque(tau_true: np.ndarray, rate_hz: float = RATE_HZ) -> np.ndarray:
    """The ground truth (N, 10) through the filter the measured τ goes through: zero-phase at the wrench cut-off."""
    from daq.processing import ProcessingSettings, zero_phase_lowpass

    s = ProcessingSettings(rate_hz=rate_hz)
    return zero_phase_lowpass(tau_true, s.order, s.wrench_cutoff_hz, s.rate_hz)


def filter_interaction(q: np.ndarray, tau: np.ndarray, rate_hz: float = RATE_HZ) -> tuple[np.ndarray, ...]:
    """The off-line chain on recorded q, τ (N, 10): zero-phase 10 Hz on both, q̇ = forward difference, 1.5 Hz."""
    from daq.processing import ProcessingSettings, forward_difference, zero_phase_lowpass

    s = ProcessingSettings(rate_hz=rate_hz)
    qf = zero_phase_lowpass(q, s.order, s.q_cutoff_hz, s.rate_hz)
    tauf = zero_phase_lowpass(tau, s.order, s.wrench_cutoff_hz, s.rate_hz)
    qdot = zero_phase_lowpass(forward_difference(qf, 1.0 / s.rate_hz), s.order, s.qdot_cutoff_hz, s.rate_hz)
    return qf, qdot, tauf


def _interp_columns(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linear interpolation of x (M, ...) sampled at t (M,) onto t_new (N,), per column; holds the ends."""
    flat = x.reshape(x.shape[0], -1)
    out = np.stack([np.interp(t_new, t, flat[:, c]) for c in range(flat.shape[1])], axis=1)
    return out.reshape((t_new.shape[0],) + x.shape[1:])


class RawReprocessor:
    """Reprocess trials from a session's raw device topics with its attached calibration (state: body model)."""

    def __init__(self, session: Any) -> None:
        from daq.body import UpperBodyModel
        from daq.calibration_file import loads_calibration
        from daq.processing import Compensation
        from daq.samples import SENSOR_NAMES

        self.session = session
        text = session.calibration_toml
        calibration = loads_calibration(text.encode("utf-8"), f"{session.path}: calibration.toml")
        subject = session.metadata.get("subject", {})
        try:
            height, mass = float(subject["height_m"]), float(subject["mass_kg"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{session.path}: metadata subject.height_m/mass_kg: expected numbers") from exc
        self.sensors = tuple(SENSOR_NAMES)
        self.body = UpperBodyModel.from_anthropometrics(height, mass, calibration.sensor_mounts())
        self.calibration = calibration
        self.compensation = Compensation.from_calibration(calibration, self.sensors, biases=False)
        self.biases: dict[str, np.ndarray] = {}
        for event in session.events:  # the last capture before a variation's trials is the one in force
            if event.kind == EVENT_BIAS_CAPTURE and "bias" in event.fields:
                self.biases[str(event.fields.get("variation"))] = np.asarray(event.fields["bias"], dtype=float)

    def process(self, trial: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, τ) (N, 10) of a trial from the raw topics resampled onto its grid (trial.t_ns)."""
        from daq.body import q_from_mvn_segments
        from daq.processing import process_offline

        s = self.session
        t = trial.t_ns.astype(np.float64)
        pose = s.pose
        # a row whose segments never arrived (only the joint-angle datagram of that sample) is NaN: skip it
        good = np.all(np.isfinite(pose["quaternions"]), axis=(1, 2))
        if np.count_nonzero(good) < 2:
            raise DatasetError(f"{s.path}: /xsens/mvn/pose: fewer than 2 samples with every segment's quaternion")
        seg_t = pose["t_ns"][good].astype(np.float64)
        seg_q = pose["quaternions"][good]
        quats = {}
        for k, sid in enumerate(pose["segment_ids"].tolist()):
            quats[int(sid)] = _interp_columns(t, seg_t, seg_q[:, k])
        q_raw = np.asarray(q_from_mvn_segments(quats)).reshape(-1, N_DOF)
        wrenches = np.stack(
            [_interp_columns(t, s.wrench[n]["t_ns"].astype(np.float64), s.wrench[n]["wrench"]) for n in self.sensors],
            axis=1,
        )
        # linearly interpolated quaternions are no longer unit: re-normalised before the conversion
        imu_quats = [
            _interp_columns(t, s.imu[n]["t_ns"].astype(np.float64), s.imu[n]["quaternion"]) for n in self.sensors
        ]
        rotations = np.stack([quat_to_matrix(qn, normalise=True) for qn in imu_quats], axis=1)
        bias = self.biases.get(str(trial.variation))
        out = process_offline(self.body, q_raw, wrenches, rotations, bias, self.compensation)
        return out.q, out.qdot, out.tau


def has_raw_topics(session: Any) -> bool:
    sensors = ("clavicle", "upper_arm", "forearm")
    return session.pose is not None and all(s in session.wrench and s in session.imu for s in sensors)


def process_session_trials(session: Any, notes: list[str]) -> list[SegmentedTrial | tuple[Any, str]]:
    """Every trial processed and segmented, or (trial, reason) where it is unusable."""
    use_raw = has_raw_topics(session) and session.calibration_toml is not None
    raw = RawReprocessor(session) if use_raw else None
    if not use_raw:
        why = "no raw device topics" if not has_raw_topics(session) else "no attached calibration"
        notes.append(f"{Path(session.path).name}: {why}; processed the recorded /interaction instead")
    out: list[SegmentedTrial | tuple[Any, str]] = []
    for trial in session.trials:
        where = f"trial {trial.index} (repetition {trial.repetition})"
        n = trial.t_ns.shape[0]
        if n < MIN_SAMPLES:
            out.append((trial, f"{where}: {n} samples, fewer than {MIN_SAMPLES}"))
            continue
        if raw is not None:
            q, qdot, tau = raw.process(trial)
        else:
            if not (np.all(np.isfinite(trial.q)) and np.all(np.isfinite(trial.tau))):
                out.append((trial, f"{where}: non-finite q or tau"))
                continue
            q, qdot, tau = filter_interaction(trial.q, trial.tau)
        ids = trial.task_point_ids
        if ids.size == 0:
            out.append((trial, f"{where}: no task-point marks"))
            continue
        if len(set(ids.tolist())) != ids.size:
            out.append((trial, f"{where}: task point marked twice ({ids.tolist()})"))
            continue
        order = np.argsort(ids, kind="stable")
        tps = trial.task_points[order]
        if np.any(np.diff(tps) < 0):
            out.append((trial, f"{where}: task points out of order ({tps.tolist()})"))
            continue
        first = int(tps[0])
        if n - first < MIN_SAMPLES:
            out.append((trial, f"{where}: {n - first} samples after the first task point"))
            continue
        seg = slice(first, n)
        if not (np.all(np.isfinite(q[seg])) and np.all(np.isfinite(qdot[seg])) and np.all(np.isfinite(tau[seg]))):
            out.append((trial, f"{where}: non-finite values after processing"))
            continue
        truth = trial.tau_true
        tau_true = None
        if truth is not None and truth.shape == tau.shape and np.all(np.isfinite(truth)):
            tau_true = filter_true_torque(truth)[seg]
        out.append(
            SegmentedTrial(
                variation=str(trial.variation),
                repetition=int(trial.repetition or 0),
                q=q[seg],
                qdot=qdot[seg],
                tau=tau[seg],
                task_points=(tps - first).astype(np.int64),
                meta={"session": str(session.path), "trial": int(trial.index), "ids": ids[order].tolist()},
                tau_true=tau_true,
            )
        )
    return out


# ---------------------------------------------------------------------- alignment


def align_variation(
    trials: Sequence[SegmentedTrial], label: str, levels: tuple[str, str], seed: int, *salt: Any
) -> VariationData:
    """DTW-align a variation's trials to one drawn at random (under seed and salt); [0, 1] time."""
    trials = sorted(trials, key=lambda tr: tr.repetition)
    rng = np.random.default_rng([seed, stable_seed(*salt, label)])
    ref = int(rng.integers(len(trials)))
    maps = align_repetitions([tr.q for tr in trials], ref)
    n = trials[ref].q.shape[0]
    demos = []
    with_truth = all(tr.tau_true is not None for tr in trials)
    truths = []
    for tr, index in zip(trials, maps, strict=True):
        if with_truth:
            truths.append(tr.tau_true[index])  # type: ignore[index]
        demos.append(
            Demonstration(
                t=_unit_time(n),
                q=tr.q[index],
                qdot=tr.qdot[index],
                tau=tr.tau[index],
                task_points=aligned_task_points(index, tr.task_points),
                variation=label,
                repetition=tr.repetition,
                meta={**tr.meta, "samples": int(tr.q.shape[0])},
            )
        )
    return VariationData(
        label=label,
        levels=levels,
        reference=trials[ref].repetition,
        demos=tuple(demos),
        tau_true=tuple(truths) if with_truth else None,
    )


def _variation_levels(session: Any, require: bool = True) -> tuple[tuple[str, str], dict[str, tuple[str, str]]]:
    """The two factor names and {label: levels}, from the metadata ("variations") or the trial.start events.

    require False: a session without levels gets one factor "variation" whose level is the label (training
    needs no levels; the evaluation's splits do)."""
    by_label: dict[str, dict[str, Any]] = {}
    for event in session.events:
        if event.kind == EVENT_TRIAL_START and isinstance(event.fields.get("levels"), Mapping):
            by_label.setdefault(str(event.fields.get("variation")), dict(event.fields["levels"]))
    if not by_label:
        for value in (session.metadata.get("variations") or {}).values():
            if isinstance(value, Mapping):
                by_label.setdefault("/".join(str(v) for v in value.values()), dict(value))
    if not by_label:  # labels "a/b" carry their levels themselves
        for trial in session.trials:
            parts = str(trial.variation).split("/")
            if len(parts) == 2:
                by_label[str(trial.variation)] = {"factor1": parts[0], "factor2": parts[1]}
    factors = None
    levels: dict[str, tuple[str, str]] = {}
    for label, lv in by_label.items():
        if len(lv) != 2:
            raise DatasetError(f"{session.path}: variation {label!r}: expected two factor levels, got {lv!r}")
        first, second = lv  # the two factor names
        names = (first, second)
        factors = factors or names
        if names != factors:
            raise DatasetError(f"{session.path}: variation {label!r}: factors {names}, others have {factors}")
        levels[label] = (str(lv[names[0]]), str(lv[names[1]]))
    if factors is None and not require:
        return ("variation", ""), {str(t.variation): (str(t.variation), "") for t in session.trials}
    if factors is None:
        raise DatasetError(
            f"{session.path}: no variation levels (trial.start 'levels', metadata 'variations', "
            f"or labels 'level1/level2')"
        )
    return factors, levels


def dataset_from_session(
    session: Any, seed: int = 0, min_repetitions: int = MIN_REPETITIONS, require_levels: bool = True
) -> PairTaskDataset:
    """The aligned dataset of one session (a daq.recording.Session, or anything with its attributes).

    The one road from a session to demonstrations (rhhi train, rhhi evaluate, rhhi demo, rhhi dataset,
    the benchmarks). min_repetitions: a variation with fewer usable trials is excluded (the protocol's 4;
    training takes 1); require_levels: refuse a session without variation levels (training does not)."""
    meta = session.metadata
    pair, persona, task = str(meta.get("pair", "")), str(meta.get("persona", "")), str(meta.get("task", ""))
    if not pair or not task:
        raise DatasetError(f"{session.path}: metadata pair/task: missing (expected the session's pair and task)")
    factors, levels = _variation_levels(session, require_levels)
    notes: list[str] = []
    processed = process_session_trials(session, notes)
    by_var: dict[str, list[SegmentedTrial]] = {}
    dropped: dict[str, list[str]] = {}
    for item in processed:
        if isinstance(item, SegmentedTrial):
            by_var.setdefault(item.variation, []).append(item)
        else:
            trial, reason = item
            dropped.setdefault(str(trial.variation), []).append(reason)
            notes.append(f"variation {trial.variation!r}: dropped {reason}")
    # keep only trials with the variation's usual number of task points
    n_tp_all = [tr.task_points.size for trs in by_var.values() for tr in trs]
    n_tp = max(set(n_tp_all), key=n_tp_all.count) if n_tp_all else 0
    variations: dict[str, VariationData] = {}
    excluded: dict[str, str] = {}
    for label in sorted(set(levels) | set(by_var) | set(dropped)):
        trials = []
        for tr in by_var.get(label, []):
            if tr.task_points.size != n_tp:
                reason = f"repetition {tr.repetition}: {tr.task_points.size} task points, the task has {n_tp}"
                dropped.setdefault(label, []).append(reason)
                notes.append(f"variation {label!r}: dropped {reason}")
            else:
                trials.append(tr)
        reps = [tr.repetition for tr in trials]
        if len(set(reps)) != len(reps):
            excluded[label] = f"repeated repetition numbers {sorted(reps)}"
            continue
        if label not in levels:
            excluded[label] = "no factor levels recorded for this variation"
            continue
        if len(trials) < max(1, min_repetitions):
            why = "; ".join(dropped.get(label, [])) or "not recorded"
            excluded[label] = f"{len(trials)} usable trial(s), the protocol needs {min_repetitions} (dropped: {why})"
            continue
        variations[label] = align_variation(trials, label, levels[label], seed, pair, task)
    return PairTaskDataset(
        pair=pair,
        persona=persona,
        task=task,
        source=str(session.path),
        factors=factors,
        variations=variations,
        excluded=excluded,
        notes=notes,
        processing=PROCESSING_RAW
        if not any("recorded /interaction instead" in n for n in notes)
        else PROCESSING_INTERACTION,
    )


def dataset_from_file(
    path: str | Path, seed: int = 0, min_repetitions: int = MIN_REPETITIONS, require_levels: bool = True
) -> PairTaskDataset:
    """Read a session file and build its dataset. The raw topics are read only when a calibration is attached."""
    from daq.recording import read_session

    session = read_session(path, raw=False)
    raw_counted = any(topic.startswith("/rft/") for topic, n in session.message_counts.items() if n)
    if session.calibration_toml is not None and raw_counted:
        session = read_session(path, raw=True)
    return dataset_from_session(session, seed, min_repetitions, require_levels)


def session_files(root: str | Path) -> list[Path]:
    """The .mcap files under `root` (recursively), sorted; DatasetError when there are none."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise DatasetError(f"{root}: no such directory of session files")
    files = sorted(root.rglob("*.mcap"))
    if not files:
        raise DatasetError(f"{root}: no .mcap session files in this directory")
    return files


def cache_name(path: str | Path, seed: int) -> str:
    p = Path(path)
    stat = p.stat()
    return f"{p.stem}-{stable_seed(p.resolve(), stat.st_size, stat.st_mtime_ns, seed):08x}.npz"


def _build_cached(path: str, seed: int, cache_dir: str | None) -> tuple[str, PairTaskDataset]:
    if cache_dir is not None:
        cached = Path(cache_dir) / cache_name(path, seed)
        if cached.exists():
            return str(cached), PairTaskDataset.load(cached)
    ds = dataset_from_file(path, seed)
    if cache_dir is None:
        return "", ds
    return str(ds.save(Path(cache_dir) / cache_name(path, seed))), ds


def build_datasets(
    paths: Sequence[str | Path],
    seed: int = 0,
    cache_dir: str | Path | None = None,
    workers: int = 1,
    progress: bool = False,
) -> list[tuple[str, PairTaskDataset]]:
    """Datasets of many session files, (cache path, dataset) in the order given; cached, in parallel.

    A cached dataset (same file path, size, mtime and seed) is loaded instead of rebuilt.
    """
    from joblib import Parallel, delayed
    from tqdm import tqdm

    cache = None if cache_dir is None else str(cache_dir)
    if cache is not None:
        Path(cache).mkdir(parents=True, exist_ok=True)
    jobs = [delayed(_build_cached)(str(p), seed, cache) for p in paths]
    with tqdm(total=len(jobs), desc="datasets", unit="session", disable=not progress) as bar:
        out = []
        for item in Parallel(n_jobs=workers, return_as="generator")(jobs):
            out.append(item)
            bar.update(1)
    return out


__all__ = [
    "MIN_REPETITIONS",
    "PairTaskDataset",
    "SegmentedTrial",
    "VariationData",
    "align_variation",
    "build_datasets",
    "dataset_from_file",
    "dataset_from_session",
    "filter_interaction",
    "filter_true_torque",
    "process_session_trials",
    "session_files",
    "stable_seed",
]
