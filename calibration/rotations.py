"""Quaternion helpers for the calibration procedures (w-x-y-z, world←sensor)."""

from __future__ import annotations

import numpy as np

from daq.rotations import matrix_to_quat
from daq.rotations import quat_to_matrix as _quat_to_matrix

__all__ = ["angles_from_mean_deg", "matrix_to_quat", "quat_to_matrix", "rotation_taking"]


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) w-x-y-z, normalised first -> rotations (..., 3, 3)."""
    return _quat_to_matrix(quat, normalise=True)


def rotation_taking(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) R with R a = b for unit vectors a, b (3,)."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        # opposite vectors: half a turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def angles_from_mean_deg(quats: np.ndarray) -> np.ndarray:
    """Angle (deg) of each orientation from the window's mean orientation. quats: (N, 4) -> (N,).

    The mean is the principal eigenvector of Σ q qᵀ, which ignores the q / −q sign ambiguity.
    """
    q = np.asarray(quats, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]
    cos_half = np.clip(np.abs(q @ mean), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(cos_half))
