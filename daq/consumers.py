"""Consumers of the daemon's stream (recorder, predictor, diagnostics, ...): one interface, isolated from each other.

Like python-can's listeners: the daemon hands every raw sample, every 100 Hz
InteractionSample and every event to each consumer; none is special. A
consumer that raises is counted and reported, and the others still get the
sample; after ``max_failures`` consecutive failures it is disabled (with a
diagnostics entry) so a broken consumer cannot slow every tick down.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from daq.samples import ImuSample, InteractionSample, PoseSample, WrenchSample


class RecordingSink(Protocol):
    """What a consumer may contribute to the session's recording.

    The daemon's `daq.recording.recorder.Recorder` implements it (queued: the writes happen on the recorder's
    thread, only while a session file is open); a `daq.recording.SessionWriter` implements it too
    (direct), for a consumer used without a daemon.
    """

    def write_prediction(self, learner: str, t_ns: int, tau_hat: np.ndarray, flags: Sequence[str] = ()) -> None:
        """τ̂ (10,) of one tick on /prediction/<learner>."""

    def write_event(self, kind: str, host_ns: int, /, **fields: Any) -> None:
        """An entry on /events (e.g. prediction.disabled)."""

    def write_diagnostics(self, host_ns: int, diagnostics: Mapping[str, Any]) -> None:
        """An entry on /diagnostics."""


class Consumer:
    """Base of a consumer: override what you need; every method is called from the daemon's threads."""

    name = "consumer"

    def attach(self, recording: RecordingSink) -> None:
        """The daemon hands its recording to a consumer it is given (before any sample); default: unused."""

    def on_raw(self, sample: WrenchSample | ImuSample | PoseSample) -> None:
        """A WrenchSample, ImuSample or PoseSample as it arrived (driver threads)."""

    def on_interaction(self, sample: InteractionSample) -> None:
        """One grid tick of the interaction profile (processing thread)."""

    def on_event(self, kind: str, host_ns: int, fields: dict[str, Any]) -> None:
        """A session event: session/trial start and stop, marks, bias captures, model loads, ..."""

    def on_diagnostics(self, host_ns: int, diagnostics: dict[str, Any]) -> None:
        """Once a second: the daemon's counters."""

    def close(self) -> None:
        """The session ends: flush and release."""


class ControlledConsumer(Consumer):
    """A consumer that also answers control requests of its own (on-line prediction: model.load, ...).

    ``handle(request)`` gets the parsed request (daq.control) and returns the reply's fields, or raises
    daq.errors.ControlError; ``status()`` is what ``status`` reports for it; ``sequence`` is carried over
    when one replaces another (a robot controller must not see a restart of the datagram count).
    """

    sequence = 0

    def handle(self, request: Mapping[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def status(self) -> Any:
        return True


class ConsumerSet:
    """Fan-out to several consumers with per-consumer fault isolation."""

    def __init__(self, consumers: Iterable[Consumer] = (), max_failures: int = 100) -> None:
        self._consumers: list[Consumer] = list(consumers)
        self.max_failures = max_failures
        self.failures: dict[str, int] = {}
        self.consecutive: dict[str, int] = {}
        self.disabled: dict[str, str] = {}
        self.last_error: dict[str, str] = {}
        self._lock = threading.Lock()

    def add(self, consumer: Consumer) -> None:
        with self._lock:
            self._consumers = [*self._consumers, consumer]

    def remove(self, consumer: Consumer) -> None:
        with self._lock:
            self._consumers = [c for c in self._consumers if c is not consumer]

    @property
    def consumers(self) -> tuple[Consumer, ...]:
        return tuple(self._consumers)

    def _call(self, method: str, *args: Any) -> None:
        for consumer in self._consumers:  # a snapshot: add/remove swap the list
            name = consumer.name
            if name in self.disabled:
                continue
            try:
                getattr(consumer, method)(*args)
            except BaseException as exc:  # SystemExit/KeyboardInterrupt of consumer code too: not fatal
                self.failures[name] = self.failures.get(name, 0) + 1
                self.consecutive[name] = self.consecutive.get(name, 0) + 1
                self.last_error[name] = "".join(traceback.format_exception_only(type(exc), exc)).strip()
                if self.consecutive[name] >= self.max_failures:
                    self.disabled[name] = self.last_error[name]
            else:
                if self.consecutive.get(name):
                    self.consecutive[name] = 0

    def raw(self, sample: WrenchSample | ImuSample | PoseSample) -> None:
        self._call("on_raw", sample)

    def interaction(self, sample: InteractionSample) -> None:
        self._call("on_interaction", sample)

    def event(self, kind: str, host_ns: int, fields: dict[str, Any]) -> None:
        self._call("on_event", kind, host_ns, fields)

    def diagnostics(self, host_ns: int, diagnostics: dict[str, Any]) -> None:
        self._call("on_diagnostics", host_ns, diagnostics)

    def close(self) -> None:
        self._call("close")

    def counters(self) -> dict[str, Any]:
        return {
            "failures": dict(self.failures),
            "disabled": dict(self.disabled),
            "last_error": dict(self.last_error),
        }
