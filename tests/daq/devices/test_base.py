"""The shared device base: stale detection."""

from __future__ import annotations

from daq.devices.base import StaleWatch


def test_stale_watch_transitions() -> None:
    w = StaleWatch(0.01)
    w.reset(0)
    assert not w.check(5_000_000) and w.check(20_000_000) and w.stale
    assert not w.check(30_000_000) and w.stale_events == 1
    assert w.update(31_000_000) and not w.stale and w.recoveries == 1
    assert not w.update(32_000_000)
