"""Learners follow scikit-learn's parameter conventions: get_params(deep), set_params, sklearn.base.clone."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import ParameterGrid

from learners import registry
from learners.base import TaskFrames
from learners.testing import synthetic_demonstrations


@pytest.fixture(scope="module")
def demos():
    return synthetic_demonstrations()


@pytest.mark.parametrize("name", ["tpgmm", "lut"])
def test_sklearn_clone_gives_an_unfitted_learner_of_the_same_parameters(name, demos):
    learner = registry.create_learner(name)
    params = {"tpgmm": {"n_components": 3, "max_iter": 50}, "lut": {"cutoff_hz": 2.5}}[name]
    assert learner.set_params(**params) is learner
    assert {k: learner.get_params()[k] for k in params} == params
    learner.fit(demos[:4])
    twin = clone(learner)
    assert type(twin) is type(learner) and twin is not learner
    assert not twin.is_fitted and learner.is_fitted
    assert twin.get_params(deep=False) == learner.get_params(deep=False)
    # the clone learns the same model from the same demonstrations
    twin.fit(demos[:4])
    frames = TaskFrames.from_demonstration(demos[4])
    np.testing.assert_allclose(
        twin.reproduce(frames).predict(demos[4].q, demos[4].qdot),
        learner.reproduce(frames).predict(demos[4].q, demos[4].qdot),
    )
    # and a list of learners clones as sklearn clones any container of estimators
    assert [type(c) for c in clone([learner, twin])] == [type(learner)] * 2


def test_get_params_deep_and_shallow_and_set_params_checks_names():
    learner = registry.create_learner("tpgmm")
    assert learner.get_params(deep=False) == learner.get_params(deep=True) == learner.get_params()
    assert set(learner.get_params()) >= {"n_components", "k_range", "reg_covar", "random_state"}
    with pytest.raises(ValueError, match=r"invalid parameter 'no_such'.*valid parameters are \["):
        learner.set_params(no_such=1)
    before = learner.get_params()
    learner.set_params(k_range=(2, 5))
    assert learner.get_params()["k_range"] == [2, 5]  # normalised by the constructor, as when built
    assert {k: v for k, v in learner.get_params().items() if k != "k_range"} == {
        k: v for k, v in before.items() if k != "k_range"
    }


def test_a_parameter_grid_drives_set_params():
    # what GridSearchCV does with an estimator: clone, then set_params(**point) for each grid point
    base = registry.create_learner("lut")
    seen = []
    for point in ParameterGrid({"cutoff_hz": [2.0, 3.0], "filter_order": [2, 4]}):
        learner = clone(base).set_params(**point)
        seen.append((learner.get_params()["cutoff_hz"], learner.get_params()["filter_order"]))
    assert sorted(seen) == [(2.0, 2), (2.0, 4), (3.0, 2), (3.0, 4)]
    assert base.get_params()["cutoff_hz"] == 3.0  # the grid never touched the original
