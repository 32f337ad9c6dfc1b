"""Stillness detection and the stationary bias capture on synthetic windows (the pure functions)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.bias import stationary_bias
from calibration.errors import CalibrationError, CaptureRefused
from calibration.stillness import StillnessThresholds, assess_stillness, first_movement
from daq.calibration_file import Calibration
from daq.processing import Compensation, cuff_gravity_wrenches
from daq.rotations import angles_from_mean_deg, matrix_to_quat, quat_to_matrix

SENSORS = ("clavicle", "upper_arm", "forearm")
RATE = 100.0
NOISE = np.array([0.08] * 3 + [0.003] * 3)
MASSES = np.array([0.22, 0.34, 0.29])
COMS = np.array([[0.004, -0.003, -0.018], [-0.006, 0.002, -0.025], [0.003, 0.005, -0.022]])


def still_record(n: int, rng: np.random.Generator, bias: np.ndarray):
    """n samples of three still cuffs in random fixed orientations: weight + bias + noise."""
    quats = np.broadcast_to(rng.normal(size=(1, 3, 4)), (n, 3, 4)).copy()
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    weight = cuff_gravity_wrenches(quat_to_matrix(quats), MASSES, COMS)
    return weight + bias + rng.normal(size=(n, 3, 6)) * NOISE, quats


def rotate_about_x(quats: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Each (N, S, 4) orientation turned by angle (N,) about the world x axis."""
    c, s = np.cos(angle_rad / 2), np.sin(angle_rad / 2)
    w, x, y, z = np.moveaxis(quats, -1, 0)
    c, s = c[:, None], s[:, None]
    return np.stack([c * w - s * x, c * x + s * w, c * y - s * z, c * z + s * y], axis=-1)


def test_rotation_helpers_round_trip_and_measure_angles() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    back = np.array([matrix_to_quat(r) for r in quat_to_matrix(q)])
    assert np.allclose(back, q, atol=1e-12)
    turned = rotate_about_x(np.tile([1.0, 0, 0, 0], (2, 1, 1)), np.radians([0.0, 10.0]))[:, 0]
    assert np.allclose(angles_from_mean_deg(turned), [5.0, 5.0], atol=1e-6)
    assert np.allclose(angles_from_mean_deg(np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]])), 0.0)  # q ≡ −q


def test_sensor_noise_is_still_and_the_readout_shows_every_cuff() -> None:
    w, q = still_record(100, np.random.default_rng(1), np.zeros((3, 6)))
    verdict = assess_stillness(w, q, SENSORS)
    assert verdict.still and verdict.reasons == []
    line = verdict.readout()
    assert line.startswith("still") and all(name in line for name in SENSORS)
    assert verdict.sensors[2].force_sd_n == pytest.approx(0.08, rel=0.25)


def test_a_push_on_one_cuff_and_a_turn_of_another_are_named() -> None:
    w, q = still_record(100, np.random.default_rng(2), np.zeros((3, 6)))
    w[50:, 1, 2] += 3.0  # someone leans on the upper-arm cuff
    q = q.copy()
    q[:, 2] = rotate_about_x(q[:, 2:3], np.linspace(0.0, np.radians(8.0), 100))[:, 0]  # the forearm turns
    verdict = assess_stillness(w, q, SENSORS)
    assert not verdict.still and verdict.readout().startswith("moving")
    assert any(r.startswith("upper_arm: force SD") for r in verdict.reasons)
    assert any(r.startswith("forearm: orientation moved") for r in verdict.reasons)
    assert not any(r.startswith("clavicle") for r in verdict.reasons)


def test_first_movement_finds_when_the_wearer_moved() -> None:
    w, q = still_record(500, np.random.default_rng(3), np.zeros((3, 6)))
    assert first_movement(w, q, SENSORS, RATE) is None
    w[320:340, 0, :3] += 5.0
    start, verdict = first_movement(w, q, SENSORS, RATE)
    assert 2.0 <= start <= 3.4 and "clavicle" in verdict.reasons[0]


def test_thresholds_and_shapes_are_checked() -> None:
    with pytest.raises(CalibrationError, match="force_sd_n: expected a number > 0"):
        StillnessThresholds(force_sd_n=0.0)
    with pytest.raises(CalibrationError, match=r"expected wrenches \(N, 3, 6\)"):
        assess_stillness(np.zeros((10, 2, 6)), np.zeros((10, 2, 4)), SENSORS)
    with pytest.raises(CalibrationError, match="at least 2 samples"):
        assess_stillness(np.zeros((1, 3, 6)), np.ones((1, 3, 4)), SENSORS)


def test_the_capture_removes_the_cuff_weight_and_recovers_the_bias_within_the_noise() -> None:
    rng = np.random.default_rng(4)
    bias = rng.normal(size=(3, 6)) * np.array([2.0] * 3 + [0.05] * 3)
    w, q = still_record(500, rng, bias)
    cal = Calibration()
    for i, name in enumerate(SENSORS):
        cal = cal.with_gravity(name, MASSES[i], COMS[i], np.zeros(6))
    capture = stationary_bias(w, q, SENSORS, RATE, Compensation.from_calibration(cal, SENSORS, biases=False))
    assert np.all(np.abs(capture.bias - bias) < NOISE / np.sqrt(500) * 4)
    assert np.allclose(capture.sd, NOISE, rtol=0.2) and capture.n_samples == 500 and capture.seconds == 5.0
    written = capture.apply_to(cal, "V2")
    assert np.allclose(written.bias_for("V2", SENSORS), capture.bias)
    assert written.variations["V2"]["forearm"].measured.residual == pytest.approx(capture.sd[2].max())
    # without the cuff weights, what is left is weight + bias: the capture is the plain mean
    plain = stationary_bias(w, q, SENSORS, RATE)
    assert np.allclose(plain.bias, w.mean(axis=0))


def test_a_capture_during_which_the_wearer_moved_is_refused_with_the_reason() -> None:
    w, q = still_record(500, np.random.default_rng(5), np.zeros((3, 6)))
    q = q.copy()
    angle = np.where(np.arange(500) > 250, np.radians(20.0), 0.0)
    q[:, 0] = rotate_about_x(q[:, 0:1], angle)[:, 0]
    with pytest.raises(CaptureRefused, match=r"the wearer moved 2\.\d-3\.\d s into the 5\.0 s window.*clavicle"):
        stationary_bias(w, q, SENSORS, RATE)
