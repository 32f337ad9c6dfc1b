"""The simulated clock every device simulator shares: real time, or faster by a constant speed."""

from __future__ import annotations

import threading
import time

from hw_sim.errors import SimError


class SimClock:
    """Simulated time in seconds, running `speed` times faster than the host's monotonic clock.

    One instance is shared by all simulators of a run, so their streams stay mutually
    consistent (a sample stamped t by the RFT80 and one stamped t by the Xsens tracker
    describe the same instant of the scenario). The state is fixed at construction, so
    every method is safe to call from any thread.

    speed: simulated seconds per real second (> 0). start: simulated time at construction (s).
    real0_ns: the host's time.monotonic_ns() that reads `start` (default: now). CLOCK_MONOTONIC is one
    clock for the whole host, so two processes given the same speed, start and real0_ns share one clock.
    """

    def __init__(self, speed: float = 1.0, start: float = 0.0, real0_ns: int | None = None) -> None:
        speed = float(speed)
        if not (speed > 0.0 and speed < float("inf")):
            raise SimError(f"SimClock: speed: expected a finite number > 0, got {speed!r}")
        self._speed = speed
        self._start = float(start)
        self._real0_ns = time.monotonic_ns() if real0_ns is None else int(real0_ns)

    @property
    def speed(self) -> float:
        """Simulated seconds per real second."""
        return self._speed

    def now(self) -> float:
        """Current simulated time (s)."""
        return self._start + (time.monotonic_ns() - self._real0_ns) * 1e-9 * self._speed

    def monotonic_ns(self) -> int:
        """Current simulated time as monotonic nanoseconds (the sim's `time.monotonic_ns`)."""
        return int(round(self.now() * 1e9))

    @property
    def real0_ns(self) -> int:
        """The host's monotonic nanoseconds at which this clock read its start time."""
        return self._real0_ns

    def real_seconds(self, dt_sim: float) -> float:
        """How many real seconds `dt_sim` simulated seconds take (never negative)."""
        return max(0.0, dt_sim / self._speed)

    def sleep_until(self, t_sim: float, stop: threading.Event | None = None) -> bool:
        """Block until simulated time `t_sim` (s), or until `stop` is set.

        Returns True if `t_sim` was reached, False if `stop` ended the wait first.
        """
        while True:
            remaining = self.real_seconds(t_sim - self.now())
            if remaining <= 0.0:
                return True
            if stop is None:
                time.sleep(remaining)
            elif stop.wait(remaining):
                return False

    def sleep(self, dt_sim: float, stop: threading.Event | None = None) -> bool:
        """Block for `dt_sim` simulated seconds (see `sleep_until`)."""
        return self.sleep_until(self.now() + dt_sim, stop)

    def __repr__(self) -> str:
        return f"SimClock(speed={self._speed!r}, now={self.now():.6f})"
