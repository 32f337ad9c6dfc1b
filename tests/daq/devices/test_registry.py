"""The device registry (kind -> "module:Class", imported lazily) and the shared device base."""

from __future__ import annotations

import pytest

from daq import devices
from daq.devices.base import StaleWatch
from daq.devices.mvn import MvnReceiver
from daq.devices.rft80 import Rft80Bus
from daq.devices.xbus import XbusTrackerDriver
from daq.errors import DeviceError


def test_builtin_kinds_resolve_to_their_classes() -> None:
    assert devices.driver_class("rft80") is Rft80Bus
    assert devices.driver_class("xsens_tracker") is XbusTrackerDriver
    assert devices.driver_class("mvn") is MvnReceiver


def test_register_is_lazy_and_errors_name_the_kind() -> None:
    devices.register("third_party_ft", "no_such_package.sensor:Driver")  # nothing imported yet
    try:
        with pytest.raises(DeviceError, match="third_party_ft"):
            devices.driver_class("third_party_ft")
    finally:
        del devices.DRIVERS["third_party_ft"]
    with pytest.raises(DeviceError, match="unknown device kind 'nope', expected one of .*'rft80'"):
        devices.driver_class("nope")
    assert {"rft80", "xsens_tracker", "mvn"} <= set(devices.known_kinds())
    with pytest.raises(DeviceError, match="module:Class"):
        devices.register("x", "not-a-target")


def test_stale_watch_transitions() -> None:
    w = StaleWatch(0.01)
    w.reset(0)
    assert not w.check(5_000_000) and w.check(20_000_000) and w.stale
    assert not w.check(30_000_000) and w.stale_events == 1
    assert w.update(31_000_000) and not w.stale and w.recoveries == 1
    assert not w.update(32_000_000)
