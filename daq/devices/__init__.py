"""Device drivers and the registry naming them (kind -> "module:Class"), imported only when used.

A lab adds another force sensor or mocap source by naming its class here (or, from its own package,
with `register(kind, "package.module:Class")`); the daemon builds devices with `driver_class(kind)`.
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


def driver_class(kind: str) -> type:
    """The driver class for `kind`, imported now."""
    try:
        target = DRIVERS[kind]
    except KeyError:
        raise DeviceError(f"device registry: unknown device kind {kind!r}, expected one of {sorted(DRIVERS)}") from None
    module_name, _, class_name = target.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise DeviceError(f"device registry: {kind}: cannot import {target} ({exc})") from exc
