"""The simulators' pacing, checked in a way that holds on a loaded host.

An arrival time is read on the simulated clock, so a host's scheduling delay is multiplied by the clock's
speed: an arrival *rate* within 1 % cannot be asserted on a busy 2-core machine. What a simulator does
promise whatever the load: no sample leaves before its own sample time, and none later than its
give-up lag (MAX_LAG_REAL_S of real time; past it a starved simulator gives samples up and counts them
as missed), plus the reader's own delay.
"""

from __future__ import annotations

import numpy as np

from hw_sim import mvn_streamer, xbus_tracker
from hw_sim.rft80 import _BusRunner

MAX_LAG_REAL_S = max(mvn_streamer.MAX_LAG_REAL_S, xbus_tracker.MAX_LAG_REAL_S, _BusRunner.MAX_LAG_REAL_S)
CLOCK_READ_S = 2e-3  # simulated seconds: a sample time and a reading of the clock are taken apart


def assert_paced(t_dev: np.ndarray, t_rx: np.ndarray, speed: float, what: str) -> None:
    """t_dev: each sample's own time, t_rx: when it was received, both on the simulated clock."""
    late = np.asarray(t_rx, dtype=np.float64) - np.asarray(t_dev, dtype=np.float64)
    assert late.size > 0, f"{what}: nothing received"
    assert late.min() >= -CLOCK_READ_S * max(speed, 1.0), f"{what}: a sample arrived {-late.min():.4f} s early"
    # the median sample within the give-up lag (a reader delayed as long again is allowed for)
    bound = 2 * MAX_LAG_REAL_S * speed
    assert float(np.median(late)) <= bound, f"{what}: median lateness {np.median(late):.3f} s > {bound:.3f} s"


def assert_on_grid(t_dev: np.ndarray, rate_hz: float, missed: int, what: str, atol_s: float = 2e-4) -> np.ndarray:
    """Sample times 1/rate apart except where samples were given up (at most `missed` of them): the steps."""
    d = np.diff(np.asarray(t_dev, dtype=np.float64))
    steps = np.round(d * rate_hz)
    assert np.all(steps >= 1), f"{what}: sample times out of order"
    assert np.all(np.abs(d - steps / rate_hz) <= atol_s), f"{what}: sample times off the {rate_hz} Hz grid"
    gaps = int((steps - 1).sum())
    assert gaps <= missed, f"{what}: {gaps} samples missing, {missed} counted as given up"
    return steps
