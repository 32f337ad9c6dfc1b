"""daq.processing: streaming filters equal their batch form, zero-phase chain, cuff gravity, bias."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from daq.errors import DaqError
from daq.processing import (
    Compensation,
    KalmanVelocity,
    StreamingLowpass,
    butter_sos,
    cuff_gravity_wrenches,
    forward_difference,
    zero_phase_lowpass,
)


def test_streaming_lowpass_step_by_step_equals_one_block():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 3, 6))
    one = StreamingLowpass(4, 10.0, 100.0)
    stepped = np.array([one.step(s) for s in x])
    block = StreamingLowpass(4, 10.0, 100.0)
    blocked = np.concatenate([block.process(x[:120]), block.process(x[120:])])
    np.testing.assert_allclose(stepped, blocked, atol=1e-12)
    # and equals scipy's sosfilt started from the first sample's steady state
    sos = butter_sos(4, 10.0, 100.0)
    zi = signal.sosfilt_zi(sos)[:, :, None] * x.reshape(300, -1)[0][None, None, :]
    ref, _ = signal.sosfilt(sos, x.reshape(300, -1), axis=0, zi=zi)
    np.testing.assert_allclose(stepped.reshape(300, -1), ref, atol=1e-12)


def test_streaming_lowpass_has_no_start_up_transient_on_a_constant():
    lp = StreamingLowpass(4, 1.5, 100.0)
    out = np.array([lp.step(np.array([3.0, -1.0])) for _ in range(50)])
    np.testing.assert_allclose(out, np.tile([3.0, -1.0], (50, 1)), atol=1e-12)


def test_streaming_lowpass_attenuates_above_cutoff():
    t = np.arange(2000) / 100.0
    lp = StreamingLowpass(4, 10.0, 100.0)
    y = np.array([lp.step(np.array([np.sin(2 * np.pi * 30 * tt)])) for tt in t])[500:, 0]
    assert np.max(np.abs(y)) < 0.03  # 30 Hz is ~ -38 dB for a 4th-order 10 Hz Butterworth


def test_butter_rejects_cutoff_at_or_above_nyquist():
    with pytest.raises(DaqError, match="Nyquist"):
        butter_sos(4, 50.0, 100.0)


def test_zero_phase_lowpass_has_no_lag():
    t = np.arange(1000) / 100.0
    x = np.sin(2 * np.pi * 0.5 * t)[:, None]
    y = zero_phase_lowpass(x, 4, 10.0, 100.0)
    np.testing.assert_allclose(y[100:-100], x[100:-100], atol=1e-3)


def test_forward_difference_of_a_ramp_is_its_slope():
    q = np.outer(np.arange(10) * 0.01, np.arange(1, 4))
    np.testing.assert_allclose(forward_difference(q, 0.01), np.tile(np.arange(1, 4), (10, 1)), atol=1e-12)


def test_cuff_gravity_for_known_orientations():
    g = 9.81
    masses = np.array([0.5, 0.2, 1.0])
    coms = np.array([[0.0, 0.0, 0.02], [0.01, 0.0, 0.0], [0.0, 0.03, 0.0]])
    identity = np.tile(np.eye(3), (3, 1, 1))
    w = cuff_gravity_wrenches(identity, masses, coms)
    np.testing.assert_allclose(w[:, :3], np.outer(masses, [0, 0, -g]))
    np.testing.assert_allclose(w[1, 3:], np.cross([0.01, 0, 0], [0, 0, -0.2 * g]))
    # sensor rotated 90 degrees about world x: its y axis points down, so gravity is +y... in sensor axes
    rx = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    w = cuff_gravity_wrenches(np.tile(rx, (3, 1, 1)), masses, coms)
    np.testing.assert_allclose(w[:, :3], np.outer(masses, [0, -g, 0]), atol=1e-12)


def test_compensation_removes_gravity_offsets_and_the_variation_bias():
    rng = np.random.default_rng(3)
    comp = Compensation(
        masses=np.array([0.4, 0.3, 0.6]),
        coms=rng.normal(scale=0.02, size=(3, 3)),
        offsets=rng.normal(size=(3, 6)),
        biases={"far/internal": rng.normal(size=(3, 6))},
    )
    r = np.tile(np.eye(3), (3, 1, 1))
    applied = rng.normal(size=(3, 6))
    measured = applied + cuff_gravity_wrenches(r, comp.masses, comp.coms) + comp.offsets + comp.biases["far/internal"]
    out = comp.compensate(measured, r, comp.bias_for("far/internal"))
    np.testing.assert_allclose(out, applied, atol=1e-12)
    np.testing.assert_array_equal(comp.bias_for("never-captured"), np.zeros((3, 6)))


def test_kalman_velocity_tracks_a_constant_velocity():
    kv = KalmanVelocity(n=2, dt=0.01)
    v = np.array([0.5, -1.0])
    out = [kv.step(v * k * 0.01) for k in range(300)]
    np.testing.assert_allclose(out[-1], v, atol=1e-3)
