"""The closed loop (the patient's arm yields to the therapist's torque) and task parameterisation of every persona."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from hw_sim import scenario as sc
from hw_sim.therapist import nearest_on_path


@pytest.fixture(scope="module")
def pair() -> sc.PairSpec:
    return sc.make_pair(0, 1)


@pytest.fixture(scope="module")
def body(pair):
    return sc.patient_body(pair)


def _path_distance(trial: sc.Trial, spec: sc.TaskSpec) -> float:
    path = sc.nominal_path(spec, trial.variation)
    return float(np.mean(np.linalg.norm(trial.q - nearest_on_path(trial.q, path), axis=1)))


@pytest.mark.parametrize("persona", ["P1", "P2", "P3"])
def test_the_therapists_torque_moves_the_arm(pair, body, persona):
    spec = sc.TASKS[persona]
    trial = sc.generate_trial(pair, persona, 2, 1, body)
    intended = trial.extras["q_intended"]
    assert np.abs(trial.q - intended).max() > 0.05  # the arm is not where the patient alone would put it
    # open loop (no admittance): the intended motion exactly
    open_loop = sc.generate_trial(replace(pair, admittances=None), persona, 2, 1, body)
    np.testing.assert_array_equal(open_loop.q, intended)
    # a firmer guidance pulls the arm closer to the nominal path: cause and effect
    params = pair.policies[persona]
    firm = sc.with_policy(pair, persona, replace(params, stiffness_nm_per_rad=2.0 * params.stiffness_nm_per_rad))
    firm_trial = sc.generate_trial(firm, persona, 2, 1, body)
    assert _path_distance(firm_trial, spec) < _path_distance(trial, spec) < _path_distance(open_loop, spec)
    # and the ground truth is the torque at the arm's actual state (regenerated alone, bit for bit)
    again = sc.generate_trial(pair, persona, 2, 1, body)
    np.testing.assert_array_equal(again.q, trial.q)
    np.testing.assert_array_equal(again.tau, trial.tau)


@pytest.mark.parametrize("persona", ["P1", "P2", "P3"])
def test_each_factor_moves_at_least_two_task_points_and_the_torques_there(pair, body, persona):
    spec = sc.TASKS[persona]
    at_points = {}  # variation -> (P, 10) the ground-truth torque at its task points, mean of 2 repetitions
    for var in spec.variations:
        trials = [sc.generate_trial(pair, persona, var.index, r, body) for r in (1, 2)]
        at_points[var.index] = np.mean([t.tau[t.task_points] for t in trials], axis=0)
    for factor in (0, 1):
        for a, b in itertools.combinations(spec.variations, 2):
            if a.levels[1 - factor] != b.levels[1 - factor]:
                continue  # only variations that differ in this factor alone
            pa, pb = sc.nominal_task_postures(spec, a), sc.nominal_task_postures(spec, b)
            moved = np.linalg.norm(pa - pb, axis=1) > 0.05
            assert moved.sum() >= 2, f"{persona} {a.label} vs {b.label}: task points moved {moved.tolist()}"
            change = np.abs(at_points[a.index] - at_points[b.index]).max(axis=1)  # N·m, largest joint
            assert np.count_nonzero(change[moved] > 0.1) >= 2, f"{persona} {a.label} vs {b.label}: {change}"
