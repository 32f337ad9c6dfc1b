"""The built-in look-up-table learner (Luciani et al. 2024): nearest stored (q, q̇), its τ, a 3 Hz low-pass.

Parameters: cutoff_hz (default 3.0), filter_order (Butterworth order, default 4,
as the project's other low-pass filters), sample_rate_hz (None: from the
demonstrations' t — the median sample period — unless every demonstration's t
lies within [0, 1], the paper's normalised time, in which case 100 Hz, the
acquisition grid).

The filter is causal: `step` runs it one sample at a time, and `predict` runs
the same second-order sections over the trial (scipy.signal.sosfilt); both
start in the filter's steady state for the first looked-up torque, so a step
after reset through a trial equals predict over it.

State (model file arrays): samples (M, 20) [q, q̇], torques (M, 10),
sample_rate_hz (1,). The KD-tree is rebuilt on load.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.signal import butter, sosfilt, sosfilt_zi
from scipy.spatial import cKDTree

from learners.base import (
    N_DOF,
    Demonstration,
    Learner,
    Reproducer,
    TaskFrames,
    check_demonstrations,
    check_kinematics,
    check_sample,
    expect_shape,
)
from learners.errors import DemonstrationError, ModelFileError
from learners.hookspecs import hookimpl

DEFAULT_SAMPLE_RATE_HZ = 100.0


def estimate_sample_rate(demos: Sequence[Demonstration]) -> float:
    """Sample rate (Hz) from the demonstrations' t; 100 Hz when t is normalised to [0, 1]."""
    if all(d.t.min() >= 0.0 and d.t.max() <= 1.0 for d in demos):
        return DEFAULT_SAMPLE_RATE_HZ
    dt = np.concatenate([np.diff(d.t) for d in demos])
    dt = dt[dt > 0]
    if dt.size == 0:
        return DEFAULT_SAMPLE_RATE_HZ
    return float(1.0 / np.median(dt))


_SHAPE = (N_DOF,)


class LutReproducer(Reproducer):
    """Nearest-neighbour torque through a causal Butterworth low-pass."""

    def __init__(self, tree: cKDTree, torques: np.ndarray, sos: np.ndarray) -> None:
        self._tree = tree
        self._torques = torques
        self._sos = sos
        self._zi = sosfilt_zi(sos)  # (n_sections, 2), unit-step steady state
        self._b = [tuple(float(v) for v in sec[:3]) for sec in sos]
        self._a = [tuple(float(v) for v in sec[4:6]) for sec in sos]
        self._state: list[list[np.ndarray]] | None = None
        self._x = np.empty(2 * N_DOF)

    def _lookup(self, X: np.ndarray) -> np.ndarray:
        _, idx = self._tree.query(X, k=1)
        lost = idx == self._torques.shape[0]
        if np.any(lost):
            idx[lost] = [self._far_nearest(x) for x in X[lost]]
        return self._torques[idx]

    def _far_nearest(self, x: np.ndarray) -> int:
        """Nearest stored sample to a query so far away that squared distances overflow (a scan, rare)."""
        scale = float(np.abs(x).max())
        return int(np.argmin(((self._tree.data / scale - x / scale) ** 2).sum(axis=1)))

    def predict(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        q, qdot = check_kinematics(q, qdot)
        raw = self._lookup(np.hstack([q, qdot]))
        zi = self._zi[:, :, None] * raw[0][None, None, :]
        out, _ = sosfilt(self._sos, raw, axis=0, zi=zi)
        return out

    def step(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        x = self._x
        # fast path for the usual float64 (10,) arrays; anything else goes through check_sample
        if type(q) is np.ndarray and type(qdot) is np.ndarray and q.shape == _SHAPE and qdot.shape == _SHAPE:
            x[:N_DOF] = q
            x[N_DOF:] = qdot
            if not np.isfinite(x).all():
                check_sample(q, qdot)  # raises the contract's one-line error
        else:
            q, qdot = check_sample(q, qdot)
            x[:N_DOF] = q
            x[N_DOF:] = qdot
        _, i = self._tree.query(x, k=1)
        if i == self._torques.shape[0]:
            i = self._far_nearest(x)
        y = self._torques[i]
        if self._state is None:
            self._state = [[self._zi[s, 0] * y, self._zi[s, 1] * y] for s in range(len(self._b))]
        # direct form II transposed, the arithmetic of scipy's sosfilt, section by section
        for (b0, b1, b2), (a1, a2), z in zip(self._b, self._a, self._state, strict=True):
            out = b0 * y + z[0]
            z[0] = b1 * y - a1 * out + z[1]
            z[1] = b2 * y - a2 * out
            y = out
        return y

    def reset(self) -> None:
        self._state = None


class Lut(Learner):
    """Look-up table over (q, q̇) with a causal low-pass on the looked-up τ; ignores task frames."""

    name = "lut"
    version = "1"

    def __init__(self, cutoff_hz: float = 3.0, filter_order: int = 4, sample_rate_hz: float | None = None) -> None:
        super().__init__(cutoff_hz=cutoff_hz, filter_order=filter_order, sample_rate_hz=sample_rate_hz)
        self._samples: np.ndarray | None = None
        self._torques: np.ndarray | None = None
        self._rate_hz: float | None = None
        self._tree: cKDTree | None = None

    @property
    def is_fitted(self) -> bool:
        return self._tree is not None

    @property
    def sample_rate_hz(self) -> float:
        self._require_fitted()
        assert self._rate_hz is not None
        return self._rate_hz

    def _sos(self) -> np.ndarray:
        cutoff, order = self.params["cutoff_hz"], self.params["filter_order"]
        rate = self.sample_rate_hz
        if not isinstance(order, int) or order < 1:
            raise DemonstrationError(f"lut: filter_order: expected a positive int, got {order!r}")
        if not 0.0 < cutoff < rate / 2.0:
            raise DemonstrationError(f"lut: cutoff_hz: expected 0 < cutoff < {rate / 2:g} (Nyquist), got {cutoff!r}")
        return butter(order, cutoff, btype="low", fs=rate, output="sos")

    def _set(self, samples: np.ndarray, torques: np.ndarray, rate_hz: float) -> None:
        self._samples = np.ascontiguousarray(samples, dtype=np.float64)
        self._torques = np.ascontiguousarray(torques, dtype=np.float64)
        self._rate_hz = float(rate_hz)
        self._tree = cKDTree(self._samples)
        self._sos()  # validate the filter parameters against the rate now

    def fit(self, demos: Sequence[Demonstration]) -> Lut:
        demos = check_demonstrations(demos)
        rate = self.params["sample_rate_hz"]
        if rate is None:
            rate = estimate_sample_rate(demos)
        elif not (isinstance(rate, int | float) and rate > 0):
            raise DemonstrationError(f"lut: sample_rate_hz: expected a positive number or None, got {rate!r}")
        samples = np.concatenate([np.hstack([d.q, d.qdot]) for d in demos])
        torques = np.concatenate([d.tau for d in demos])
        self._set(samples, torques, rate)
        return self

    def reproduce(self, frames: TaskFrames) -> LutReproducer:
        del frames  # the LUT does not use task frames
        self._require_fitted()
        assert self._tree is not None and self._torques is not None
        return LutReproducer(self._tree, self._torques, self._sos())

    def get_state(self) -> dict[str, np.ndarray]:
        self._require_fitted()
        assert self._samples is not None and self._torques is not None
        return {
            "samples": self._samples,
            "torques": self._torques,
            "sample_rate_hz": np.array([self.sample_rate_hz]),
        }

    def set_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        samples = expect_shape(self.name, "samples", arrays, (None, 2 * N_DOF))
        torques = expect_shape(self.name, "torques", arrays, (samples.shape[0], N_DOF))
        rate = expect_shape(self.name, "sample_rate_hz", arrays, (1,))
        if samples.shape[0] < 1:
            raise ModelFileError(f"{self.name}: samples: expected at least one stored sample")
        if not rate[0] > 0:
            raise ModelFileError(f"{self.name}: sample_rate_hz: expected a positive rate, got {rate[0]}")
        try:
            self._set(samples, torques, float(rate[0]))
        except DemonstrationError as exc:
            raise ModelFileError(f"{self.name}: {exc}") from exc


@hookimpl
def rhhi_learners() -> list[type[Learner]]:
    return [Lut]
