"""The host monotonic clock every daq timestamp comes from, replaceable by a simulated clock.

Drivers, sync, processing and the daemon stamp samples with
``daq.clock.monotonic_ns()``. On the lab PC that is ``time.monotonic_ns``. A
simulated session run faster than real time (``--speed``) installs the
simulator's clock with ``use_clock`` so that host times, the 100 Hz grid and
the simulated devices share one time base; ``sleep`` then sleeps in that time
base too. Timeouts for replies from devices stay in real time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

_now: Callable[[], int] = time.monotonic_ns
_sleep: Callable[[float], None] = time.sleep
_speed: float = 1.0


def monotonic_ns() -> int:
    """Host monotonic time in ns (or the installed simulated clock's)."""
    return _now()


def sleep(seconds: float) -> None:
    """Sleep for `seconds` of the current clock's time."""
    _sleep(seconds)


def speed() -> float:
    """How many clock seconds pass per real second (1 on the lab PC)."""
    return _speed


def use_clock(now_ns: Callable[[], int], sleep_s: Callable[[float], None], speed_factor: float = 1.0) -> None:
    """Install a clock (e.g. hw_sim's SimClock.monotonic_ns and .sleep)."""
    global _now, _sleep, _speed
    _now, _sleep, _speed = now_ns, sleep_s, float(speed_factor)


def is_host_clock() -> bool:
    """True when the clock is the host's own monotonic clock (no simulated clock installed)."""
    return _now is time.monotonic_ns


def use_real_clock() -> None:
    use_clock(time.monotonic_ns, time.sleep, 1.0)


@contextmanager
def installed(now_ns: Callable[[], int], sleep_s: Callable[[float], None], speed_factor: float = 1.0) -> Iterator[None]:
    """Install a clock for the duration of a with-block, then restore the previous one."""
    previous = (_now, _sleep, _speed)
    use_clock(now_ns, sleep_s, speed_factor)
    try:
        yield
    finally:
        use_clock(*previous)
