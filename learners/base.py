"""The learner contract: demonstrations, task frames, learners, reproducers, model files.

A learner is fit on demonstrations of one therapist-patient-task, conditioned on
the task frames of the variation to reproduce (``reproduce``), and then predicts
the therapist's joint torques from the patient's kinematics: in batch over a
trial (``Reproducer.predict``) or one sample at a time on-line
(``Reproducer.step``).

Model file format (``Learner.save`` / ``learners.registry.load_model``): one
``.npz`` archive written with ``numpy.savez`` and read with
``allow_pickle=False``. The member ``__rhhi_meta__`` is a 0-d unicode array
holding a JSON object::

    {"format": "rhhi-model", "format_version": 1,
     "learner": "<registry name>", "learner_version": "<class version>",
     "params": {...constructor parameters...},
     "provenance": {...sessions, pair, task, variations...},
     "arrays": {"<name>": [shape...], ...}}

Every other member is a numeric array of the learner's fitted state, named as
in ``arrays``. A model file cannot run code when loaded.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from daq.output import atomic_output
from learners.errors import DemonstrationError, ModelFileError, NotFittedError

N_DOF = 10
MODEL_FORMAT = "rhhi-model"
MODEL_FORMAT_VERSION = 1
META_KEY = "__rhhi_meta__"


def _as_matrix(name: str, value: Any, n_rows: int | None, n_cols: int = N_DOF) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DemonstrationError(f"{name}: expected a numeric array, got {type(value).__name__}") from exc
    if arr.ndim != 2 or arr.shape[1] != n_cols or (n_rows is not None and arr.shape[0] != n_rows):
        rows = "N" if n_rows is None else str(n_rows)
        raise DemonstrationError(f"{name}: expected shape ({rows}, {n_cols}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DemonstrationError(f"{name}: contains NaN or infinite values")
    return arr


def check_kinematics(q: Any, qdot: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate a batch of inputs: q, qdot (N, 10) finite float64. Raises DemonstrationError."""
    q_arr = _as_matrix("q", q, None)
    qdot_arr = _as_matrix("qdot", qdot, q_arr.shape[0])
    return q_arr, qdot_arr


def check_sample(q: Any, qdot: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate one on-line input: q, qdot (10,) finite float64. Raises DemonstrationError."""
    q_arr = np.asarray(q, dtype=np.float64)
    qdot_arr = np.asarray(qdot, dtype=np.float64)
    if q_arr.shape != (N_DOF,) or qdot_arr.shape != (N_DOF,):
        raise DemonstrationError(
            f"step: expected q and qdot of shape ({N_DOF},), got {q_arr.shape} and {qdot_arr.shape}"
        )
    if not (np.all(np.isfinite(q_arr)) and np.all(np.isfinite(qdot_arr))):
        raise DemonstrationError("step: q or qdot contains NaN or infinite values")
    return q_arr, qdot_arr


@dataclass(frozen=True)
class Demonstration:
    """One trial of a therapist-patient-task.

    t: (J,) seconds (or normalised [0, 1] time); q: (J, 10) rad; qdot: (J, 10) rad/s;
    tau: (J, 10) N·m; task_points: (P,) sample indices into the trial, increasing;
    variation: the variation's label (e.g. "far/internal"); repetition: 1-based.
    """

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    task_points: np.ndarray
    variation: str = ""
    repetition: int = 0
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        q = _as_matrix("q", self.q, None)
        n = q.shape[0]
        if n < 2:
            raise DemonstrationError(f"q: a demonstration needs at least 2 samples, got {n}")
        t = np.asarray(self.t, dtype=np.float64)
        if t.shape != (n,) or not np.all(np.isfinite(t)):
            raise DemonstrationError(f"t: expected a finite array of shape ({n},), got {t.shape}")
        tp = np.asarray(self.task_points)
        if tp.ndim != 1 or tp.size == 0 or not np.issubdtype(tp.dtype, np.integer):
            raise DemonstrationError(f"task_points: expected a non-empty 1-D integer array, got {tp!r}")
        if np.any(tp < 0) or np.any(tp >= n) or np.any(np.diff(tp) < 0):
            raise DemonstrationError(f"task_points: expected non-decreasing indices in [0, {n}), got {tp.tolist()}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "qdot", _as_matrix("qdot", self.qdot, n))
        object.__setattr__(self, "tau", _as_matrix("tau", self.tau, n))
        object.__setattr__(self, "task_points", tp.astype(np.int64))

    @property
    def n_samples(self) -> int:
        return self.q.shape[0]


@dataclass(frozen=True)
class TaskFrames:
    """The task frames of a variation: kinematics at its P task points.

    q: (P, 10) rad; qdot: (P, 10) rad/s.
    """

    q: np.ndarray
    qdot: np.ndarray

    def __post_init__(self) -> None:
        q = _as_matrix("frames.q", self.q, None)
        if q.shape[0] == 0:
            raise DemonstrationError("frames.q: expected at least one task frame")
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "qdot", _as_matrix("frames.qdot", self.qdot, q.shape[0]))

    @property
    def n_frames(self) -> int:
        return self.q.shape[0]

    @classmethod
    def from_demonstration(cls, demo: Demonstration) -> TaskFrames:
        return cls(q=demo.q[demo.task_points], qdot=demo.qdot[demo.task_points])

    @classmethod
    def mean_of(cls, demos: Sequence[Demonstration]) -> TaskFrames:
        """The average task frames of several demonstrations (e.g. one variation's repetitions)."""
        if not demos:
            raise DemonstrationError("mean_of: expected at least one demonstration")
        frames = [cls.from_demonstration(d) for d in demos]
        if len({f.n_frames for f in frames}) != 1:
            raise DemonstrationError("mean_of: demonstrations have different numbers of task points")
        return cls(q=np.mean([f.q for f in frames], axis=0), qdot=np.mean([f.qdot for f in frames], axis=0))


def check_demonstrations(demos: Sequence[Demonstration]) -> list[Demonstration]:
    """Validate a demonstration set: non-empty, all Demonstrations, one number of task points."""
    demos = list(demos)
    if not demos:
        raise DemonstrationError("fit: expected at least one demonstration, got none")
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise DemonstrationError(f"fit: demonstration {i} is a {type(demo).__name__}, not a Demonstration")
    n_tp = {d.task_points.size for d in demos}
    if len(n_tp) != 1:
        raise DemonstrationError(f"fit: demonstrations have different numbers of task points: {sorted(n_tp)}")
    return demos


class Reproducer(ABC):
    """A learner conditioned on one variation's task frames."""

    @abstractmethod
    def predict(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """tau_hat (N, 10) for a whole trial, q and qdot (N, 10). Starts from a reset state."""

    @abstractmethod
    def step(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """tau_hat (10,) for one sample, q and qdot (10,); may keep state between calls."""

    @abstractmethod
    def reset(self) -> None:
        """Forget on-line state, so the next `step` starts a new trial."""


class Learner(ABC):
    """Base of every learner plugin.

    Constructors only store parameters (keyword arguments with defaults);
    learned state is set by `fit`, which returns self. Subclasses set `name`
    (the registry name) and `version`, and implement `fit`, `reproduce`,
    `get_state` and `set_state`.
    """

    name: ClassVar[str] = ""
    version: ClassVar[str] = "1"

    def __init__(self, **params: Any) -> None:
        self.params: dict[str, Any] = dict(params)
        self.provenance: dict[str, Any] = {}

    # scikit-learn's parameter conventions (sklearn/base.py): get_params(deep), set_params(**p), clone.
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters by name; with `deep`, a parameter that has get_params adds ``name__key``."""
        out = dict(self.params)
        if deep:
            for name, value in self.params.items():
                if hasattr(value, "get_params") and not isinstance(value, type):
                    out.update((f"{name}__{k}", v) for k, v in value.get_params(deep=True).items())
        return out

    def set_params(self, **params: Any) -> Learner:
        """Change constructor parameters (``name__key`` for a nested one); returns self, as scikit-learn's.

        The new values go through the constructor, so they are checked and normalised as there; an
        unknown name raises ValueError naming the valid ones. Learned state is kept (as in sklearn)
        until the next `fit`.
        """
        if not params:
            return self
        own = dict(self.params)
        nested: dict[str, dict[str, Any]] = {}
        for key, value in params.items():
            name, sep, sub = key.partition("__")
            if name not in own:
                raise ValueError(
                    f"{self.name or type(self).__name__}: invalid parameter {name!r}; "
                    f"valid parameters are {sorted(own)}"
                )
            if sep:
                nested.setdefault(name, {})[sub] = value
            else:
                own[name] = value
        for name, sub_params in nested.items():
            own[name].set_params(**sub_params)
        self.params = type(self)(**own).params
        return self

    def __sklearn_clone__(self) -> Learner:
        """A new unfitted learner of the same parameters (``sklearn.base.clone`` calls this)."""
        import copy

        return type(self)(**copy.deepcopy(self.get_params(deep=False)))

    @property
    def is_fitted(self) -> bool:
        return False

    def _require_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(f"{self.name}: the learner is not fitted; call fit(demos) first")

    @abstractmethod
    def fit(self, demos: Sequence[Demonstration]) -> Learner:
        """Learn from the demonstrations of one therapist-patient-task; returns self."""

    @abstractmethod
    def reproduce(self, frames: TaskFrames) -> Reproducer:
        """Condition on a variation's task frames; returns a Reproducer."""

    @abstractmethod
    def get_state(self) -> dict[str, np.ndarray]:
        """The fitted state as named numeric arrays (what the model file stores)."""

    @abstractmethod
    def set_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Restore the fitted state; raise ModelFileError naming any array of the wrong shape."""

    def save(self, path: str | Path, *, force: bool = True) -> Path:
        """Write the fitted model to `path` (.npz, see the module docstring); returns the path.

        Written whole or not at all (daq.output.atomic_output); force=False refuses an existing file.
        """
        self._require_fitted()
        return write_model_file(path, self, force=force)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def model_path(path: str | Path) -> Path:
    """Where a model file asked for as `path` is written: with the .npz suffix added if missing."""
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def write_model_file(path: str | Path, learner: Learner, *, force: bool = True) -> Path:
    path = model_path(path)
    arrays = {k: np.ascontiguousarray(v) for k, v in learner.get_state().items()}
    for key, arr in arrays.items():
        if key == META_KEY or arr.dtype.kind not in "biuf":
            raise ModelFileError(f"{learner.name}: state array {key!r} must be numeric, got {arr.dtype}")
    meta = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "learner": learner.name,
        "learner_version": learner.version,
        "params": learner.get_params(),
        "provenance": learner.provenance,
        "arrays": {k: list(v.shape) for k, v in arrays.items()},
    }
    text = json.dumps(meta, default=_json_default, allow_nan=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, force=force) as fh:
        # numpy declares savez(*args, allow_pickle: bool, **kwds): mypy matches the arrays against allow_pickle too
        np.savez(fh, **{META_KEY: np.array(text)}, **arrays)  # type: ignore[arg-type]
    return path


@dataclass(frozen=True)
class ModelFile:
    """A model file read back (not yet bound to a learner class)."""

    path: Path
    learner: str
    learner_version: str
    params: dict[str, Any]
    provenance: dict[str, Any]
    arrays: dict[str, np.ndarray]


def read_model_file(path: str | Path) -> ModelFile:
    """Read and check a model file's envelope; raises ModelFileError with a one-line reason."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            members = {k: npz[k] for k in npz.files}
    except FileNotFoundError as exc:
        raise ModelFileError(f"{path}: no such model file") from exc
    except Exception as exc:  # zipfile.BadZipFile, ValueError (pickled member), OSError, ...
        raise ModelFileError(f"{path}: not a readable .npz model file ({exc})") from exc
    if META_KEY not in members:
        raise ModelFileError(f"{path}: {META_KEY}: missing (not an rhhi model file)")
    raw = members.pop(META_KEY)
    if raw.shape != () or raw.dtype.kind != "U":
        raise ModelFileError(f"{path}: {META_KEY}: expected a JSON text, got {raw.dtype} {raw.shape}")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: {META_KEY}: invalid JSON ({exc.msg})") from exc
    except RecursionError:
        raise ModelFileError(f"{path}: {META_KEY}: invalid JSON (nested too deeply)") from None
    except ValueError as exc:  # an integer of more digits than Python converts (int_max_str_digits)
        raise ModelFileError(f"{path}: {META_KEY}: invalid JSON ({_one_line_text(exc)})") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path}: format: expected {MODEL_FORMAT!r}")
    version = meta.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise ModelFileError(f"{path}: format_version: expected an integer, got {version!r}")
    if version > MODEL_FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: format_version: file is version {version}, this rhhi reads up to "
            f"{MODEL_FORMAT_VERSION}; upgrade rhhi"
        )
    for key, kind in (("learner", str), ("params", dict), ("provenance", dict), ("arrays", dict)):
        if not isinstance(meta.get(key), kind):
            raise ModelFileError(f"{path}: {key}: expected a {kind.__name__}, got {meta.get(key)!r}")
    declared = meta["arrays"]
    if set(declared) != set(members):
        raise ModelFileError(f"{path}: arrays: declared {sorted(declared)} but the file holds {sorted(members)}")
    for key, arr in members.items():
        if list(arr.shape) != declared[key]:
            raise ModelFileError(f"{path}: {key}: declared shape {declared[key]}, found {list(arr.shape)}")
        if arr.dtype.kind not in "biuf":
            raise ModelFileError(f"{path}: {key}: expected a numeric array, got {arr.dtype}")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise ModelFileError(f"{path}: {key}: contains NaN or infinite values")
    return ModelFile(
        path=path,
        learner=meta["learner"],
        learner_version=str(meta.get("learner_version", "")),
        params=meta["params"],
        provenance=meta["provenance"],
        arrays=members,
    )


def _one_line_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 120 else text[:117] + "..."


def expect_shape(
    path_or_name: str, key: str, arrays: Mapping[str, np.ndarray], shape: tuple[int | None, ...]
) -> np.ndarray:
    """Fetch `arrays[key]` and check its shape (None = any); raises ModelFileError naming the key."""
    if key not in arrays:
        raise ModelFileError(f"{path_or_name}: {key}: missing from the model state")
    arr = np.asarray(arrays[key])
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape, strict=False))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ModelFileError(f"{path_or_name}: {key}: expected shape {want}, got {arr.shape}")
    return arr


__all__ = [
    "N_DOF",
    "Demonstration",
    "TaskFrames",
    "Learner",
    "Reproducer",
    "ModelFile",
    "check_demonstrations",
    "check_kinematics",
    "check_sample",
    "expect_shape",
    "read_model_file",
    "write_model_file",
]
