"""Stationary bias capture: the mean gravity-compensated wrench of each cuff while the wearer holds still."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calibration.errors import CalibrationError, CaptureRefused
from calibration.stillness import DEFAULT_THRESHOLDS, Stillness, StillnessThresholds, first_movement
from daq.calibration_file import Calibration
from daq.processing import Compensation
from daq.rotations import quat_to_matrix


@dataclass(frozen=True)
class BiasCapture:
    """One capture: bias (S, 6) N, N·m per sensor (sensor frames), per-axis SD (S, 6), sample count."""

    sensors: tuple[str, ...]
    bias: np.ndarray
    sd: np.ndarray
    n_samples: int
    seconds: float

    def by_sensor(self) -> dict[str, np.ndarray]:
        return {name: self.bias[i] for i, name in enumerate(self.sensors)}

    @property
    def residual(self) -> float:
        """The largest per-axis SD over the window (what the calibration file records)."""
        return float(self.sd.max())

    def apply_to(self, cal: Calibration, variation: str) -> Calibration:
        """`cal` with this capture as `variation`'s bias (each sensor with its own largest axis SD)."""
        for i, name in enumerate(self.sensors):
            cal = cal.with_bias(
                variation,
                {name: self.bias[i]},
                method=f"stationary mean of the gravity-compensated wrench, {self.seconds:g} s",
                residual=float(self.sd[i].max()),
            )
        return cal


def stationary_bias(
    wrenches: np.ndarray,
    quats: np.ndarray,
    sensors: Sequence[str],
    rate_hz: float,
    compensation: Compensation | None = None,
    thresholds: StillnessThresholds = DEFAULT_THRESHOLDS,
) -> BiasCapture:
    """Average the gravity-compensated wrench over the whole record; refuse it if the wearer moved.

    wrenches: (N, S, 6) raw N, N·m on a grid of `rate_hz`; quats: (N, S, 4) w-x-y-z world←sensor
    (the cuff trackers). Compensation removes cuff weight and offsets (daq.processing.Compensation,
    sensors in its order); the bias is what remains. Raises CaptureRefused naming the sensor, the
    figure and when in the window it moved.
    """
    w = np.asarray(wrenches, dtype=np.float64)
    q = np.asarray(quats, dtype=np.float64)
    sensors = tuple(sensors)
    if w.ndim != 3 or w.shape[1:] != (len(sensors), 6) or q.shape != (w.shape[0], len(sensors), 4):
        raise CalibrationError(
            f"bias capture: expected wrenches (N, {len(sensors)}, 6) and quaternions (N, {len(sensors)}, 4), "
            f"got {w.shape} and {q.shape}"
        )
    if w.shape[0] < 2:
        raise CaptureRefused(f"bias capture: expected at least 2 samples, got {w.shape[0]}")
    comp = compensation or Compensation(
        masses=np.zeros(len(sensors)), coms=np.zeros((len(sensors), 3)), offsets=np.zeros((len(sensors), 6))
    )
    if np.asarray(comp.masses).shape != (len(sensors),):
        raise CalibrationError(
            f"bias capture: compensation has {np.asarray(comp.masses).shape[0]} cuffs, expected {len(sensors)}"
        )
    compensated = comp.compensate(w, quat_to_matrix(q), np.zeros((len(sensors), 6)))
    moved = first_movement(compensated, q, sensors, rate_hz, thresholds)
    if moved is not None:
        raise CaptureRefused(_moved_message(moved, w.shape[0] / rate_hz))
    return BiasCapture(sensors, compensated.mean(axis=0), compensated.std(axis=0), w.shape[0], w.shape[0] / rate_hz)


def _moved_message(moved: tuple[float, Stillness], seconds: float) -> str:
    start, verdict = moved
    return (
        f"bias capture refused: the wearer moved {start:.1f}-{start + verdict.thresholds.window_s:.1f} s into "
        f"the {seconds:.1f} s window ({'; '.join(verdict.reasons)}); hold still and capture again"
    )
