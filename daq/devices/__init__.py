"""Device drivers and the registry naming them (kind -> "module:Class"), imported only when used.

A lab adds another force sensor or mocap source by naming its class here, from its own package with
`register(kind, "package.module:Class")`, or by declaring an entry point in the group `rhhi.devices`
(name = kind, value = "module:Class"); the daemon builds devices with `driver_class(kind)`.
"""

from __future__ import annotations

import importlib

from daq.errors import DeviceError

DRIVERS: dict[str, str] = {
    "rft80": "daq.devices.rft80:Rft80Bus",
    "xsens_tracker": "daq.devices.xbus:XbusTrackerDriver",
    "mvn": "daq.devices.mvn:MvnReceiver",
}


def register(kind: str, target: str) -> None:
    """Name a driver class for `kind` as "module:Class" (nothing is imported yet)."""
    if ":" not in target:
        raise DeviceError(f"device registry: {kind}: expected 'module:Class', got {target!r}")
    DRIVERS[kind] = target


ENTRY_POINT_GROUP = "rhhi.devices"


def known_kinds() -> list[str]:
    """Every kind named here or by an installed package's entry point."""
    from importlib.metadata import entry_points

    return sorted(set(DRIVERS) | {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def driver_class(kind: str) -> type:
    """The driver class for `kind`, imported now."""
    target = DRIVERS.get(kind)
    if target is None:
        from importlib.metadata import entry_points

        eps = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == kind]
        if not eps:
            raise DeviceError(f"device registry: unknown device kind {kind!r}, expected one of {known_kinds()}")
        target = eps[0].value
    module_name, _, class_name = target.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise DeviceError(f"device registry: {kind}: cannot import {target} ({exc})") from exc
