"""An example rhhi learner plugin: ridge regression from (q, qdot) to tau, ignoring task frames.

Written only against rhhi's public contract (learners.base, learners.hookspecs,
learners.errors), as any third-party plugin would be.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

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
from learners.errors import DemonstrationError
from learners.hookspecs import hookimpl

N_FEATURES = 2 * N_DOF + 1  # q, qdot and a constant


def _features(q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """Design matrix (N, 21): [q, qdot, 1]."""
    return np.hstack([q, qdot, np.ones((q.shape[0], 1))])


class RidgeReproducer(Reproducer):
    """tau_hat = [q, qdot, 1] @ W; stateless, so step is predict on one row."""

    def __init__(self, weights: np.ndarray) -> None:
        self._weights = weights

    def predict(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        q, qdot = check_kinematics(q, qdot)
        return _features(q, qdot) @ self._weights

    def step(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        q, qdot = check_sample(q, qdot)
        return _features(q[None, :], qdot[None, :])[0] @ self._weights

    def reset(self) -> None:
        pass  # no on-line state


class RidgeLearner(Learner):
    """Ridge regression from (q, qdot) to tau; ignores task frames (a baseline)."""

    name = "ridge"
    version = "1"

    def __init__(self, alpha: float = 1e-3) -> None:
        super().__init__(alpha=alpha)
        self._weights: np.ndarray | None = None

    @property
    def is_fitted(self) -> bool:
        return self._weights is not None

    def fit(self, demos: Sequence[Demonstration]) -> RidgeLearner:
        demos = check_demonstrations(demos)
        alpha = float(self.params["alpha"])
        if not alpha >= 0.0:
            raise DemonstrationError(f"ridge: alpha: expected a number >= 0, got {alpha!r}")
        x = np.vstack([_features(d.q, d.qdot) for d in demos])
        y = np.vstack([d.tau for d in demos])
        gram = x.T @ x + alpha * np.eye(N_FEATURES)
        gram[-1, -1] -= alpha  # the constant is not shrunk
        self._weights = np.linalg.lstsq(gram, x.T @ y, rcond=None)[0]
        return self

    def reproduce(self, frames: TaskFrames) -> RidgeReproducer:
        self._require_fitted()
        if not isinstance(frames, TaskFrames):
            raise DemonstrationError(f"ridge: reproduce: expected TaskFrames, got {type(frames).__name__}")
        return RidgeReproducer(self._weights.copy())

    def get_state(self) -> dict[str, np.ndarray]:
        self._require_fitted()
        return {"weights": self._weights}

    def set_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        weights = expect_shape(self.name, "weights", arrays, (N_FEATURES, N_DOF))
        self._weights = np.array(weights, dtype=np.float64)


@hookimpl
def rhhi_learners() -> list[type[Learner]]:
    return [RidgeLearner]
