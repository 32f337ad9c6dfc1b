"""The lab's RFT80 cuffs and their Xsens trackers streaming into buffers, read as windows on a common grid."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from calibration.errors import CalibrationError
from calibration.stillness import Stillness, StillnessThresholds, assess_stillness
from daq import clock
from daq.can_bus import describe_bus
from daq.config import LabConfig
from daq.errors import DaqError
from daq.samples import ImuSample, WrenchSample

if TYPE_CHECKING:
    import can

    from daq.devices.rft80 import Rft80Bus
    from daq.devices.xbus import XbusTrackerDriver

GRID_HZ = 100.0
TRACKER_GAP_NS = 500_000_000
"""The longest silence of a tracker inside a window (a held orientation may be reused that long)."""
WRENCH_GAP_NS = 500_000_000
"""The longest silence of a sensor inside a window (empty grid bins take the previous bin's mean)."""


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D boolean array."""
    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


class LabStreams:
    """Wrench samples of every configured sensor and orientations of its tracker, kept for `buffer_s`.

    Sensors are in body-frame order (clavicle, upper_arm, forearm). Samples are stamped on arrival
    with `daq.clock` (so a simulated clock, when installed, is the time base). `window(seconds)` puts
    the latest `seconds` on a `rate_hz` grid: per bin the mean of the wrench samples, and the last
    orientation received before the bin's end.
    """

    def __init__(self, config: LabConfig, rate_hz: float = GRID_HZ, buffer_s: float = 30.0) -> None:
        self.config = config
        self.sensor_configs = config.sensors_by_frame()
        self.sensors = tuple(s.name for s in self.sensor_configs)
        self.rate_hz = float(rate_hz)
        self.buffer_s = float(buffer_s)
        self._lock = threading.Lock()
        self._wrenches: dict[str, deque[tuple[int, np.ndarray]]] = {s: deque() for s in self.sensors}
        self._quats: dict[str, deque[tuple[int, np.ndarray]]] = {s: deque() for s in self.sensors}
        self._tracker_sensor: dict[str, str] = {}
        self.bus: can.BusABC | None = None
        self.rft: Rft80Bus | None = None
        self.trackers: list[XbusTrackerDriver] = []

    # -- lifecycle

    def open(self, *, trackers: bool = True) -> None:
        """Open the CAN bus and the trackers' ports and start streaming; CalibrationError naming what fails."""
        from daq.can_bus import open_lab_bus
        from daq.devices.rft80 import Rft80Bus, Rft80Sensor
        from daq.devices.xbus import XbusTrackerDriver

        try:
            self.bus = open_lab_bus(self.config)
            self.rft = Rft80Bus(
                self.bus,
                [Rft80Sensor.from_config(s) for s in self.sensor_configs],
                sink=self._on_wrench,
                stale_timeout_s=1.0,
            )
            self.rft.start()
        except DaqError as exc:
            self.close()
            raise CalibrationError(f"{self.config.source}: [can]: {exc}") from exc
        if trackers:
            for s in self.sensor_configs:
                try:
                    t = self.config.xsens.tracker_for(s.name)
                except KeyError:
                    self.close()
                    raise CalibrationError(
                        f"{self.config.source}: xsens.trackers: expected a tracker for sensor {s.name!r}"
                    ) from None
                self._tracker_sensor[t.name] = s.name
                driver = XbusTrackerDriver(t.port, t.name, sink=self._on_imu, rate_hz=t.rate_hz, baudrate=t.baud)
                driver.start()
                self.trackers.append(driver)

    def start_streaming(self) -> None:
        assert self.rft is not None  # open() makes it
        try:
            self.rft.start_streaming()
        except DaqError as exc:
            raise CalibrationError(f"RFT80 sensors: cannot start streaming: {exc}") from exc

    def close(self) -> None:
        for t in self.trackers:
            t.stop()
        self.trackers = []
        if self.rft is not None:
            self.rft.stop()
            self.rft = None
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001 - closing a failed bus must not hide the first error
                pass
            self.bus = None

    def __enter__(self) -> LabStreams:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sinks (driver threads)

    def _trim(self, buf: deque[tuple[int, np.ndarray]], now: int) -> None:
        limit = now - int(self.buffer_s * 1e9)
        while buf and buf[0][0] < limit:
            buf.popleft()

    def _on_wrench(self, sample: WrenchSample) -> None:
        now = clock.monotonic_ns()
        with self._lock:
            buf = self._wrenches.get(sample.sensor)
            if buf is not None:
                buf.append((now, np.asarray(sample.wrench, dtype=np.float64)))
                self._trim(buf, now)

    def _on_imu(self, sample: ImuSample) -> None:
        now = clock.monotonic_ns()
        sensor = self._tracker_sensor.get(sample.tracker)
        with self._lock:
            buf = self._quats.get(sensor) if sensor is not None else None
            if buf is not None:
                buf.append((now, np.asarray(sample.quaternion, dtype=np.float64)))
                self._trim(buf, now)

    # -- reading

    def missing(self, since_ns: int) -> list[str]:
        """The streams with nothing received since `since_ns`, named for an error message."""
        out = []
        with self._lock:
            for s in self.sensor_configs:
                w = self._wrenches[s.name]
                if not w or w[-1][0] < since_ns:
                    out.append(
                        f"sensor {s.name!r} (command ID 0x{s.command_id:02X} on {describe_bus(self.config)}) "
                        "sends no wrenches"
                    )
                if self.trackers:
                    q = self._quats[s.name]
                    if not q or q[-1][0] < since_ns:
                        t = self.config.xsens.tracker_for(s.name)
                        driver = next((d for d in self.trackers if d.name == t.name), None)
                        last = driver.errors[-1] if driver is not None and driver.errors else None
                        out.append(
                            f"tracker {t.name!r} (port {t.port}) sends no orientation" + (f" ({last})" if last else "")
                        )
        return out

    def wait_for_data(self, timeout_s: float = 3.0) -> None:
        """Block until every stream has delivered; CalibrationError naming each silent one."""
        start = clock.monotonic_ns()
        deadline = start + int(timeout_s * 1e9)
        while clock.monotonic_ns() < deadline:
            if not self.missing(start):
                return
            clock.sleep(0.05)
        missing = self.missing(start)
        if missing:
            raise CalibrationError(
                f"{self.config.source}: no data within {timeout_s:g} s: "
                + "; ".join(missing)
                + " (powered, connected and addressed as in the configuration?)"
            )

    def window(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """The latest `seconds` on the grid: wrenches (N, S, 6) N, N·m and quaternions (N, S, 4).

        Without trackers the orientation is identity. CalibrationError if a stream has a gap."""
        dt_ns = int(round(1e9 / self.rate_hz))
        n = max(2, int(round(seconds * self.rate_hz)))
        with self._lock:
            wr = {s: list(b) for s, b in self._wrenches.items()}
            qs = {s: list(b) for s, b in self._quats.items()}
        ends = [b[-1][0] for b in wr.values() if b]
        if self.trackers:
            ends += [b[-1][0] for b in qs.values() if b]
        if len(ends) < len(wr) + (len(qs) if self.trackers else 0):
            raise CalibrationError("acquisition: a stream has delivered nothing yet")
        t_end = min(ends)
        edges = t_end - dt_ns * np.arange(n, -1, -1)  # (n + 1,) bin edges, oldest first
        w_out = np.empty((n, len(self.sensors), 6))
        q_out = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, len(self.sensors), 1))
        for i, s in enumerate(self.sensors):
            t = np.array([x[0] for x in wr[s]], dtype=np.int64)
            v = np.array([x[1] for x in wr[s]])
            idx = np.searchsorted(edges, t, side="right") - 1  # bin of each sample (-1 / n: outside)
            keep = (idx >= 0) & (idx < n)
            counts = np.bincount(idx[keep], minlength=n)
            empty = counts == 0
            gap_ns = _longest_run(empty) * dt_ns
            if gap_ns > WRENCH_GAP_NS or np.all(empty):
                raise CalibrationError(
                    f"acquisition: sensor {s!r} was silent for {gap_ns / 1e9:.2f} s in the last {seconds:g} s "
                    f"(more than {WRENCH_GAP_NS / 1e9:g} s: frames lost, or a stalled sensor)"
                )
            sums = np.zeros((n, 6))
            np.add.at(sums, idx[keep], v[keep])
            means = sums / np.maximum(counts, 1)[:, None]
            # host-side arrival jitter leaves some bins empty: they take the previous bin's value
            filled = np.maximum.accumulate(np.where(empty, 0, np.arange(n)))
            first = int(np.argmax(~empty))
            filled[:first] = first
            w_out[:, i] = means[filled]
            if self.trackers:
                tq = np.array([x[0] for x in qs[s]], dtype=np.int64)
                vq = np.array([x[1] for x in qs[s]])
                last = np.searchsorted(tq, edges[1:], side="right") - 1
                age = edges[1:] - tq[np.maximum(last, 0)]
                if np.any(last < 0) or np.any(age > TRACKER_GAP_NS):
                    raise CalibrationError(
                        f"acquisition: the tracker of sensor {s!r} was silent for {age.max() / 1e9:.2f} s in the last "
                        f"{seconds:g} s (more than {TRACKER_GAP_NS / 1e9:g} s)"
                    )
                q_out[:, i] = vq[last]
        return w_out, q_out

    def stillness(self, thresholds: StillnessThresholds) -> Stillness:
        w, q = self.window(thresholds.window_s)
        return assess_stillness(w, q, self.sensors, thresholds)

    def wait_until_still(
        self,
        thresholds: StillnessThresholds,
        timeout_s: float = 60.0,
        on_readout: Callable[[Stillness], None] | None = None,
        readout_every_s: float = 0.2,
    ) -> Stillness:
        """Poll the stillness of the last window until it is still (the readout callback sees every
        figure); CalibrationError after `timeout_s`."""
        clock.sleep(thresholds.window_s + 2.0 / self.rate_hz)  # a full window of fresh data first
        deadline = clock.monotonic_ns() + int(timeout_s * 1e9)
        verdict: Stillness | None
        while True:
            try:
                verdict = self.stillness(thresholds)
                problem = "" if verdict.still else "; ".join(verdict.reasons)
            except CalibrationError as exc:  # a stream paused: not a verdict yet, keep waiting
                verdict, problem = None, str(exc)
            if verdict is not None and on_readout is not None:
                on_readout(verdict)
            if verdict is not None and verdict.still:
                return verdict
            if clock.monotonic_ns() > deadline:
                raise CalibrationError(f"not still within {timeout_s:g} s: {problem}")
            clock.sleep(readout_every_s)

    def record(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """Wait `seconds` from now, then return that window (wrenches (N, S, 6), quaternions (N, S, 4))."""
        clock.sleep(seconds + 2.0 / self.rate_hz)
        return self.window(seconds)
