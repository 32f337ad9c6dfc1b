"""daq.rotations: the w-x-y-z convention, and every closed-form path against scipy's Rotation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from daq.rotations import (
    angles_from_mean_deg,
    axis_rotation,
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_quat,
    quat_to_matrix,
    quaternion_slerp,
    rotation_power,
    rotation_taking,
)


def _unit_quats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_quaternions_are_scalar_first() -> None:
    half = np.sqrt(0.5)
    R = quat_to_matrix(np.array([half, 0.0, 0.0, half]))  # 90° about z
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(matrix_to_quat(R), [half, 0.0, 0.0, half], atol=1e-15)


@pytest.mark.parametrize("shape", [(), (1,), (3,), (5, 3), (0,)])
def test_quat_matrix_round_trip_keeps_the_leading_shape(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(1)
    q = _unit_quats(rng, shape)
    R = quat_to_matrix(q)
    assert R.shape == shape + (3, 3)
    expected = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix().reshape(R.shape)
    np.testing.assert_allclose(R, expected, atol=1e-15)
    back = matrix_to_quat(R)
    assert back.shape == shape + (4,)
    assert np.all(back[..., 0] >= 0.0)
    np.testing.assert_allclose(back, np.where(q[..., :1] < 0, -q, q), atol=1e-12)


def test_quat_to_matrix_normalises_and_gives_nan_for_a_zero_or_nan_quaternion() -> None:
    q = np.array([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 3.0]])
    R = quat_to_matrix(q, normalise=True)
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-15)
    assert np.all(np.isnan(R[1])) and np.all(np.isnan(R[2]))
    np.testing.assert_allclose(R[3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    np.testing.assert_array_equal(quat_to_matrix(q[:1]), quat_to_matrix(q[:1], normalise=False))


def test_matrix_to_quat_is_accurate_near_half_a_turn() -> None:
    for axis in np.eye(3):
        R = Rotation.from_rotvec((np.pi - 1e-9) * axis).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-12)


@pytest.mark.parametrize("sequence", ["X", "Y", "Z", "ZXY", "ZY", "YX", "XYZ"])
def test_euler_to_matrix_is_scipys_intrinsic_euler(sequence: str) -> None:
    angles = np.random.default_rng(2).uniform(-3, 3, size=(50, len(sequence)))
    expected = Rotation.from_euler(sequence, angles).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(angles, sequence), expected, atol=1e-14)
    np.testing.assert_allclose(euler_to_matrix(angles[7], sequence), expected[7], atol=1e-14)
    if len(sequence) == 1:
        np.testing.assert_allclose(axis_rotation(sequence, angles[:, 0]), expected, atol=1e-14)


@pytest.mark.parametrize("sequence", ["ZXY", "XYZ", "YXZ"])
def test_matrix_to_euler_is_scipys_as_euler_away_from_gimbal_lock(sequence: str) -> None:
    rng = np.random.default_rng(3)
    angles = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200)])
    R = Rotation.from_euler(sequence, angles).as_matrix()
    np.testing.assert_allclose(matrix_to_euler(R, sequence), angles, atol=1e-9)
    np.testing.assert_allclose(matrix_to_euler(R, sequence), Rotation.from_matrix(R).as_euler(sequence), atol=1e-9)
    assert matrix_to_euler(R[:4].reshape(2, 2, 3, 3), sequence).shape == (2, 2, 3)


def test_matrix_to_euler_zxy_keeps_both_outer_angles_at_gimbal_lock() -> None:
    R = euler_to_matrix(np.array([0.3, np.pi / 2, 0.0]), "ZXY")
    z, x, y = matrix_to_euler(R, "ZXY")
    assert x == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(euler_to_matrix(np.array([z, x, y]), "ZXY"), R, atol=1e-12)


def test_rotation_power_takes_a_fraction_of_the_shorter_rotation() -> None:
    rng = np.random.default_rng(4)
    R = Rotation.from_quat(_unit_quats(rng, (20,)), scalar_first=True)
    quarter = rotation_power(R.as_matrix(), 0.25)
    np.testing.assert_allclose(np.linalg.matrix_power(quarter, 4), R.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(Rotation.from_matrix(quarter).magnitude(), R.magnitude() / 4, atol=1e-12)
    np.testing.assert_allclose(rotation_power(np.eye(3), 0.25), np.eye(3), atol=1e-15)
    assert rotation_power(R.as_matrix()[0], 0.5).shape == (3, 3)


def _scipy_slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    if q0 @ q1 < 0:
        q1 = -q1
    r = Rotation.from_quat(np.stack([q0, q1]), scalar_first=True)
    from scipy.spatial.transform import Slerp

    out = Slerp([0.0, 1.0], r)(u).as_quat(scalar_first=True)
    return out if out @ q0 >= 0 else -out


def test_slerp_of_one_pair_is_scipys_slerp_on_the_short_arc() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        q0, q1 = _unit_quats(rng, (2,))
        u = rng.uniform()
        expected = _scipy_slerp(q0, q1, u)
        np.testing.assert_allclose(quaternion_slerp(q0, q1, u), expected, atol=1e-12)
        np.testing.assert_allclose(quaternion_slerp(q0, -q1, u), expected, atol=1e-12)
    # close orientations (the resampler's usual case: normalised linear interpolation)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q1 = np.array([np.cos(0.01), np.sin(0.01), 0.0, 0.0])
    np.testing.assert_allclose(quaternion_slerp(q0, q1, 0.3), _scipy_slerp(q0, q1, 0.3), atol=1e-7)


def test_slerp_of_arrays_goes_through_scipy_and_agrees_with_the_pairs() -> None:
    rng = np.random.default_rng(6)
    q0, q1 = _unit_quats(rng, (30,)), _unit_quats(rng, (30,))
    u = rng.uniform(size=30)
    batch = quaternion_slerp(q0, q1, u)
    assert batch.shape == (30, 4)
    for n in range(30):
        np.testing.assert_allclose(batch[n], quaternion_slerp(q0[n], q1[n], float(u[n])), atol=1e-9)
    np.testing.assert_allclose(quaternion_slerp(q0, q1, 0.0), q0, atol=1e-12)
    assert np.all(np.sum(quaternion_slerp(q0, q1, 1.0) * q0, axis=-1) >= 0.0)


def test_rotation_taking_turns_a_onto_b_the_shortest_way() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        a, b = rng.normal(size=(2, 3))
        R = rotation_taking(a, b)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        axis = np.cross(a, b)
        np.testing.assert_allclose(R @ axis, axis, atol=1e-12)  # about a × b: nothing shorter
    np.testing.assert_allclose(rotation_taking([0, 0, 2.0], [0, 0, 1.0]), np.eye(3), atol=1e-15)
    # opposite: half a turn about a × x̂
    np.testing.assert_allclose(rotation_taking([0, 0, -1.0], [0, 0, 1.0]), np.diag([-1.0, 1.0, -1.0]), atol=1e-15)
    np.testing.assert_allclose(rotation_taking([1.0, 0, 0], [-1.0, 0, 0]), np.diag([-1.0, -1.0, 1.0]), atol=1e-15)


def test_angles_from_mean_ignore_the_quaternion_sign() -> None:
    turned = Rotation.from_rotvec([[0, 0, np.radians(5.0)], [0, 0, -np.radians(5.0)]]).as_quat(scalar_first=True)
    np.testing.assert_allclose(angles_from_mean_deg(turned), [5.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(angles_from_mean_deg(turned * [[-1.0], [2.0]]), [5.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(angles_from_mean_deg(np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]])), 0.0, atol=1e-12)
