"""What every device driver shares: counters for /diagnostics, a sample sink, stale detection, lifecycle.

A driver must implement `_start()` and `_stop()` (open/close its transport, start/join its reader) and
call `self._emit(sample)` for every good sample and `self.drop(reason)` for every bad frame it discards.
It may override `counters()` to add its own figures.
"""

from __future__ import annotations

import socket
import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

from daq import clock

Sink = Callable[[Any], None]


class StaleWatch:
    """Tracks when a stream last delivered; `stale` once nothing arrived for `timeout_s`.

    `update(now_ns)` on every sample returns True when it ends a stale period (recovery);
    `check(now_ns)` returns True when the stream has just become stale.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_ns = int(timeout_s * 1e9)
        self.last_ns: int | None = None
        self.started_ns = clock.monotonic_ns()
        self.stale = False
        self.stale_events = 0
        self.recoveries = 0

    def update(self, now_ns: int) -> bool:
        self.last_ns = now_ns
        if self.stale:
            self.stale = False
            self.recoveries += 1
            return True
        return False

    def check(self, now_ns: int) -> bool:
        ref = self.started_ns if self.last_ns is None else self.last_ns
        if not self.stale and now_ns - ref > self.timeout_ns:
            self.stale = True
            self.stale_events += 1
            return True
        return False

    def reset(self, now_ns: int) -> None:
        """Start the timeout afresh (after (re)opening a transport)."""
        self.started_ns = now_ns
        self.last_ns = None


class Device:
    """Base of the device drivers: sink, counters, stale flag, start/stop (also as a context manager)."""

    kind = "device"

    def __init__(self, name: str, sink: Sink | None = None, stale_timeout_s: float = 0.5) -> None:
        self.name = name
        self.sink = sink
        self.received = 0
        self.dropped: Counter[str] = Counter()
        self.watch = StaleWatch(stale_timeout_s)
        self.errors: list[str] = []
        self._running = False
        self._lock = threading.Lock()

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        with self._lock:
            if self._running:
                return
            self._running = True
            self.watch.reset(clock.monotonic_ns())
        self._start()

    def stop(self) -> None:
        with self._lock:
            if not self._running:
                return
            self._running = False
        self._stop()

    @property
    def running(self) -> bool:
        return self._running

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _start(self) -> None:  # pragma: no cover - every driver overrides it
        raise NotImplementedError

    def _stop(self) -> None:  # pragma: no cover - every driver overrides it
        raise NotImplementedError

    # -- bookkeeping -----------------------------------------------------------------------------
    @property
    def stale(self) -> bool:
        return self.watch.stale

    def drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] += n

    def note_error(self, text: str) -> None:
        """Keep the last few transport errors for /diagnostics."""
        self.errors.append(text)
        del self.errors[:-10]

    def _emit(self, sample: Any, now_ns: int) -> None:
        self.received += 1
        self.watch.update(now_ns)
        if self.sink is not None:
            self.sink(sample)

    def counters(self) -> dict[str, Any]:
        """Figures for /diagnostics: received, dropped by reason, stale, stale events, last error."""
        return {
            "kind": self.kind,
            "name": self.name,
            "received": self.received,
            "dropped": dict(self.dropped),
            "dropped_total": sum(self.dropped.values()),
            "stale": self.watch.stale,
            "stale_events": self.watch.stale_events,
            "recoveries": self.watch.recoveries,
            "last_error": self.errors[-1] if self.errors else None,
        }


def enlarge_receive_buffer(sock: socket.socket, nbytes: int) -> None:
    """Ask for an `nbytes` UDP receive buffer: a datagram stream loses datagrams, not samples in a device's
    FIFO, while its reader waits for a core, and the kernel's default (~208 kB) holds well under a second
    of a lab stream. SO_RCVBUFFORCE (root/CAP_NET_ADMIN) first; SO_RCVBUF is capped by net.core.rmem_max."""
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, nbytes)
            return
        except OSError:  # SO_RCVBUFFORCE refused without the capability; SO_RCVBUF is capped, never refused
            continue
