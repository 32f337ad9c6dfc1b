"""Stillness detection: wrench and orientation spread below thresholds over a sliding window."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calibration.errors import CalibrationError
from daq.rotations import angles_from_mean_deg


@dataclass(frozen=True)
class StillnessThresholds:
    """What "still" means: per-axis SD of the force (N) and torque (N·m), RMS angle (deg) from the
    window's mean orientation, over windows of `window_s` seconds.

    The defaults are about ten times the RFT80's noise on 100 Hz bin means and a tenth of the
    orientation change a deliberate movement makes; soft tissue settling stays below them.
    """

    force_sd_n: float = 0.5
    torque_sd_nm: float = 0.03
    orientation_deg: float = 1.0
    window_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("force_sd_n", "torque_sd_nm", "orientation_deg", "window_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise CalibrationError(f"stillness threshold {name}: expected a number > 0, got {value!r}")


DEFAULT_THRESHOLDS = StillnessThresholds()


@dataclass(frozen=True)
class SensorStillness:
    """The live figures of one cuff over a window: largest force / torque axis SD, RMS angle."""

    sensor: str
    force_sd_n: float
    torque_sd_nm: float
    orientation_deg: float

    def reasons(self, th: StillnessThresholds) -> list[str]:
        out = []
        if not self.force_sd_n <= th.force_sd_n:
            out.append(f"{self.sensor}: force SD {self.force_sd_n:.3f} N > {th.force_sd_n:g} N")
        if not self.torque_sd_nm <= th.torque_sd_nm:
            out.append(f"{self.sensor}: torque SD {self.torque_sd_nm:.4f} N·m > {th.torque_sd_nm:g} N·m")
        if not self.orientation_deg <= th.orientation_deg:
            out.append(f"{self.sensor}: orientation moved {self.orientation_deg:.2f}° > {th.orientation_deg:g}°")
        return out


@dataclass(frozen=True)
class Stillness:
    """The verdict over one window: per-sensor figures and the reasons it is not still (if any)."""

    sensors: tuple[SensorStillness, ...]
    thresholds: StillnessThresholds

    @property
    def reasons(self) -> list[str]:
        return [r for s in self.sensors for r in s.reasons(self.thresholds)]

    @property
    def still(self) -> bool:
        return not self.reasons

    def readout(self) -> str:
        """One line for a live display: `still`/`moving` and each cuff's figures."""
        parts = [
            f"{s.sensor} F {s.force_sd_n:5.2f} N  T {s.torque_sd_nm:6.4f} N·m  R {s.orientation_deg:4.2f}°"
            for s in self.sensors
        ]
        return ("still  " if self.still else "moving ") + " | ".join(parts)


def assess_stillness(
    wrenches: np.ndarray,
    quats: np.ndarray,
    sensors: Sequence[str],
    thresholds: StillnessThresholds = DEFAULT_THRESHOLDS,
) -> Stillness:
    """Stillness over one window. wrenches: (N, S, 6) N, N·m; quats: (N, S, 4) w-x-y-z; N >= 2."""
    w = np.asarray(wrenches, dtype=np.float64)
    q = np.asarray(quats, dtype=np.float64)
    if w.ndim != 3 or w.shape[1:] != (len(sensors), 6) or q.shape != (w.shape[0], len(sensors), 4):
        raise CalibrationError(
            f"stillness: expected wrenches (N, {len(sensors)}, 6) and quaternions (N, {len(sensors)}, 4), "
            f"got {w.shape} and {q.shape}"
        )
    if w.shape[0] < 2:
        raise CalibrationError(f"stillness: expected at least 2 samples in the window, got {w.shape[0]}")
    sd = w.std(axis=0)  # (S, 6)
    figures = []
    for i, name in enumerate(sensors):
        angles = angles_from_mean_deg(q[:, i])
        figures.append(
            SensorStillness(
                name,
                float(sd[i, :3].max()),
                float(sd[i, 3:].max()),
                float(np.sqrt(np.mean(angles**2))),
            )
        )
    return Stillness(tuple(figures), thresholds)


def first_movement(
    wrenches: np.ndarray,
    quats: np.ndarray,
    sensors: Sequence[str],
    rate_hz: float,
    thresholds: StillnessThresholds = DEFAULT_THRESHOLDS,
) -> tuple[float, Stillness] | None:
    """The first sliding window (half-window steps) that is not still: (its start in s, figures); None if
    every window is still. A record shorter than one window is judged as one window."""
    n = np.asarray(wrenches).shape[0]
    size = max(2, int(round(thresholds.window_s * rate_hz)))
    if n <= size:
        verdict = assess_stillness(wrenches, quats, sensors, thresholds)
        return None if verdict.still else (0.0, verdict)
    step = max(1, size // 2)
    starts = list(range(0, n - size + 1, step))
    if starts[-1] != n - size:
        starts.append(n - size)
    for start in starts:
        verdict = assess_stillness(wrenches[start : start + size], quats[start : start + size], sensors, thresholds)
        if not verdict.still:
            return start / rate_hz, verdict
    return None
