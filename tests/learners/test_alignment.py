"""learners.alignment: DTW of a trial to a time-warped copy of itself recovers the warp."""

from __future__ import annotations

import numpy as np
import pytest

from learners.alignment import align_repetitions, aligned_task_points, reference_index_map, warping_path
from learners.errors import DatasetError


def smooth_trajectory(n, d=10, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, n)[:, None]
    freqs = rng.uniform(0.5, 2.0, size=d)
    phases = rng.uniform(0, np.pi, size=d)
    return np.sin(2 * np.pi * freqs * s + phases) + 0.3 * s


def test_dtw_recovers_a_known_time_warp():
    n = 400
    ref = smooth_trajectory(n)
    # warped copy: sample k of the copy is reference time w(k); w monotone, non-linear
    k = np.linspace(0, 1, 520)
    w = k**1.4  # slow start, fast end
    copy = np.array([np.interp(w * (n - 1), np.arange(n), ref[:, d]) for d in range(ref.shape[1])]).T
    index = reference_index_map(ref, copy)
    # for reference sample j the true matching copy index solves w(k) (n-1) = j
    true = np.interp(np.arange(n), w * (n - 1), np.arange(len(k)))
    assert np.median(np.abs(index - true)) <= 1.0
    assert np.max(np.abs(index - true)[5:-5]) <= 4.0
    assert np.all(np.diff(index) >= 0)


def test_reference_aligns_to_itself_and_task_points_follow_the_warp():
    a = smooth_trajectory(300, seed=1)
    b = smooth_trajectory(300, seed=1)[::2]  # the same movement at double speed
    maps = align_repetitions([a, b], reference=0)
    np.testing.assert_array_equal(maps[0], np.arange(300))
    assert np.max(np.abs(maps[1] - np.arange(300) / 2)) <= 2
    tp = aligned_task_points(maps[1], np.array([0, 75, 149]))
    assert np.all(np.abs(tp - np.array([0, 150, 298])) <= 3)


def test_warping_path_rejects_mismatched_series():
    with pytest.raises(DatasetError, match="same D"):
        warping_path(np.zeros((5, 2)), np.zeros((5, 3)))
