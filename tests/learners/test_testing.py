"""The conformance suite itself: it passes a correct learner and catches each kind of broken one."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from learners import testing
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
from learners.hookspecs import hookimpl


class _MeanReproducer(Reproducer):
    def __init__(self, mean: np.ndarray, gain: np.ndarray) -> None:
        self.mean, self.gain = mean, gain

    def predict(self, q, qdot):
        q, qdot = check_kinematics(q, qdot)
        return self.mean + q @ self.gain

    def step(self, q, qdot):
        q, qdot = check_sample(q, qdot)
        return self.mean + q @ self.gain

    def reset(self) -> None:
        pass


class MeanTorque(Learner):
    """Mean torque plus a diagonal gain on q: small, correct, deterministic."""

    name = "mean_torque"

    def __init__(self, gain: float = 0.5) -> None:
        super().__init__(gain=gain)
        self._mean: np.ndarray | None = None

    @property
    def is_fitted(self) -> bool:
        return self._mean is not None

    def fit(self, demos: Sequence[Demonstration]) -> Learner:
        demos = check_demonstrations(demos)
        self._mean = np.mean(np.vstack([d.tau for d in demos]), axis=0)
        return self

    def reproduce(self, frames: TaskFrames) -> Reproducer:
        self._require_fitted()
        return _MeanReproducer(self._mean.copy(), np.eye(N_DOF) * self.params["gain"])

    def get_state(self) -> dict[str, np.ndarray]:
        return {"mean": self._mean}

    def set_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        self._mean = np.array(expect_shape(self.name, "mean", arrays, (N_DOF,)), dtype=np.float64)


class FitReturnsNone(MeanTorque):
    name = "fit_returns_none"

    def fit(self, demos):
        super().fit(demos)


class WorkInConstructor(MeanTorque):
    name = "work_in_constructor"

    def __init__(self, gain: float = 0.5) -> None:
        super().__init__(gain=gain)
        self._rng = np.random.default_rng()


class PublicNonParameter(MeanTorque):
    name = "public_non_parameter"

    def __init__(self, gain: float = 0.5) -> None:
        super().__init__(gain=gain)
        self.cache: dict = {}


class DriftingStep(MeanTorque):
    name = "drifting_step"

    def reproduce(self, frames):
        inner = super().reproduce(frames)

        class Drift(_MeanReproducer):
            count = 0

            def step(self, q, qdot):
                self.count += 1
                return super().step(q, qdot) + 1e-6 * self.count

            def reset(self):
                pass  # forgets to reset the count

        return Drift(inner.mean, inner.gain)


class Unseeded(MeanTorque):
    name = "unseeded"

    def fit(self, demos):
        super().fit(demos)
        self._mean = self._mean + np.random.default_rng().normal(size=N_DOF)
        return self


class Float32Output(MeanTorque):
    name = "float32_output"

    def reproduce(self, frames):
        inner = super().reproduce(frames)

        class F32(_MeanReproducer):
            def predict(self, q, qdot):
                return super().predict(q, qdot).astype(np.float32)

        return F32(inner.mean, inner.gain)


class NoInputChecks(MeanTorque):
    name = "no_input_checks"

    def reproduce(self, frames):
        inner = super().reproduce(frames)

        class Lax(_MeanReproducer):
            def predict(self, q, qdot):
                return self.mean + np.asarray(q) @ self.gain

        return Lax(inner.mean, inner.gain)


class AnyShapeState(MeanTorque):
    name = "any_shape_state"

    def set_state(self, arrays):
        self._mean = np.asarray(arrays["mean"], dtype=np.float64)


@hookimpl
def rhhi_learners() -> list[type[Learner]]:
    return [MeanTorque, AnyShapeState]


@pytest.fixture
def registered(make_plugin) -> None:
    """This module registered as a plugin through an entry point (the save/load checks need it)."""
    make_plugin("conformance-fixtures", {}, {"conformance_fixtures": "tests.learners.test_testing"})


def test_synthetic_demonstrations_shapes_and_seed() -> None:
    demos = testing.synthetic_demonstrations(
        variations=("a", "b"), n_repetitions=3, n_samples=50, n_task_points=4, seed=3
    )
    assert len(demos) == 6
    assert [d.variation for d in demos] == ["a"] * 3 + ["b"] * 3
    assert [d.repetition for d in demos] == [1, 2, 3] * 2
    for d in demos:
        assert d.q.shape == d.qdot.shape == d.tau.shape == (50, N_DOF)
        assert d.task_points.tolist() == [0, 16, 33, 49]
        assert np.allclose(np.diff(d.t), testing.SAMPLE_PERIOD_S)
    again = testing.synthetic_demonstrations(
        variations=("a", "b"), n_repetitions=3, n_samples=50, n_task_points=4, seed=3
    )
    assert all(np.array_equal(x.tau, y.tau) for x, y in zip(demos, again, strict=True))
    # Variations differ in their task postures; repetitions only slightly.
    frames = [TaskFrames.from_demonstration(d).q for d in demos]
    assert np.abs(frames[0] - frames[3]).max() > 5 * np.abs(frames[0] - frames[1]).max()


def test_a_correct_learner_passes(registered) -> None:
    testing.check_learner(MeanTorque)
    testing.check_learner(lambda: MeanTorque(gain=0.1), demos=testing.synthetic_demonstrations(seed=5))


@pytest.mark.parametrize(
    ("learner", "check", "says"),
    [
        (FitReturnsNone, testing.check_fit_returns_self, "not self"),
        (WorkInConstructor, testing.check_constructor_stores_params, "_rng = Generator"),
        (PublicNonParameter, testing.check_constructor_stores_params, "'cache', which is not a parameter"),
        (DriftingStep, testing.check_predict_step_agree, "differs from predict"),
        (Unseeded, testing.check_determinism, "seed"),
        (Float32Output, testing.check_output_shapes, "float64"),
        (NoInputChecks, testing.check_bad_inputs, "DemonstrationError"),
        (MeanTorque, testing.check_save_load_round_trip, "install the plugin"),
    ],
    ids=lambda v: getattr(v, "__name__", None) if not isinstance(v, str) else None,
)
def test_a_broken_learner_is_caught(clean_registry, learner, check, says) -> None:
    with pytest.raises(AssertionError, match=says):
        check(learner)


def test_accepting_a_state_of_any_shape_is_caught(registered) -> None:
    with pytest.raises(AssertionError, match="wrong shape"):
        testing.check_bad_model_state(AnyShapeState)


def test_check_learner_names_the_failing_check(clean_registry) -> None:
    with pytest.raises(AssertionError, match=r"^check_fit_returns_self: "):
        testing.check_learner(FitReturnsNone)


# parametrize_with_checks, used exactly as a plugin's own test module would.
@testing.parametrize_with_checks([MeanTorque, MeanTorque(gain=0.2)])
def test_parametrize_with_checks(registered, learner_factory, check) -> None:
    check(learner_factory)


def test_parametrize_with_checks_ids() -> None:
    mark = testing.parametrize_with_checks([MeanTorque])
    ids = mark.kwargs["ids"]
    assert ids == [f"MeanTorque-{c.__name__}" for c in testing.CHECKS]
