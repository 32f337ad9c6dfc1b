"""Cuff gravity identification (pure): exact recovery, pose-set conditioning, refusals with the poses to add."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.errors import CalibrationError, CaptureRefused
from calibration.gravity import (
    CANDIDATE_POSES,
    GRAVITY,
    MAX_CONDITION,
    check_pose_set,
    condition_number,
    default_poses,
    design_matrix,
    identify_cuff,
    suggest_poses,
)
from daq.calibration_file import Calibration, load_calibration, save_calibration
from daq.processing import cuff_gravity_wrenches
from daq.rotations import quat_to_matrix


def gravity_of(rotations: np.ndarray) -> np.ndarray:
    return np.einsum("kji,j->ki", rotations, GRAVITY)


def readings(rotations: np.ndarray, mass: float, com: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """What the sensor reads (K, 6): the cuff weight as daq.processing computes it, plus the offsets."""
    weight = cuff_gravity_wrenches(rotations[:, None], np.array([mass]), com[None])[:, 0]
    return weight + offset


def pose_rotations(poses, rng) -> np.ndarray:
    return np.stack([p.rotation(rng.uniform(-np.pi, np.pi)) for p in poses])


def test_design_matrix_reproduces_the_processing_chains_cuff_weight() -> None:
    rng = np.random.default_rng(1)
    rot = quat_to_matrix(rng.normal(size=(7, 4)))
    mass, com, offset = 0.3, np.array([0.01, -0.02, 0.03]), rng.normal(size=6)
    x = np.concatenate([[mass], mass * com, offset])
    assert np.allclose(design_matrix(gravity_of(rot)) @ x, readings(rot, mass, com, offset).reshape(-1))


def test_default_pose_sets_are_well_conditioned_and_hold_the_pose_they_name() -> None:
    for n in range(4, len(CANDIDATE_POSES) + 1):
        poses = default_poses(n)
        assert condition_number(np.array([p.gravity_sensor() for p in poses])) < 2.0
    for pose in CANDIDATE_POSES:
        r = pose.rotation(0.7)
        assert np.allclose(r.T @ r, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        assert np.allclose(r @ np.array(pose.up), [0.0, 0.0, 1.0])  # the named axis points up
    with pytest.raises(CalibrationError, match="4-14"):
        default_poses(3)


def test_noise_free_readings_are_recovered_exactly() -> None:
    rng = np.random.default_rng(2)
    rot = pose_rotations(default_poses(), rng)
    com, offset = np.array([0.004, -0.003, -0.018]), np.array([1.0, -2.0, 0.5, 0.03, -0.01, 0.02])
    fit = identify_cuff(gravity_of(rot), readings(rot, 0.22, com, offset), "clavicle")
    assert fit.mass_kg == pytest.approx(0.22, rel=1e-9)
    assert np.allclose(fit.com_m, com, atol=1e-9) and np.allclose(fit.offset, offset, atol=1e-9)
    assert fit.residual_force_n < 1e-9 and fit.residual_torque_nm < 1e-9
    assert 1.0 <= fit.condition_number < 2.0 and fit.n_poses == 10


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(6, 14),
    mass=st.floats(0.05, 3.0),
    com=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
)
def test_any_accepted_random_pose_set_recovers_the_cuff(seed, n, mass, com) -> None:
    rng = np.random.default_rng(seed)
    rot = quat_to_matrix(rng.normal(size=(n, 4)))
    g = gravity_of(rot)
    com = np.array(com)
    offset = rng.normal(size=6)
    try:
        fit = identify_cuff(g, readings(rot, mass, com, offset))
    except CaptureRefused as exc:  # only a genuinely ill-conditioned random set may be refused
        assert condition_number(g) > MAX_CONDITION, str(exc)
        return
    assert fit.mass_kg == pytest.approx(mass, rel=1e-7)
    assert np.allclose(fit.com_m, com, atol=1e-7)


def test_two_poses_are_refused_naming_a_pose_that_fixes_it() -> None:
    g = np.array([p.gravity_sensor() for p in CANDIDATE_POSES[:1] + CANDIDATE_POSES[3:4]])  # +z up, -z up
    assert not np.isfinite(condition_number(g))
    with pytest.raises(CaptureRefused, match=r"forearm.*rank deficient.*add a pose with the sensor's [+-][xy] axis"):
        check_pose_set(g, sensor="forearm")
    added = np.vstack([g] + [p.gravity_sensor() for p in suggest_poses(g)])
    assert condition_number(added) <= MAX_CONDITION


def test_small_tilts_about_one_pose_are_refused_and_the_suggestions_suffice() -> None:
    tilts = np.radians([0.0, 8.0, 15.0])
    ups = [(np.sin(a), 0.0, np.cos(a)) for a in tilts] + [(0.0, np.sin(0.2), np.cos(0.2))]
    g = -9.81 * np.array(ups)
    with pytest.raises(CaptureRefused, match=r"condition number \d+.*add a pose with the sensor's") as info:
        identify_cuff(g, np.zeros((4, 6)), "upper_arm")
    assert "upper_arm" in str(info.value)
    suggestions = suggest_poses(g)
    assert suggestions and condition_number(np.vstack([g] + [p.gravity_sensor() for p in suggestions])) <= MAX_CONDITION


def test_a_cuff_without_weight_is_refused() -> None:
    rng = np.random.default_rng(3)
    rot = pose_rotations(default_poses(), rng)
    with pytest.raises(CaptureRefused, match="is the cuff mounted"):
        identify_cuff(gravity_of(rot), readings(rot, 0.0, np.zeros(3), np.ones(6)))


def test_bad_shapes_and_non_finite_values_are_calibration_errors() -> None:
    with pytest.raises(CalibrationError, match=r"\(K, 3\) gravity and \(K, 6\) wrenches"):
        identify_cuff(np.zeros((5, 3)), np.zeros((4, 6)))
    g = np.array([p.gravity_sensor() for p in default_poses()])
    w = np.zeros((10, 6))
    w[2, 1] = np.nan
    with pytest.raises(CalibrationError, match="non-finite"):
        identify_cuff(g, w)


def test_a_fit_goes_into_the_calibration_file_and_back(tmp_path) -> None:
    rng = np.random.default_rng(4)
    rot = pose_rotations(default_poses(12), rng)
    com, offset = np.array([-0.006, 0.002, -0.025]), rng.normal(size=6) * 0.1
    fit = identify_cuff(gravity_of(rot), readings(rot, 0.34, com, offset), "upper_arm")
    path = tmp_path / "cal.toml"
    save_calibration(fit.apply_to(Calibration()), path)
    cal = load_calibration(path)
    assert cal.cuff_mass_kg("upper_arm") == pytest.approx(0.34)
    assert np.allclose(cal.cuff_com_m("upper_arm"), com) and np.allclose(cal.offset("upper_arm"), offset)
    measured = cal.cuff("upper_arm").gravity.measured
    assert "12 poses" in measured.method and measured.condition_number == pytest.approx(fit.condition_number)
