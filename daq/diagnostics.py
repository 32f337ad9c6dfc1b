"""The daemon's once-a-second /diagnostics record: per-stream rates, drops by reason, stale streams, gaps, latency.

`Diagnostics` keeps what is not in the drivers' own counters: per-stream
sample counts (for rates), missing-tick runs (gaps), overloads and the
tick latency (arrival of a tick's last input → its InteractionSample
handed to the consumers). `record(now_ns, ...)` builds one JSON-able dict.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np


class Diagnostics:
    """Counters the daemon's threads update and a once-a-second summary of them.

    streams: the grid streams ("q", "w/<sensor>", "imu/<tracker>"). speed: clock
    seconds per real second (latencies are reported in real milliseconds).
    """

    def __init__(self, streams: Iterable[str], speed: float = 1.0, keep_latencies: int = 2_000_000) -> None:
        self.streams = tuple(streams)
        self.speed = float(speed)
        self._lock = threading.Lock()
        self.samples = dict.fromkeys(self.streams, 0)
        self._overloads = dict.fromkeys(self.streams, 0)
        self.missing_ticks = dict.fromkeys(self.streams, 0)
        self.clock_resets: dict[str, int] = {}
        self._gap_open: dict[str, int] = {}  # stream -> grid time its gap started
        self._gap_ticks: dict[str, int] = {}
        self.gaps: list[dict[str, Any]] = []  # closed gaps not yet reported
        self.gaps_total = 0
        self._recent_latency: deque[float] = deque(maxlen=1000)
        self.latencies_ns: list[int] = []  # real ns, every complete tick (for the bench)
        self._keep = keep_latencies
        self.ticks = 0
        self.tick_overruns = 0
        self.stalls = 0  # times the tick thread itself ran late (a starved process)
        self._last_ns: int | None = None
        self._last_samples = dict(self.samples)
        self._last_ticks = 0

    # -- updates -----------------------------------------------------------------------------------
    def sample(self, stream: str, overload: int = 0) -> None:
        """Count one sample (a driver's thread). No lock: each stream has one writer, its key exists from the
        start, and the readers only copy; a reader thread must never queue behind the tick thread's summary."""
        self.samples[stream] += 1
        if overload:
            self._overloads[stream] += 1

    @property
    def overload_samples(self) -> dict[str, int]:
        """Samples with an overload bit set, by stream (streams with none left out)."""
        return {name: n for name, n in self._overloads.items() if n}

    def clock_reset(self, stream: str) -> None:
        with self._lock:
            self.clock_resets[stream] = self.clock_resets.get(stream, 0) + 1

    def tick(self, t_ns: int, missing: Iterable[str], latency_clock_ns: int | None) -> list[dict[str, Any]]:
        """One emitted tick; returns the gaps it closed (a stream that was missing and is back)."""
        closed: list[dict[str, Any]] = []
        missing = set(missing)
        with self._lock:
            self.ticks += 1
            for name in missing:
                self.missing_ticks[name] = self.missing_ticks.get(name, 0) + 1
                if name not in self._gap_open:
                    self._gap_open[name] = t_ns
                    self._gap_ticks[name] = 0
                self._gap_ticks[name] += 1
            for name in [n for n in self._gap_open if n not in missing]:
                gap = {
                    "stream": name,
                    "start_ns": self._gap_open.pop(name),
                    "end_ns": t_ns,
                    "ticks": self._gap_ticks.pop(name),
                }
                self.gaps.append(gap)
                self.gaps_total += 1
                closed.append(gap)
            if latency_clock_ns is not None:
                real_ns = int(latency_clock_ns / self.speed)
                self._recent_latency.append(real_ns)
                if len(self.latencies_ns) < self._keep:
                    self.latencies_ns.append(real_ns)
        return closed

    # -- the record --------------------------------------------------------------------------------
    def record(self, now_ns: int, devices: Mapping[str, Any], extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The /diagnostics dict at clock time now_ns; devices: {name: driver counters()}."""
        with self._lock:
            dt_s = None if self._last_ns is None else (now_ns - self._last_ns) / 1e9
            rates = {}
            for name, count in self.samples.items():
                rates[name] = None if not dt_s else round((count - self._last_samples.get(name, 0)) / dt_s, 2)
            tick_rate = None if not dt_s else round((self.ticks - self._last_ticks) / dt_s, 2)
            self._last_ns, self._last_samples, self._last_ticks = now_ns, dict(self.samples), self.ticks
            lat = np.array(self._recent_latency, dtype=np.float64) if self._recent_latency else None
            gaps, self.gaps = self.gaps, []
            open_gaps = [
                {"stream": n, "start_ns": t, "end_ns": None, "ticks": self._gap_ticks[n]}
                for n, t in self._gap_open.items()
            ]
            drops, parse_errors = _drops(devices)
            out: dict[str, Any] = {
                "rates_hz": rates,
                "tick_rate_hz": tick_rate,
                "samples": dict(self.samples),
                "ticks": self.ticks,
                "missing_ticks": dict(self.missing_ticks),
                "stale": sorted(name for name, c in _flat_devices(devices).items() if c.get("stale")),
                "drops": drops,
                "dropped_total": sum(sum(r.values()) for r in drops.values()),
                "parse_errors": parse_errors,
                "overloads": self.overload_samples,
                "clock_resets": dict(self.clock_resets),
                "gaps": gaps + open_gaps,
                "gaps_total": self.gaps_total,
                "tick_latency_ms": None
                if lat is None
                else {
                    "p50": round(float(np.percentile(lat, 50)) / 1e6, 3),
                    "p99": round(float(np.percentile(lat, 99)) / 1e6, 3),
                    "max": round(float(lat.max()) / 1e6, 3),
                },
                "tick_overruns": self.tick_overruns,
                "stalls": self.stalls,
                "devices": dict(devices),
            }
        if extra:
            out.update(extra)
        return out


_PARSE_REASONS = frozenset(
    {
        "wrong_dlc",
        "bad_command",
        "malformed",
        "bad_checksum",
        "tx2_without_tx1",
        "repeated_tx1",
        "no_quaternion",
        "unexpected_message",
        "bad_checksums",
    }
)


def _flat_devices(devices: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """{device or sensor name: its counters}, the RFT80 bus's sensors flattened out."""
    out: dict[str, Mapping[str, Any]] = {}
    for name, c in devices.items():
        if not isinstance(c, Mapping):
            continue
        out[name] = c
        for sensor, sc in (c.get("sensors") or {}).items():
            out[sensor if sensor not in out else f"{name}/{sensor}"] = sc
    return out


def _drops(devices: Mapping[str, Any]) -> tuple[dict[str, dict[str, int]], int]:
    """Drops by device and reason, and the parse errors among them (bytes/frames that did not decode)."""
    drops: dict[str, dict[str, int]] = {}
    parse = 0
    for name, c in _flat_devices(devices).items():
        reasons = {k: int(v) for k, v in (c.get("dropped") or {}).items() if v}
        for extra in ("lost", "lost_samples", "bad_checksums"):
            if c.get(extra):
                reasons[extra] = int(c[extra])
        if reasons:
            drops[name] = reasons
        parse += sum(v for k, v in reasons.items() if k in _PARSE_REASONS)
    return drops, parse
