"""The lab's CAN bus as python-can opens it: from the [can] table as written, or python-can's own configuration.

A [can] table is the whole truth: its keys go to ``can.Bus(..., ignore_config=True)``, so nothing of
``~/.canrc`` or ``CAN_*`` leaks into a bus the file names. Without a [can] table, ``can.Bus()`` resolves
everything itself (``can.util.load_config``: ``can.rc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
``CAN_BITRATE``, ``/etc/can.conf``, ``~/.can``, ``~/.canrc``, ``can.ini``), exactly as any python-can
tool does; `resolved_bus` shows what that gives, for ``rhhi config show``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from daq.errors import DeviceError

if TYPE_CHECKING:
    import can

    from daq.config import LabConfig


def resolved_bus(config: LabConfig) -> dict[str, Any]:
    """The keywords the bus will be opened with (python-can's resolution when the file has no [can]).

    Raises DeviceError when python-can's configuration names no usable interface.
    """
    if not config.can.from_python_can:
        return config.can.bus_kwargs()
    import can

    no_interface = False
    try:
        resolved = dict(can.util.load_config())
    except can.CanInterfaceNotImplementedError as exc:
        no_interface = '"None"' in str(exc)  # python-can's words when no source names an interface
        if not no_interface:
            raise DeviceError(f"{config.source}: no [can] table, and python-can's configuration: {exc}") from exc
    except (can.CanError, ValueError, TypeError) as exc:  # a bad port or state in ~/.canrc
        raise DeviceError(f"{config.source}: no [can] table, and python-can's configuration: {exc}") from exc
    if no_interface or resolved.get("interface") is None:
        raise DeviceError(
            f"{config.source}: no [can] table, and python-can's configuration names no interface "
            "(set CAN_INTERFACE and CAN_CHANNEL, write ~/.canrc, or add a [can] table)"
        )
    return {k: v for k, v in resolved.items() if v is not None}


def describe_bus(config: LabConfig) -> str:
    """The bus for a message: ``CAN bus pcan:PCAN_USBBUS1 (lab.toml [can])``."""
    where = f"{config.source} [can]" if not config.can.from_python_can else "python-can's configuration"
    try:
        kwargs = resolved_bus(config)
    except DeviceError:
        return f"CAN bus (unresolved, {where})"
    return f"CAN bus {kwargs.get('interface')}:{kwargs.get('channel', '(default channel)')} ({where})"


def open_lab_bus(config: LabConfig, **extra: Any) -> can.BusABC:
    """Open the configuration's bus; `extra` (e.g. ``preserve_timestamps``) is added to a [can] table's keywords.

    Raises DeviceError naming the bus and the configuration key that set it.
    """
    import can

    try:
        if config.can.from_python_can:
            return _opened(resolved_bus(config), can.Bus)  # python-can resolves the bus itself
        kwargs = {**config.can.bus_kwargs(), **extra}
        return _opened(kwargs, lambda: can.Bus(ignore_config=True, **kwargs))
    except (can.CanError, NotImplementedError, OSError, ValueError, TypeError, ImportError) as exc:
        raise DeviceError(f"{describe_bus(config)}: cannot open: {exc}") from exc


def open_bus(**kwargs: Any) -> can.BusABC:
    """A bus from python-can keywords alone (interface, channel, bitrate, ...), opened as the lab's is."""
    import can

    try:
        return _opened(kwargs, lambda: can.Bus(ignore_config=True, **kwargs))
    except (can.CanError, NotImplementedError, OSError, ValueError, TypeError, ImportError) as exc:
        raise DeviceError(f"CAN bus {kwargs or '(no keywords)'}: cannot open: {exc}") from exc


def _opened(kwargs: dict[str, Any], factory: Callable[[], can.BusABC]) -> can.BusABC:
    """factory() inside the private network namespace that serves a udp_multicast channel (daq.netns), if one
    does, else here; a udp_multicast socket then gets room for ~1 s of frames."""
    from daq import netns

    where = netns.lookup(str(kwargs.get("channel"))) if kwargs.get("interface") == "udp_multicast" else None
    bus = factory() if where is None else netns.open_in(where, factory)
    _enlarge_receive_buffer(bus)
    return bus


UDP_RECEIVE_BUFFER_BYTES = 8 << 20  # ~1 s of 3 × 1000 Hz RFT80 frames as datagrams (~1.2 kB each in the kernel)


def _enlarge_receive_buffer(bus: Any) -> None:
    """Give a udp_multicast bus's socket room for ~1 s of frames (the kernel default holds ~40 ms).

    CAN over UDP drops datagrams, not frames in a controller's FIFO, when the reader is late: the daemon
    starting its other devices or a loaded host kept it off the CPU long enough to lose ~570 samples per
    sensor at the start of bench/daemon.py --split runs. Capped by net.core.rmem_max; root may exceed it.
    """
    import socket

    from daq.devices.base import enlarge_receive_buffer

    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)  # python-can's udp_multicast internals
    if isinstance(sock, socket.socket):
        enlarge_receive_buffer(sock, UDP_RECEIVE_BUFFER_BYTES)
