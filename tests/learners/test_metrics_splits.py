"""learners.metrics and learners.splits: hand-computed outcome measures and exact protocol counts."""

from __future__ import annotations

import numpy as np
import pytest

from learners.errors import DatasetError, DemonstrationError
from learners.metrics import outcome_measures, signed_peak, therapist_band
from learners.splits import generalisation_combinations, monte_carlo_samplings

LEVELS = {f"{a}/{b}": (a, b) for a in ("close", "far") for b in ("external", "none", "internal")}


def reps_fixture():
    # 4 repetitions, 5 samples, 2 DOFs; band at j: [lo, hi]
    t = np.array(
        [
            [[0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [1.0, 1.0], [0.0, 1.0]],
            [[2.0, 1.0], [3.0, 1.0], [4.0, 1.0], [3.0, 1.0], [2.0, 1.0]],
            [[1.0, 1.0], [2.0, 1.0], [3.0, 1.0], [2.0, 1.0], [1.0, 1.0]],
            [[1.5, 1.0], [2.5, 1.0], [-5.0, 1.0], [2.5, 1.0], [1.5, 1.0]],
        ]
    )
    return t


def test_band_mid_range_and_signed_peak():
    band = therapist_band(reps_fixture())
    np.testing.assert_allclose(band.lo[:, 0], [0, 1, -5, 1, 0])
    np.testing.assert_allclose(band.hi[:, 0], [2, 3, 4, 3, 2])
    np.testing.assert_allclose(band.mid[:, 0], [1, 2, -0.5, 2, 1])
    # peaks per repetition (DOF 0): 2, 4, 3, -5 (largest magnitude, signed)
    np.testing.assert_allclose(signed_peak(reps_fixture())[:, 0], [2, 4, 3, -5])
    assert band.peak_hi[0] == 4 and band.peak_lo[0] == -5 and band.peak_mid[0] == -0.5


def test_reconstruction_on_the_mid_range_scores_zero_error_and_full_coverage():
    band = therapist_band(reps_fixture())
    m = outcome_measures(band.mid, band)
    np.testing.assert_allclose(m.epsilon, [0.0, 0.0])
    np.testing.assert_allclose(m.coverage, [100.0, 100.0])


def test_reconstruction_on_the_upper_bound_scores_epsilon_one():
    band = therapist_band(reps_fixture())
    m = outcome_measures(band.hi, band)
    assert m.epsilon[0] == pytest.approx(1.0)
    assert m.coverage[0] == pytest.approx(100.0)


def test_hand_computed_values():
    band = therapist_band(reps_fixture())
    tau_hat = np.array([[1.0, 1.0], [4.0, 1.0], [-0.5, 1.0], [2.0, 1.0], [5.0, 1.0]])
    m = outcome_measures(tau_hat, band)
    # DOF 0: |τ̂−m|/h = 0/1, 2/1, 0/4.5, 0/1, 4/1 -> mean 6/5
    assert m.epsilon[0] == pytest.approx(6 / 5)
    # inside the band at j = 0, 2, 3 -> 60 %
    assert m.coverage[0] == pytest.approx(60.0)
    # τ̂ peak = 5 (sample 4); m_peak = -0.5, half = 4 - (-0.5) = 4.5 -> 5.5 / 4.5
    assert m.delta_peak[0] == pytest.approx(5.5 / 4.5)
    # DOF 1: all repetitions agree (zero-width band): on it = zero error, covered
    assert m.epsilon[1] == pytest.approx(0.0) and m.coverage[1] == pytest.approx(100.0)
    assert m.dof_mean()["coverage"] == pytest.approx(80.0)


def test_zero_width_band_gives_a_finite_error_off_it():
    reps = np.ones((4, 3, 1))
    band = therapist_band(reps)
    m = outcome_measures(np.full((3, 1), 1.1), band)
    assert np.isfinite(m.epsilon[0]) and m.epsilon[0] == pytest.approx(0.1 / 1e-3)
    assert m.coverage[0] == 0.0


def test_bad_shapes_are_clear_errors():
    band = therapist_band(reps_fixture())
    with pytest.raises(DemonstrationError, match="shape"):
        outcome_measures(np.zeros((4, 2)), band)
    with pytest.raises(DemonstrationError, match="R >= 2"):
        therapist_band(np.zeros((1, 5, 2)))


def test_six_combinations_each_unseen_pair_differs_in_both_factors():
    combos = generalisation_combinations(LEVELS)
    assert len(combos) == 6
    for c in combos:
        a, b = (LEVELS[v] for v in c.unseen)
        assert a[0] != b[0] and a[1] != b[1]
        assert len(c.train) == 4 and not set(c.train) & set(c.unseen)
    assert len({c.unseen for c in combos}) == 6


def test_samplings_hold_each_training_trial_out_exactly_once():
    combo = generalisation_combinations(LEVELS)[2]
    reps = {v: [1, 2, 3, 4] for v in LEVELS}
    samplings = monte_carlo_samplings(combo, reps, seed=7)
    assert len(samplings) == 4
    for v in combo.train:
        assert sorted(s.held_out[v] for s in samplings) == [1, 2, 3, 4]
    assert samplings == monte_carlo_samplings(combo, reps, seed=7)  # deterministic under the seed


def test_samplings_refuse_a_variation_with_too_few_trials():
    combo = generalisation_combinations(LEVELS)[0]
    reps = {v: [1, 2, 3, 4] for v in LEVELS}
    reps[combo.train[0]] = [1, 2, 3]
    with pytest.raises(DatasetError, match="needs 4"):
        monte_carlo_samplings(combo, reps)
