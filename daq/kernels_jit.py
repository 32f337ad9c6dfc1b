"""The numba kernels of daq.kernels (imported by `daq.kernels.load()` only: importing this module compiles them,
or loads them from numba's on-disk cache). Each is written as the loop a C version would be."""

from __future__ import annotations

import math

import numba
import numpy as np

_helper = numba.njit(cache=True)  # helpers: compiled for the types of their callers


@numba.njit("void(f8[:, ::1], f8[:, :, ::1], f8[::1], f8[::1])", cache=True)
def sos_step(sos: np.ndarray, z: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """scipy's ``_sosfilt`` inner loop for one sample of D channels: y = cascade(x), z (S, 2, D) updated."""
    for i in range(x.shape[0]):
        x_cur = x[i]
        for s in range(sos.shape[0]):
            x_new = sos[s, 0] * x_cur + z[s, 0, i]
            z[s, 0, i] = sos[s, 1] * x_cur - sos[s, 4] * x_new + z[s, 1, i]
            z[s, 1, i] = sos[s, 2] * x_cur - sos[s, 5] * x_new
            x_cur = x_new
        y[i] = x_cur


# ------------------------------------------------------------------------------------------------ MVN
@_helper
def _zxy_matrix(z: float, x: float, y: float, out: np.ndarray) -> None:
    """Rz(z)·Rx(x)·Ry(y) into out (3, 3)."""
    cz, sz = math.cos(z), math.sin(z)
    cx, sx = math.cos(x), math.sin(x)
    cy, sy = math.cos(y), math.sin(y)
    out[0, 0] = cz * cy - sz * sx * sy
    out[0, 1] = -sz * cx
    out[0, 2] = cz * sy + sz * sx * cy
    out[1, 0] = sz * cy + cz * sx * sy
    out[1, 1] = cz * cx
    out[1, 2] = sz * sy - cz * sx * cy
    out[2, 0] = -cx * sy
    out[2, 1] = sx
    out[2, 2] = cx * cy


@_helper
def _matmul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@_helper
def _decompose_groups(
    trunk: np.ndarray, clav: np.ndarray, shoulder: np.ndarray, elbow: np.ndarray, q: np.ndarray
) -> None:
    """daq.body.mvn._q_from_group_rotations without offsets: trunk and shoulder ZXY, clavicle YX, elbow ZY."""
    q[0] = math.atan2(-trunk[0, 1], trunk[1, 1])
    q[1] = math.atan2(trunk[2, 1], math.hypot(trunk[2, 0], trunk[2, 2]))
    q[2] = math.atan2(-trunk[2, 0], trunk[2, 2])
    q[3] = math.atan2(-clav[2, 0], clav[0, 0])
    q[4] = math.atan2(-clav[1, 2], clav[1, 1])
    q[5] = math.atan2(-shoulder[0, 1], shoulder[1, 1])
    q[6] = math.atan2(shoulder[2, 1], math.hypot(shoulder[2, 0], shoulder[2, 2]))
    q[7] = math.atan2(-shoulder[2, 0], shoulder[2, 2])
    q[8] = math.atan2(-elbow[0, 1], elbow[1, 1])
    q[9] = math.atan2(-elbow[2, 0], elbow[2, 2])


@numba.njit("b1(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1])", cache=True)
def q_from_joint_angles(deg: np.ndarray, signs: np.ndarray, offsets: np.ndarray, q: np.ndarray) -> bool:
    """One MVN sample's joint angles (7, 3) deg, rows jL5S1, jL4L3, jL1T12, jT9T8, jRightT4Shoulder,
    jRightShoulder, jRightElbow, each (x, y, z) meaning Rz(z)·Rx(x)·Ry(y), times signs (7, 3) -> q (10,)."""
    for i in range(7):
        for k in range(3):
            if not math.isfinite(deg[i, k]):
                return False
    R = np.empty((7, 3, 3))
    for i in range(7):
        rad = math.pi / 180.0
        _zxy_matrix(deg[i, 2] * rad * signs[i, 2], deg[i, 0] * rad * signs[i, 0], deg[i, 1] * rad * signs[i, 1], R[i])
    t1 = np.empty((3, 3))
    t2 = np.empty((3, 3))
    _matmul3(R[0], R[1], t1)
    _matmul3(t1, R[2], t2)
    _matmul3(t2, R[3], t1)
    _decompose_groups(t1, R[4], R[5], R[6], q)
    for j in range(10):
        q[j] += offsets[j]
    return True


@_helper
def _unit_quat_matrix(w: float, x: float, y: float, z: float, out: np.ndarray) -> None:
    """The rotation of the quaternion (w, x, y, z) of norm 1 into out (3, 3) (scipy's formula)."""
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    out[0, 0] = x2 - y2 - z2 + w2
    out[1, 0] = 2 * (xy + zw)
    out[2, 0] = 2 * (xz - yw)
    out[0, 1] = 2 * (xy - zw)
    out[1, 1] = -x2 + y2 - z2 + w2
    out[2, 1] = 2 * (yz + xw)
    out[0, 2] = 2 * (xz + yw)
    out[1, 2] = 2 * (yz - xw)
    out[2, 2] = -x2 - y2 + z2 + w2


@numba.njit("void(f8[:, ::1], f8[:, :, ::1])", cache=True)
def quat_to_matrix_small(quats: np.ndarray, out: np.ndarray) -> None:
    for n in range(quats.shape[0]):
        w, x, y, z = quats[n, 0], quats[n, 1], quats[n, 2], quats[n, 3]
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not norm > 0.0 or not math.isfinite(norm):
            for i in range(3):
                for j in range(3):
                    out[n, i, j] = math.nan
            continue
        _unit_quat_matrix(w / norm, x / norm, y / norm, z / norm, out[n])


@numba.njit("b1(f8[:, ::1], f8[::1], f8[::1])", cache=True)
def q_from_segment_quats(quats: np.ndarray, offsets: np.ndarray, q: np.ndarray) -> bool:
    """One MVN sample's world←segment quaternions (5, 4) w-x-y-z of Pelvis, T8, RightShoulder, RightUpperArm,
    RightForeArm -> q (10,); False for a norm below 1e-6 or not finite (the caller's checks then say why)."""
    # world←ISB segment = world←MVN segment · Rx(+90°): columns (x, y, z) -> (x, z, -y)
    isb = np.empty((5, 3, 3))
    m = np.empty((3, 3))
    for n in range(5):
        w, x, y, z = quats[n, 0], quats[n, 1], quats[n, 2], quats[n, 3]
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not (norm >= 1e-6 and math.isfinite(norm)):
            return False
        _unit_quat_matrix(w / norm, x / norm, y / norm, z / norm, m)
        for i in range(3):
            isb[n, i, 0] = m[i, 0]
            isb[n, i, 1] = m[i, 2]
            isb[n, i, 2] = -m[i, 1]
    rel = np.empty((4, 3, 3))
    for g in range(4):  # parent^T · child for (1, 5), (5, 8), (8, 9), (9, 10)
        a, b = isb[g], isb[g + 1]
        for i in range(3):
            for j in range(3):
                rel[g, i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]
    _decompose_groups(rel[0], rel[1], rel[2], rel[3], q)
    for j in range(10):
        q[j] += offsets[j]
    return True


@numba.njit(
    "void(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8[::1], f8[:, ::1], f8[::1], f8[:, ::1])", cache=True
)
def compensate(
    w: np.ndarray,
    offsets: np.ndarray,
    bias: np.ndarray,
    r_world_sensor: np.ndarray,
    masses: np.ndarray,
    coms: np.ndarray,
    gravity: np.ndarray,
    out: np.ndarray,
) -> None:
    """daq.processing.Compensation.compensate of one tick: out (S, 6) = w − offsets − bias − cuff gravity
    (F = m Rᵀg, T = c × F; none when every mass is 0, whatever R holds), the same operations in the same order."""
    has_mass = False
    for s in range(masses.shape[0]):
        if masses[s] != 0.0:
            has_mass = True
    for s in range(w.shape[0]):
        for k in range(6):
            out[s, k] = w[s, k] - offsets[s, k] - bias[s, k]
        if has_mass:
            R = r_world_sensor[s]
            m = masses[s]
            f0 = m * (R[0, 0] * gravity[0] + R[1, 0] * gravity[1] + R[2, 0] * gravity[2])
            f1 = m * (R[0, 1] * gravity[0] + R[1, 1] * gravity[1] + R[2, 1] * gravity[2])
            f2 = m * (R[0, 2] * gravity[0] + R[1, 2] * gravity[1] + R[2, 2] * gravity[2])
            c0, c1, c2 = coms[s, 0], coms[s, 1], coms[s, 2]
            out[s, 0] -= f0
            out[s, 1] -= f1
            out[s, 2] -= f2
            out[s, 3] -= c1 * f2 - c2 * f1
            out[s, 4] -= c2 * f0 - c0 * f2
            out[s, 5] -= c0 * f1 - c1 * f0


@numba.njit("void(f8[:], f8[:], f8, f8[::1])", cache=True)
def slerp_pair(q0: np.ndarray, q1: np.ndarray, u: float, out: np.ndarray) -> None:
    """daq.rotations.quaternion_slerp of one pair (the closed form there, compiled)."""
    dot = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
    sign = 1.0
    if dot < 0.0:  # the shorter arc
        sign = -1.0
        dot = -dot
    if dot > 0.9995:
        norm = 0.0
        for k in range(4):
            out[k] = q0[k] + u * (sign * q1[k] - q0[k])
            norm += out[k] * out[k]
        norm = math.sqrt(norm)
        for k in range(4):
            out[k] /= norm
        return
    theta = math.acos(min(dot, 1.0))
    s = math.sin(theta)
    a = math.sin((1.0 - u) * theta) / s
    b = math.sin(u * theta) / s
    for k in range(4):
        out[k] = a * q0[k] + b * (sign * q1[k])
