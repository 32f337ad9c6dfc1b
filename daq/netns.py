"""Private network namespaces for cross-process CAN on udp_multicast (the simulated lab in its own process).

The project's rule: CAN between processes only over udp_multicast inside a private network namespace, never on
the host's network. Only the two CAN sockets go there: the simulators' process moves its main thread into a
new namespace (`enter_new`) after its other sockets (MVN over loopback UDP) exist, and opens its bus there;
the daemon opens its bus from a short-lived thread that joins that namespace (`open_in`, found through
`register`/`lookup` by the bus's multicast group). Every other socket of both processes stays on the host's
loopback (the control socket, MVN, prediction output, live views). Needs CAP_SYS_ADMIN (root);
`unavailable_reason()` says why not elsewhere, and the caller then keeps the simulators in its own process.
"""

from __future__ import annotations

import ctypes
import functools
import os
import subprocess
import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
CLONE_NEWNET = 0x40000000
_REGISTRY: dict[str, str] = {}  # multicast group -> /proc/<pid>/ns/net of the process serving it
_LOCK = threading.Lock()


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def enter_new() -> None:
    """Move the calling thread into a new network namespace with loopback up and multicast routed on it.

    Threads it starts afterwards inherit the namespace; sockets made before stay where they were.
    OSError when not permitted or `ip` fails.
    """
    if _libc().unshare(CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"unshare(CLONE_NEWNET): {os.strerror(err)}")
    for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=10)  # forked from this thread: inside
        if done.returncode != 0:
            raise OSError(f"{' '.join(cmd)}: {done.stderr.strip() or done.returncode}")


def open_in(path: str, make: Callable[[], T]) -> T:
    """make() run in a thread inside the network namespace at `path` (e.g. /proc/PID/ns/net); its result.

    A socket it opens belongs to that namespace for its whole life; this process's other threads stay put.
    """
    result: list[T] = []
    error: list[BaseException] = []

    def run() -> None:
        try:
            fd = os.open(path, os.O_RDONLY)
            try:
                if _libc().setns(fd, CLONE_NEWNET) != 0:
                    err = ctypes.get_errno()
                    raise OSError(err, f"setns({path}): {os.strerror(err)}")
            finally:
                os.close(fd)
            result.append(make())
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            error.append(exc)

    thread = threading.Thread(target=run, name="netns-open", daemon=True)
    thread.start()
    thread.join()
    if error:
        raise error[0]
    return result[0]


def register(group: str, path: str) -> None:
    """Say that the udp_multicast bus on multicast group `group` lives in the namespace at `path`."""
    with _LOCK:
        _REGISTRY[group] = path


def unregister(group: str) -> None:
    with _LOCK:
        _REGISTRY.pop(group, None)


def lookup(group: str) -> str | None:
    """The namespace registered for a multicast group, if any (else the bus opens where this thread is)."""
    with _LOCK:
        return _REGISTRY.get(group)


@functools.cache
def unavailable_reason() -> str | None:
    """None when this process may make and join network namespaces, else why not (one line)."""
    import importlib.util
    import shutil
    import sys

    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux only"
    if importlib.util.find_spec("msgpack") is None:
        return "python-can's udp_multicast needs msgpack (pip install msgpack)"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is not installed"
    # what enter_new and open_in need (CAP_SYS_ADMIN), tried in a throwaway process: unshare(1) is the
    # cheapest one where installed
    if shutil.which("unshare") is not None:
        command = ["unshare", "-n", "ip", "link", "set", "lo", "up"]
    else:
        command = [sys.executable, "-c", "import daq.netns as n; n.enter_new()"]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as exc:
        return f"cannot probe: {exc}"
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["?"])[-1]
        return f"no private network namespace here ({last}; needs root)"
    return None
