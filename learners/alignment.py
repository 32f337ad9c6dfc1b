"""Temporal alignment of one variation's repetitions: DTW of the joint kinematics onto a reference trial.

The paper (section 3, Segmentation and Alignment) aligns every repetition of a
variation to a randomly chosen reference repetition by DTW on the joint
kinematics, takes the torques along the warping path, and normalises time to
[0, 1]. Here the kinematics are standardised per DOF (over the variation)
before DTW, so a joint with a small range still counts, and the warping path
comes from dtaidistance's C implementation.

``reference_index_map(ref_q, q)`` returns, for every reference sample j, the
trial sample matched to it (the median of the path entries at j), so the
aligned trial has exactly the reference's J_ζ samples.
"""

from __future__ import annotations

import numpy as np

from learners.errors import DatasetError


def warping_path(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DTW warping path between a (J, D) and b (K, D): (L, 2) int pairs (i into a, k into b), C implementation."""
    from dtaidistance import dtw_ndim

    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or len(a) < 2 or len(b) < 2:
        raise DatasetError(f"DTW: expected two (N >= 2, D) series with the same D, got {a.shape} and {b.shape}")
    path = dtw_ndim.warping_path(a, b, use_c=True)
    return np.asarray(path, dtype=np.int64)


def reference_index_map(ref_q: np.ndarray, q: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
    """For each of the J reference samples, the index of the matched sample of q (K, D). Returns (J,) int.

    scale: (D,) per-DOF divisor applied to both series before DTW (default: no scaling).
    """
    ref_q = np.asarray(ref_q, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if scale is not None:
        scale = np.where(np.asarray(scale) > 0, scale, 1.0)
        ref_q, q = ref_q / scale, q / scale
    path = warping_path(ref_q, q)
    j, k = path[:, 0], path[:, 1]
    index = np.empty(len(ref_q), dtype=np.int64)
    # path entries are sorted by j; each reference sample has a contiguous run of matches
    starts = np.searchsorted(j, np.arange(len(ref_q)), side="left")
    ends = np.searchsorted(j, np.arange(len(ref_q)), side="right")
    for r, (s, e) in enumerate(zip(starts, ends, strict=True)):
        index[r] = k[(s + e - 1) // 2]
    return index


def align_repetitions(qs: list[np.ndarray], reference: int) -> list[np.ndarray]:
    """Index maps aligning every repetition's q (K_r, D) to repetition `reference`; the reference maps to itself."""
    if not 0 <= reference < len(qs):
        raise DatasetError(f"alignment: reference {reference} out of range for {len(qs)} repetitions")
    stacked = np.concatenate(qs, axis=0)
    scale = stacked.std(axis=0)
    ref = qs[reference]
    maps = []
    for r, q in enumerate(qs):
        if r == reference:
            maps.append(np.arange(len(ref), dtype=np.int64))
        else:
            maps.append(reference_index_map(ref, q, scale))
    return maps


def aligned_task_points(index_map: np.ndarray, task_points: np.ndarray) -> np.ndarray:
    """Where a trial's own task-point samples land on the reference time axis (nearest matched reference sample)."""
    index_map = np.asarray(index_map)
    out = np.empty(len(task_points), dtype=np.int64)
    for p, tp in enumerate(np.asarray(task_points)):
        out[p] = int(np.argmin(np.abs(index_map - tp)))
    # keep them ordered even where the path is flat
    return np.maximum.accumulate(out)
