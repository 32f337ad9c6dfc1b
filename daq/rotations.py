"""Rotations for every room, over scipy's `Rotation`: quaternions are w-x-y-z (scalar first), batched over leading dims.

This module is the project's one rotation library: the other rooms convert, compose and
interpolate rotations through it, not by hand. It fixes the conventions scipy leaves open:
quaternions scalar first, returned with w >= 0 (`matrix_to_quat`) or on the side of the first one
(`quaternion_slerp`); Euler angles intrinsic (upper-case sequence, "ZXY" is Rz·Rx·Ry, the MVN and
ISB order); radians.

scipy costs 15-30 µs per call whatever the size (bench/rotations.py has the figures). Three paths avoid
it, each checked against scipy in tests/daq/test_rotations.py:

* `quat_to_matrix` of up to 256 quaternions once `daq.kernels` is loaded (compiled: the daemon converts
  its trackers' three per tick; scipy's formula, to ~1e-16).
* `quaternion_slerp` of one pair (the 100 Hz resampler interpolates each tracker once per tick:
  ~5 µs, ~200 µs through `Rotation`; compiled once `daq.kernels` is loaded); arrays go through scipy.
* `axis_rotation` / `euler_to_matrix` / `matrix_to_euler(R, "ZXY")`, which one MVN sample needs
  ~30 times: closed form is faster at every size (scipy's `from_euler` takes 1.3 µs a rotation
  in batches), and at gimbal lock scipy's `as_euler` warns and zeroes the third angle, where
  the body model keeps both. Other Euler sequences go through scipy.

scipy is imported on first use: `import scipy.spatial` takes ~0.3 s, and light modules (daq.config)
import this one.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from daq import kernels

_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}
_IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


@functools.cache
def _rotation() -> Any:
    from scipy.spatial.transform import Rotation

    return Rotation


def quat_to_matrix(quat: Any, normalise: bool = False) -> np.ndarray:
    """Quaternions (..., 4) w-x-y-z -> rotations (..., 3, 3).

    Every quaternion is normalised first (scipy does); `normalise` is accepted for the callers that
    ask for it and changes nothing. A zero or NaN quaternion gives a NaN matrix (scipy would raise).
    """
    q = np.asarray(quat, dtype=np.float64)
    flat = q.reshape(-1, 4) if q.ndim != 2 else q
    compiled = kernels.quat_to_matrix_small  # once daq.kernels is loaded: the daemon's three per tick
    if compiled is not None and 0 < flat.shape[0] <= 256 and flat.shape[-1] == 4:
        out = np.empty((flat.shape[0], 3, 3))
        compiled(np.ascontiguousarray(flat), out)
        return out.reshape(q.shape[:-1] + (3, 3))
    R = _rotation()
    try:
        out = R.from_quat(flat, scalar_first=True).as_matrix()
    except ValueError:  # zero or NaN norm somewhere: NaN for those rows, the others converted
        with np.errstate(invalid="ignore", over="ignore"):
            bad = ~(np.linalg.norm(flat, axis=-1) > 0.0)
        if not bad.any():
            raise
        out = R.from_quat(np.where(bad[:, None], _IDENTITY_QUAT, flat), scalar_first=True).as_matrix()
        out[bad] = np.nan
    return out.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: Any) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) w-x-y-z with w >= 0.

    R must be a rotation (orthonormal, det +1): it is not re-orthogonalised, only the quaternion is
    normalised (Shepperd's method, accurate near 180°).
    """
    m = np.asarray(R, dtype=np.float64)
    flat = m.reshape(-1, 3, 3) if m.ndim != 3 else m
    quat = _rotation().from_matrix(flat, assume_valid=True).as_quat(canonical=True, scalar_first=True)
    return quat.reshape(m.shape[:-2] + (4,))


def axis_rotation(axis: str, angle: Any) -> np.ndarray:
    """Rotation about the coordinate axis "X", "Y" or "Z": angle (...,) rad -> (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    k = _AXIS_INDEX[axis]
    i, j = (k + 1) % 3, (k + 2) % 3
    out[..., k, k] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def euler_to_matrix(angles: Any, sequence: str) -> np.ndarray:
    """Intrinsic Euler angles -> rotations: R = Rot(seq[0], a[..., 0]) · Rot(seq[1], a[..., 1]) ...

    angles (..., len(sequence)) rad, sequence of 1-3 axes from "XYZ" (as scipy's upper case) -> (..., 3, 3).
    """
    angles = np.asarray(angles, dtype=float)
    out = axis_rotation(sequence[0], angles[..., 0])
    for n, axis in enumerate(sequence[1:], start=1):
        out = out @ axis_rotation(axis, angles[..., n])
    return out


def matrix_to_euler(R: Any, sequence: str = "ZXY") -> np.ndarray:
    """Rotations (..., 3, 3) -> intrinsic Euler angles (..., 3) rad in `sequence` (3 axes, upper case).

    "ZXY" (R = Rz(z)·Rx(x)·Ry(y)) gives (z, x, y) with x in [-π/2, π/2], and stays defined at
    gimbal lock; other sequences are scipy's `as_euler`.
    """
    R = np.asarray(R, dtype=np.float64)
    if sequence == "ZXY":
        x = np.arctan2(R[..., 2, 1], np.hypot(R[..., 2, 0], R[..., 2, 2]))
        z = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
        y = np.arctan2(-R[..., 2, 0], R[..., 2, 2])
        return np.stack([z, x, y], axis=-1)
    flat = R.reshape(-1, 3, 3)
    angles = _rotation().from_matrix(flat, assume_valid=True).as_euler(sequence)
    return angles.reshape(R.shape[:-2] + (3,))


def rotation_power(R: Any, t: float) -> np.ndarray:
    """R^t: the fraction t of R about its own axis, the shorter way (angle in [0, π]): (..., 3, 3) -> (..., 3, 3)."""
    m = np.asarray(R, dtype=np.float64)
    Rot = _rotation()
    rotvec = Rot.from_matrix(m.reshape(-1, 3, 3), assume_valid=True).as_rotvec()
    return Rot.from_rotvec(t * rotvec).as_matrix().reshape(m.shape)


def quaternion_slerp(q0: Any, q1: Any, u: Any) -> np.ndarray:
    """Spherical interpolation from q0 (u = 0) to q1 (u = 1) along the shorter arc.

    q0, q1: unit quaternions (4,) or (..., 4) w-x-y-z; u: scalar or (...) in [0, 1]. Returns (..., 4)
    on q0's side (q · q0 >= 0), so that q1 and -q1 give the same result.
    """
    if not (type(q0) is np.ndarray and type(q1) is np.ndarray and type(u) is float):
        q0 = np.asarray(q0, dtype=np.float64)
        q1 = np.asarray(q1, dtype=np.float64)
        u = float(u) if np.ndim(u) == 0 else np.asarray(u, dtype=np.float64)
    if q0.shape == q1.shape == (4,) and type(u) is float:
        # one pair, closed form: the resampler's call (three per tick), ~50 times cheaper than Rotation's
        compiled = kernels.slerp_pair  # once daq.kernels is loaded: the same closed form, compiled
        if compiled is not None and q0.dtype == q1.dtype == np.float64:
            out = np.empty(4)
            compiled(q0, q1, u, out)
            return out
        dot = float(np.dot(q0, q1))
        if dot < 0.0:  # the shorter arc
            q1 = -q1
            dot = -dot
        if dot > 0.9995:
            out = q0 + u * (q1 - q0)
            return out / math.sqrt(float(out @ out))  # what np.linalg.norm computes, without its overhead
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        return (math.sin((1.0 - u) * theta) / s) * q0 + (math.sin(u * theta) / s) * q1
    Rot = _rotation()
    q0, q1 = np.broadcast_arrays(q0, q1)
    lead = q0.shape[:-1]
    r0 = Rot.from_quat(q0.reshape(-1, 4), scalar_first=True)
    step = (r0.inv() * Rot.from_quat(q1.reshape(-1, 4), scalar_first=True)).as_rotvec()  # angle in [0, π]
    u = np.broadcast_to(np.asarray(u, dtype=np.float64), lead).reshape(-1, 1)
    out = (r0 * Rot.from_rotvec(u * step)).as_quat(scalar_first=True).reshape(lead + (4,))
    return np.where(np.sum(out * q0, axis=-1, keepdims=True) < 0.0, -out, out)


def rotation_taking(a: Any, b: Any) -> np.ndarray:
    """The smallest rotation (3, 3) R with R a = b, for directions a, b (3,) (any length).

    Opposite directions: half a turn about the axis a × x̂ (a × ŷ if a is along x).
    """
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    axis = np.cross(a, b)
    sin = float(np.linalg.norm(axis))
    cos = float(np.dot(a, b))
    if cos < -1.0 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        rotvec = math.pi * axis / np.linalg.norm(axis)
    elif sin < 1e-300:
        rotvec = np.zeros(3)
    else:
        rotvec = math.atan2(sin, cos) * axis / sin
    return _rotation().from_rotvec(rotvec).as_matrix()


def angles_from_mean_deg(quats: Any) -> np.ndarray:
    """Angle (deg) of each orientation from the mean orientation: quats (N, 4) w-x-y-z (any norm) -> (N,).

    The mean is scipy's (the principal eigenvector of Σ q qᵀ), which ignores the q / -q ambiguity.
    """
    r = _rotation().from_quat(np.asarray(quats, dtype=np.float64).reshape(-1, 4), scalar_first=True)
    return np.degrees((r.mean().inv() * r).magnitude())


__all__ = [
    "angles_from_mean_deg",
    "axis_rotation",
    "euler_to_matrix",
    "matrix_to_euler",
    "matrix_to_quat",
    "quat_to_matrix",
    "quaternion_slerp",
    "rotation_power",
    "rotation_taking",
]
