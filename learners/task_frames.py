"""Per-variation task frames kept in a model's provenance, so the daemon can condition a loaded model by variation.

A model file's provenance (learners.base) may hold, under ``task_frames``, the
mean task frames of each variation the model was trained on::

    "task_frames": {"<variation label>": {"q": [[...10...], ...P rows], "qdot": [[...]]}, ...}

q in rad, q̇ in rad/s, one row per task point, in task-point order. `rhhi
train` (and anyone fitting a model for the daemon) calls
`store_task_frames(learner, demos)` before saving; the daemon's predictor
reads them back with `stored_task_frames(provenance)` on each trial.start.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from learners.base import N_DOF, Demonstration, Learner, TaskFrames
from learners.errors import DemonstrationError, ModelFileError

PROVENANCE_KEY = "task_frames"


def task_frames_by_variation(demos: Sequence[Demonstration]) -> dict[str, TaskFrames]:
    """The mean task frames (TaskFrames.mean_of) of each variation's demonstrations, by variation label."""
    by_variation: dict[str, list[Demonstration]] = {}
    for demo in demos:
        by_variation.setdefault(str(demo.variation), []).append(demo)
    return {label: TaskFrames.mean_of(group) for label, group in sorted(by_variation.items())}


def frames_to_json(frames: TaskFrames) -> dict[str, list[list[float]]]:
    """{"q": (P, 10) as lists, "qdot": (P, 10) as lists}: JSON-ready."""
    return {"q": frames.q.tolist(), "qdot": frames.qdot.tolist()}


def frames_from_json(value: Any, where: str = "task frames") -> TaskFrames:
    """TaskFrames from {"q": [[...]], "qdot": [[...]]}; raises DemonstrationError naming `where` and the field."""
    if not isinstance(value, Mapping):
        raise DemonstrationError(f"{where}: expected an object with q and qdot, got {type(value).__name__}")
    arrays = {}
    for key in ("q", "qdot"):
        if key not in value:
            raise DemonstrationError(f"{where}: {key}: missing")
        try:
            arr = np.asarray(value[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise DemonstrationError(f"{where}: {key}: expected a list of rows of {N_DOF} numbers") from None
        if arr.ndim != 2 or arr.shape[1] != N_DOF or arr.shape[0] == 0:
            raise DemonstrationError(f"{where}: {key}: expected shape (P >= 1, {N_DOF}), got {arr.shape}")
        arrays[key] = arr
    if arrays["q"].shape != arrays["qdot"].shape:
        raise DemonstrationError(f"{where}: q has {arrays['q'].shape[0]} task points, qdot {arrays['qdot'].shape[0]}")
    try:
        return TaskFrames(q=arrays["q"], qdot=arrays["qdot"])
    except DemonstrationError as exc:
        raise DemonstrationError(f"{where}: {exc}") from None


def store_task_frames(learner: Learner, demos: Sequence[Demonstration]) -> dict[str, Any]:
    """Put each training variation's mean task frames into learner.provenance; returns the stored mapping."""
    stored = {label: frames_to_json(f) for label, f in task_frames_by_variation(demos).items()}
    learner.provenance = {**learner.provenance, PROVENANCE_KEY: stored}
    return stored


def stored_task_frames(provenance: Mapping[str, Any], where: str = "model provenance") -> dict[str, TaskFrames]:
    """The per-variation task frames of a provenance ({} when it has none); raises ModelFileError when malformed."""
    raw = provenance.get(PROVENANCE_KEY)
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise ModelFileError(
            f"{where}: {PROVENANCE_KEY}: expected an object keyed by variation, got {type(raw).__name__}"
        )
    out: dict[str, TaskFrames] = {}
    for label, value in raw.items():
        try:
            out[str(label)] = frames_from_json(value, f"{where}: {PROVENANCE_KEY}[{label!r}]")
        except DemonstrationError as exc:
            raise ModelFileError(str(exc)) from None
    return out


__all__ = [
    "PROVENANCE_KEY",
    "frames_from_json",
    "frames_to_json",
    "store_task_frames",
    "stored_task_frames",
    "task_frames_by_variation",
]
