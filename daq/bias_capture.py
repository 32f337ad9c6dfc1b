"""One stationary bias capture: the compensated wrenches of the grid ticks inside its time window.

The control thread opens a `BiasCapture` when `bias.capture` arrives and waits on it; the processing
thread offers it every tick. Only ticks whose grid time lies in ``[start_ns, start_ns + seconds)``
count: a tick processed after the request but timed before it (the processing runs a little behind
the devices) belongs to what the wearer did before being asked to hold still. The capture is complete
at the first tick at or past the window's end, so its reply comes as soon as the window is over.
"""

from __future__ import annotations

import threading

import numpy as np


class BiasCapture:
    """Collect (3, 6) gravity-compensated wrenches of the ticks in [start_ns, start_ns + seconds)."""

    def __init__(self, start_ns: int, seconds: float) -> None:
        self.start_ns = int(start_ns)
        self.seconds = float(seconds)
        self.end_ns = self.start_ns + int(round(self.seconds * 1e9))
        self._values: list[np.ndarray] = []
        self._done = threading.Event()

    def wants(self, t_ns: int) -> bool:
        """Does the tick at t_ns still matter (inside the window, or the one that closes it)?"""
        return not self._done.is_set() and t_ns >= self.start_ns

    def offer(self, t_ns: int, wrenches: np.ndarray) -> None:
        """One tick (processing thread): kept inside the window; a tick at or past its end completes it."""
        if self._done.is_set() or t_ns < self.start_ns:
            return
        if t_ns >= self.end_ns:
            self._done.set()
            return
        self._values.append(np.array(wrenches, dtype=np.float64))

    def wait(self, timeout_s: float) -> np.ndarray | None:
        """The window's wrenches (n, 3, 6), or None if it did not complete within timeout_s or held no tick."""
        if not self._done.wait(timeout_s) or not self._values:
            return None
        return np.stack(self._values)
