"""One host clock: map device clocks onto host monotonic time and resample every stream onto the 100 Hz grid.

Two jobs, kept apart:

* ``ClockMapper`` estimates ``host_ns ≈ offset + rate · device_s`` from pairs
  (device time, host reception time). Reception is the device time plus a
  transport delay that is never negative and jitters upward (USB polling, OS
  scheduling, CAN arbitration), so the estimate follows the *lower envelope*
  of the pairs: a line through the minima of time bins, which the jitter
  cannot pull up. Drift (``rate`` ≠ 1) comes from the slope of that line,
  bounded by ``max_drift`` (crystals drift by less than 1e-4): a receive
  queue that fills while a reader falls behind raises every delay for a
  while, and a free slope would take that for the device clock running
  slow (a slope of 1.45 was seen) and stamp samples up to a second late.
  ``DeviceClock`` adds counter unwrapping and restart detection on top.
* ``GridResampler`` holds recent samples per stream and emits grid ticks
  (Δt = 1 / rate_hz) once every stream has data past the tick, or once a
  bounded wait has expired (the late streams are then named in ``missing``
  and their last known value is held). Vectors are interpolated linearly,
  quaternions by slerp.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from daq.errors import DaqError
from daq.rotations import quaternion_slerp


class CounterUnwrapper:
    """Turn a wrapping unsigned counter (uint16 PacketCounter, uint32 SampleTimeFine) into a monotone int.

    A step backwards of more than half the range is taken as a wrap; a small
    step backwards (a reordered or repeated value) is returned as is.
    """

    def __init__(self, bits: int) -> None:
        self.modulus = 1 << bits
        self._last: int | None = None
        self._epoch = 0

    def unwrap(self, value: int) -> int:
        value = int(value) % self.modulus
        if self._last is not None:
            step = value - self._last
            if step < -self.modulus // 2:
                self._epoch += self.modulus
            elif step > self.modulus // 2:
                # a late sample from before the last wrap
                return value + self._epoch - self.modulus
        self._last = value
        return value + self._epoch

    def reset(self) -> None:
        self._last = None
        self._epoch = 0


class ClockMapper:
    """Estimate host monotonic ns from a device clock (seconds), robust to transport jitter.

    ``add(device_s, host_ns)`` feeds one observation; ``to_host_ns(device_s)``
    maps. Until ``min_pairs`` observations exist the offset alone is used.
    The fit is over the last ``window`` observations, split into ``bins``
    bins whose minima of (host − device) form the lower envelope; its slope
    (the drift) is clipped to ±``max_drift``, so a queueing episode can move
    the mapping by at most ``max_drift`` × the window's duration.

    An RFT80 bus adds 3000 observations a second and refits 60 times: ``add`` only appends to two lists,
    which a fit moves in one slice into numpy arrays of twice the window (the window is a contiguous
    slice, moved back to the front when they fill), and the bins' minima are found in a few whole-array
    passes. The deque-to-array copy and a loop over the bins were half of the bus reader's CPU.
    """

    def __init__(
        self, window: int = 4000, bins: int = 16, min_pairs: int = 32, refit_every: int = 50, max_drift: float = 2e-4
    ) -> None:
        if bins < 2 or window < bins or min_pairs < 2:
            raise DaqError("ClockMapper: expected window >= bins >= 2 and min_pairs >= 2")
        if not 0.0 <= max_drift < 0.1:
            raise DaqError(f"ClockMapper: max_drift: expected 0 <= max_drift < 0.1, got {max_drift!r}")
        self._max_slope = max_drift * 1e9  # ns of host per s of device
        self._window = window
        self._device = np.empty(2 * window)  # s since the first device time; the window is [_start, _end)
        self._resid = np.empty(2 * window)  # host − device, ns since the first host time
        self._start = self._end = 0
        self._pending_device: list[float] = []  # added since the last fit
        self._pending_resid: list[float] = []
        self._added = 0  # observations moved into the arrays, ever
        self._descent_at = -1  # the number of the last of them whose device time went back
        self._bins = bins
        self._fractions = np.arange(bins + 1) / bins
        self._min_pairs = min_pairs
        self._refit_every = refit_every
        self._origin_device: float | None = None
        self._origin_host: int | None = None
        self.offset_ns = 0.0  # host_ns − origin_host at device − origin_device == 0
        self.rate = 1.0  # host seconds per device second

    def add(self, device_s: float, host_ns: int) -> None:
        if self._origin_device is None or self._origin_host is None:  # both None or both set
            self._origin_device = float(device_s)
            self._origin_host = int(host_ns)
        d = float(device_s) - self._origin_device
        self._pending_device.append(d)
        self._pending_resid.append(float(int(host_ns) - self._origin_host) - d * 1e9)
        pending = len(self._pending_device)
        n = min(self._end - self._start + pending, self._window)
        if n < self._min_pairs:
            self._take_pending()
            # offset only: the smallest delay seen so far
            self.offset_ns = float(np.min(self._resid[self._start : self._end]))
            self.rate = 1.0
        elif pending >= self._refit_every or n == self._min_pairs:
            self._take_pending()
            self._fit()

    def _take_pending(self) -> None:
        """Move the pending observations into the window's arrays."""
        new_d = np.asarray(self._pending_device)
        new_r = np.asarray(self._pending_resid)
        self._pending_device.clear()
        self._pending_resid.clear()
        if new_d.size > self._window:
            new_d, new_r = new_d[-self._window :], new_r[-self._window :]
        start, end = self._start, self._end
        if end + new_d.size > self._device.size:  # full: the window moves back to the front
            keep = min(end - start, self._window - new_d.size)
            self._device[:keep] = self._device[end - keep : end]
            self._resid[:keep] = self._resid[end - keep : end]
            start, end = 0, keep
        # where the device time went back (against the previous observation, then inside the batch)
        if end > start and new_d[0] < self._device[end - 1]:
            self._descent_at = self._added
        back = np.flatnonzero(new_d[1:] < new_d[:-1])
        if back.size:
            self._descent_at = self._added + int(back[-1]) + 1
        self._device[end : end + new_d.size] = new_d
        self._resid[end : end + new_d.size] = new_r
        end += new_d.size
        self._added += new_d.size
        self._start, self._end = max(start, end - self._window), end

    def _fit(self) -> None:
        d = self._device[self._start : self._end]
        resid = self._resid[self._start : self._end]
        n = d.size
        edges = d[0] + (d[-1] - d[0]) * self._fractions
        if self._descent_at <= self._added - n:  # device times in order: each bin is a slice
            bounds = np.searchsorted(d, edges[:-1], side="left")
            bounds[0] = 0
            starts = bounds[np.append(bounds[1:] > bounds[:-1], bounds[-1] < n)]  # the non-empty bins
            mins = np.minimum.reduceat(resid, starts)
            counts = np.diff(np.append(starts, n))
            # the first observation at its bin's minimum (np.argmin's choice)
            hits = np.flatnonzero(resid == np.repeat(mins, counts))
            ks = hits[np.searchsorted(hits, starts)]
        else:  # a time went back inside the window: bin each observation
            idx = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, self._bins - 1)
            members = (np.flatnonzero(idx == b) for b in range(self._bins))
            ks = np.array([sel[np.argmin(resid[sel])] for sel in members if sel.size])
        if ks.size >= 2 and d[ks[-1]] - d[ks[0]] > 0:
            x, y = d[ks], resid[ks]
            dx = x - x.mean()
            slope = float(dx @ (y - y.mean()) / (dx @ dx))  # least squares (np.polyfit's SVD costs 10x more)
            slope = float(np.clip(slope, -self._max_slope, self._max_slope))
            # the envelope line must stay below every observation
            intercept = float(np.min(resid - slope * d))
            self.rate = 1.0 + slope / 1e9
            self.offset_ns = intercept
        else:
            self.offset_ns = float(np.min(resid))

    @property
    def ready(self) -> bool:
        return self._origin_device is not None

    def to_host_ns(self, device_s: float) -> int:
        if self._origin_device is None or self._origin_host is None:
            raise DaqError("ClockMapper: no observation yet; call add() first")
        d = float(device_s) - self._origin_device
        return int(round(self._origin_host + self.offset_ns + d * self.rate * 1e9))


class DeviceClock:
    """A device's own clock mapped onto the host clock; starts afresh when the device's clock restarts.

    bits: the width of a wrapping integer counter (Xbus SampleTimeFine: 32), or None for a clock
    that does not wrap (a CAN interface's timestamp in seconds). ticks_per_s: counter ticks per
    second (1 for seconds). jump_ns: a sample mapped further than this before its own arrival means
    the device clock restarted (power cycle, reconfiguration, a second source); a sample is never
    mapped after its arrival.
    """

    def __init__(self, jump_ns: int, bits: int | None = None, ticks_per_s: float = 1.0) -> None:
        if jump_ns <= 0 or ticks_per_s <= 0:
            raise DaqError("DeviceClock: expected jump_ns > 0 and ticks_per_s > 0")
        self.bits, self.ticks_per_s, self.jump_ns = bits, float(ticks_per_s), int(jump_ns)
        self.resets = 0
        self._restart()

    def _restart(self) -> None:
        self._last_device_s: float | None = None
        self._unwrap = None if self.bits is None else CounterUnwrapper(self.bits)
        self.mapper = ClockMapper()

    def _device_s(self, value: float) -> float:
        ticks = value if self._unwrap is None else self._unwrap.unwrap(int(value))
        return ticks / self.ticks_per_s

    def host_ns(self, value: float, arrival_ns: int) -> int:
        """The host time of a sample whose device clock read `value` and which arrived at `arrival_ns`.

        A restart shows in the device clock itself: it goes back (by more than a quarter of jump_ns), or
        runs ahead of the host (a sample mapped after its own arrival). A sample that arrives long after
        the mapping says it was taken is a reader that fell behind, not a restart: its mapped time is the
        right one (restarting there stamped a whole backlog with its reception times); only a device clock
        ten times jump_ns behind is taken for one that stopped.
        """
        device_s = self._device_s(value)
        last, self._last_device_s = self._last_device_s, device_s
        restarted = last is not None and device_s < last - self.jump_ns / 4e9
        if not restarted:
            self.mapper.add(device_s, arrival_ns)
            t = self.mapper.to_host_ns(device_s)
            restarted = t > arrival_ns + self.jump_ns // 100 or arrival_ns - t > 10 * self.jump_ns
        if restarted:
            self.resets += 1
            self._restart()
            device_s = self._device_s(value)
            self._last_device_s = device_s
            self.mapper.add(device_s, arrival_ns)
            t = self.mapper.to_host_ns(device_s)
        return min(t, int(arrival_ns))


@dataclass(frozen=True)
class StreamSpec:
    """A stream the resampler waits for. kind: "vector" (linear) or "quaternion" (slerp)."""

    name: str
    kind: str = "vector"


@dataclass
class Tick:
    """One grid tick: t_ns, the value of every stream at t_ns, and the streams that were late."""

    t_ns: int
    values: dict[str, np.ndarray]
    missing: tuple[str, ...] = ()
    last_arrival_ns: int = 0  # host time the last input this tick needed arrived (latency accounting)


@dataclass
class _Stream:
    spec: StreamSpec
    times: deque = field(default_factory=lambda: deque(maxlen=4096))
    values: deque = field(default_factory=lambda: deque(maxlen=4096))
    arrivals: deque = field(default_factory=lambda: deque(maxlen=4096))
    in_hole: bool = False  # the last value_at fell inside a hole of the stream

    def value_at(self, t_ns: int, max_hole_ns: int | None = None) -> np.ndarray | None:
        """Interpolated value at t_ns, or the held last value past the end; None if no data at all.

        Inside a hole of the stream (samples more than max_hole_ns apart around t_ns) the value before
        the hole is held and `self.in_hole` is set: the stream was quiet there, and a grid that reaches
        it late (the samples after the hole already in) must not interpolate across it."""
        times = self.times
        self.in_hole = False
        if not times:
            return None
        if t_ns <= times[0]:
            return self.values[0]
        if t_ns >= times[-1]:
            return self.values[-1]
        # binary search over a deque is O(log n) via bisect on a list view; the deque is short
        lo, hi = 0, len(times) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if times[mid] <= t_ns:
                lo = mid
            else:
                hi = mid
        t0, t1 = times[lo], times[hi]
        if max_hole_ns is not None and t1 - t0 > max_hole_ns and t_ns > t0:
            self.in_hole = True
            return self.values[lo]
        u = (t_ns - t0) / (t1 - t0) if t1 > t0 else 0.0
        v0, v1 = self.values[lo], self.values[hi]
        if self.spec.kind == "quaternion":
            return quaternion_slerp(v0, v1, u)
        return v0 + u * (v1 - v0)

    def arrival_for(self, t_ns: int) -> int:
        """Arrival time of the first sample at or after t_ns (the input that made the tick ready)."""
        for t, a in zip(self.times, self.arrivals, strict=True):
            if t >= t_ns:
                return a
        return self.arrivals[-1] if self.arrivals else 0

    def prune(self, before_ns: int) -> None:
        # keep one sample at or before `before_ns` for interpolation
        while len(self.times) > 2 and self.times[1] <= before_ns:
            self.times.popleft()
            self.values.popleft()
            self.arrivals.popleft()


class GridResampler:
    """Resample several streams onto one grid of period 1/rate_hz (host monotonic ns).

    ``push(name, t_ns, value, arrival_ns)`` adds a sample (t_ns already on the host
    clock); ``poll(now_ns)`` returns the ticks that are ready. The grid starts
    at the first multiple of the period after the first sample of any stream.
    Thread-safe: drivers push from their threads without waiting on the processing loop's poll.

    A tick waits for a stream that has not reached it yet for max_wait_s. It waits longer, up to
    max_backlog_s, while that stream is still delivering (a sample arrived within the last max_wait_s):
    a reader working through a backlog is late, not gone. Only a stream that has gone quiet for
    max_wait_s is given up on, and the tick is emitted with that stream named in ``missing``. A tick
    that falls in a hole of a stream (samples more than max_wait_s apart) names it in ``missing`` too,
    however late the grid reaches it: its samples after the hole are not interpolated back across it.
    """

    def __init__(
        self,
        streams: Iterable[StreamSpec],
        rate_hz: float = 100.0,
        max_wait_s: float = 0.05,
        max_backlog_s: float = 2.0,
    ) -> None:
        specs = list(streams)
        if not specs:
            raise DaqError("GridResampler: expected at least one stream")
        if rate_hz <= 0 or max_wait_s < 0 or max_backlog_s < max_wait_s:
            raise DaqError("GridResampler: expected rate_hz > 0 and 0 <= max_wait_s <= max_backlog_s")
        self.period_ns = int(round(1e9 / rate_hz))
        self.max_wait_ns = int(max_wait_s * 1e9)
        self.max_backlog_ns = int(max_backlog_s * 1e9)
        self._streams = {s.name: _Stream(s) for s in specs}
        # push() appends to a per-stream inbox (deque appends are atomic) and poll() drains them: the
        # readers never wait on the lock poll holds while it builds a batch of ticks
        self._inboxes: dict[str, deque] = {s.name: deque() for s in specs}
        self._next_tick: int | None = None
        self._lock = threading.Lock()  # poll against poll
        self._first_lock = threading.Lock()  # the first push that fixes the grid
        self.ticks_emitted = 0
        self.ticks_with_missing = 0
        self.late_samples = 0

    @property
    def stream_names(self) -> tuple[str, ...]:
        return tuple(self._streams)

    def push(self, name: str, t_ns: int, value: np.ndarray, arrival_ns: int | None = None) -> None:
        """Queue one sample; never waits for `poll` (the readers must not queue behind the tick thread)."""
        inbox = self._inboxes.get(name)
        if inbox is None:
            raise DaqError(f"GridResampler: unknown stream {name!r}; expected one of {sorted(self._streams)}")
        t = int(t_ns)
        inbox.append((t, np.asarray(value, dtype=np.float64), t if arrival_ns is None else int(arrival_ns)))
        if self._next_tick is None:
            with self._first_lock:
                if self._next_tick is None:
                    self._next_tick = (t // self.period_ns + 1) * self.period_ns

    def _drain(self) -> None:
        """Move queued samples into the streams (poll's thread only, under poll's lock)."""
        for name, inbox in self._inboxes.items():
            stream = self._streams[name]
            times, values, arrivals = stream.times, stream.values, stream.arrivals
            last = times[-1] if times else None
            while inbox:
                t, value, arrival = inbox.popleft()
                if last is not None and t <= last:
                    self.late_samples += 1  # out of order or repeated: interpolation needs monotone time
                    continue
                times.append(t)
                values.append(value)
                arrivals.append(arrival)
                last = t

    def next_tick_ns(self) -> int | None:
        return self._next_tick

    def _waits_for(self, stream: _Stream, t_ns: int, now_ns: int, hold_until_ns: int | None) -> bool:
        """Does the tick at t_ns still wait for this stream, which has not reached it?"""
        waited = now_ns - t_ns
        if waited < self.max_wait_ns or (hold_until_ns is not None and now_ns < hold_until_ns):
            return True
        delivering = bool(stream.arrivals) and now_ns - stream.arrivals[-1] < self.max_wait_ns
        return delivering and waited < self.max_backlog_ns

    def poll(self, now_ns: int, hold_until_ns: int | None = None) -> list[Tick]:
        """The ticks ready at host time now_ns. Until hold_until_ns no stream is given up on (the caller
        was itself starved and the readers have not had their turn yet)."""
        ticks: list[Tick] = []
        max_hole = max(self.max_wait_ns, self.period_ns)
        with self._lock:
            self._drain()
            while self._next_tick is not None:
                t = self._next_tick
                late = tuple(n for n, s in self._streams.items() if not s.times or s.times[-1] < t)
                if late and any(self._waits_for(self._streams[n], t, now_ns, hold_until_ns) for n in late):
                    break
                values: dict[str, np.ndarray] = {}
                missing = list(late)
                for name, s in self._streams.items():
                    v = s.value_at(t, max_hole)
                    if v is None:  # never seen: absent from values, named in missing
                        if name not in missing:
                            missing.append(name)
                        continue
                    if s.in_hole and name not in missing:  # quiet longer than the bounded wait: as if given up on
                        missing.append(name)
                    values[name] = v
                arrival = max(
                    (s.arrival_for(t) for n, s in self._streams.items() if n not in late and s.times),
                    default=now_ns,
                )
                ticks.append(Tick(t_ns=t, values=values, missing=tuple(missing), last_arrival_ns=arrival))
                self.ticks_emitted += 1
                if missing:
                    self.ticks_with_missing += 1
                for s in self._streams.values():
                    s.prune(t)
                self._next_tick = t + self.period_ns
        return ticks

    def counters(self) -> Mapping[str, int]:
        with self._lock:
            self._drain()
        return {
            "ticks_emitted": self.ticks_emitted,
            "ticks_with_missing": self.ticks_with_missing,
            "late_samples": self.late_samples,
        }
