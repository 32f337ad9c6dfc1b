"""plugins.tpgmm: reproduces what it was trained on and generalises to shifted task points."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from learners.base import TaskFrames
from learners.errors import DemonstrationError
from learners.gmm import GMM
from learners.testing import synthetic_demonstrations
from plugins.tpgmm import IN_IDX, OUT_IDX, TpGmm, demonstrations_as_frames, frame_offsets


@pytest.fixture(scope="module")
def demos():
    return synthetic_demonstrations(variations=("A", "B", "C", "D"), n_repetitions=2, n_samples=150, seed=3)


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test_frames_are_the_task_point_kinematics_with_torque_unshifted(demos):
    data = demonstrations_as_frames(demos)
    d = demos[1]
    b = data.offsets[1]
    assert np.array_equal(b[:, :10], d.q[d.task_points])
    assert np.array_equal(b[:, 10:20], d.qdot[d.task_points])
    assert np.all(b[:, 20:] == 0.0)
    assert data.lengths.tolist() == [x.n_samples for x in demos]


def test_reproduces_a_trained_demonstration(demos):
    learner = TpGmm(n_components=6, random_state=0).fit(demos)
    d = demos[0]
    tau = learner.reproduce(TaskFrames.from_demonstration(d)).predict(d.q, d.qdot)
    # much better than predicting the mean torque
    assert _rmse(tau, d.tau) < 0.35 * _rmse(d.tau.mean(axis=0), d.tau)


def test_generalises_to_shifted_task_points_better_than_one_gmm(demos):
    train = [d for d in demos if d.variation != "D"]
    held = [d for d in demos if d.variation == "D"]
    k = 6
    tp = TpGmm(n_components=k, random_state=0).fit(train)
    rep = tp.reproduce(TaskFrames.mean_of(held))
    X = np.concatenate([np.hstack([d.q, d.qdot, d.tau]) for d in train])
    plain = GMM.fit(X, k, random_state=0).gmr(IN_IDX, OUT_IDX)
    err_tp = np.mean([_rmse(rep.predict(d.q, d.qdot), d.tau) for d in held])
    err_plain = np.mean([_rmse(plain.predict(np.hstack([d.q, d.qdot])), d.tau) for d in held])
    assert err_tp < 0.8 * err_plain, (err_tp, err_plain)


def test_bic_search_picks_the_lowest_bic_and_reports_progress(demos):
    learner = TpGmm(k_range=(1, 3), k_patience=None)  # the start range only
    seen = []
    learner.progress = lambda k, bic: seen.append((k, bic))
    learner.fit(demos[:4])
    scores = learner.bic_scores
    assert [k for k, _ in seen] == [1, 2, 3] and set(scores) == {1, 2, 3}
    assert learner.model.n_components == min(scores, key=scores.get)
    assert "progress" not in learner.get_params()
    # the default goes on past the range until 3 K in a row do not improve on the minimum (or the cap)
    bracketing = TpGmm(k_range=(1, 3), k_cap=12, max_iter=50).fit(demos[:4])
    info = bracketing.search_info
    ks = sorted(info["bic_curve"])
    best = bracketing.model.n_components
    assert ks[:3] == [1, 2, 3] and best == min(info["bic_curve"], key=info["bic_curve"].get)
    assert (ks[-1] - best == 3 and info["bracketed"]) or (ks[-1] == 12 and not info["bracketed"])
    assert info["k_at_cap"] == (best == 12)


def test_conditioning_moves_means_by_the_new_offsets(demos):
    learner = TpGmm(n_components=2).fit(demos[:4])
    frames = TaskFrames.from_demonstration(demos[0])
    b = frame_offsets(frames.q, frames.qdot)
    gmm = learner.model.condition(b)
    one = learner.model.condition(b + np.r_[np.full(20, 0.1), np.zeros(10)])
    # every frame shifted by the same 0.1 rad: the product's means move by it, torque block unchanged
    assert np.allclose(one.means[:, :20] - gmm.means[:, :20], 0.1, atol=1e-9)
    assert np.allclose(one.means[:, 20:], gmm.means[:, 20:], atol=1e-9)


def test_bad_parameters_are_demonstration_errors(demos):
    with pytest.raises(DemonstrationError, match="k_range"):
        TpGmm(k_range=(3, 1)).fit(demos[:2])
    with pytest.raises(DemonstrationError, match="n_components"):
        TpGmm(n_components=0).fit(demos[:2])
    learner = TpGmm(n_components=1).fit(demos[:2])
    two = TaskFrames(q=demos[0].q[:2], qdot=demos[0].qdot[:2])
    with pytest.raises(DemonstrationError, match="task frames"):
        learner.reproduce(two)


@pytest.fixture(scope="module")
def reproducer(demos):
    return TpGmm(n_components=2).fit(demos[:2]).reproduce(TaskFrames.from_demonstration(demos[0]))


@given(
    q=hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=0, max_dims=2, max_side=11),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    ),
    qdot=hnp.arrays(np.float64, st.sampled_from([(10,), (9,), (1, 10)]), elements=st.floats(-10, 10)),
)
def test_step_accepts_valid_samples_and_rejects_others(reproducer, q, qdot):
    try:
        tau = reproducer.step(q, qdot)
    except DemonstrationError:
        assert q.shape != (10,) or qdot.shape != (10,) or not np.all(np.isfinite(q))
    else:
        assert q.shape == (10,) and qdot.shape == (10,) and np.all(np.isfinite(q))
        assert tau.shape == (10,) and np.all(np.isfinite(tau))
