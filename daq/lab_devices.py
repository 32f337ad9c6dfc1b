"""The lab's devices as the daemon runs them: open, identify, start, supervise counters, stop.

One RFT80 bus (three sensors on one python-can bus), one Xbus driver per configured tracker and the
MVN UDP receiver. `start` hands every sample to the sinks it is given (on the drivers' threads) and
waits, bounded, for each device to answer; what did not answer is named in `missing` (an error
unless allowed, a gap in its stream otherwise) and what did is described in `info` (recorded in the
session's metadata). Timeouts that guard against a busy host are in clock time, scaled by `speed`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from daq.can_bus import describe_bus, open_lab_bus
from daq.config import LabConfig, TrackerConfig
from daq.devices.mvn import MvnReceiver
from daq.devices.rft80 import Rft80Bus, Rft80Sensor
from daq.devices.xbus import XbusTrackerDriver
from daq.errors import DaqError, DeviceError
from daq.samples import ImuSample, PoseSample, WrenchSample

if TYPE_CHECKING:
    import can


class LabDevices:
    """The RFT80 bus, the trackers and the MVN stream of one lab configuration."""

    def __init__(
        self,
        config: LabConfig,
        trackers: list[TrackerConfig],
        speed: float = 1.0,
        startup_timeout_s: float = 5.0,
        warn: Callable[[str], None] = print,
        notice: Callable[[str, str, dict[str, Any]], None] | None = None,
    ) -> None:
        self.config = config
        self.trackers = trackers
        self.speed = speed
        self.startup_timeout_s = startup_timeout_s
        self.warn = warn
        self.notice = notice  # notice(device, kind, fields): a stream restarted, or is being refused
        self.info: dict[str, Any] = {}
        self.missing: list[str] = []
        self._bus: can.BusABC | None = None
        self.rft80: Rft80Bus | None = None
        self.xbus: dict[str, XbusTrackerDriver] = {}
        self.mvn: MvnReceiver | None = None

    def start(
        self,
        on_wrench: Callable[[WrenchSample], None],
        on_imu: Callable[[ImuSample], None],
        on_pose: Callable[[PoseSample], None],
    ) -> None:
        """Open and identify every device and start its stream; what did not answer goes to `missing`."""
        self._start_rft80(on_wrench)
        self._start_xsens(on_imu, on_pose)
        self._wait_for_xsens()

    def _start_rft80(self, on_wrench: Callable[[WrenchSample], None]) -> None:
        cfg, speed = self.config, self.speed
        self._bus = open_lab_bus(cfg)
        bus = describe_bus(cfg)
        self.rft80 = Rft80Bus(
            self._bus,
            [Rft80Sensor.from_config(s) for s in cfg.sensors],
            sink=on_wrench,
            stale_timeout_s=0.1 * speed,
            restart_interval_s=0.5 * speed,
            # udp_multicast is the simulated lab in another process (daq.netns): on a loaded host its
            # simulators' thread answers late, where a sensor on a wire answers within a few ms
            reply_timeout_s=2.0 if cfg.can.interface == "udp_multicast" else 0.2,
        )
        self.rft80.start()
        for i, s in enumerate(cfg.sensors):
            driver = self.rft80[s.name]
            try:
                info: dict[str, Any] = driver.identity()
                driver.apply_settings(s.output_rate_hz, s.filter_hz)
                info.update(rate_hz=driver.read_rate_hz(), filter_hz=driver.read_filter_cutoff_hz())
                info.update(command_id=s.command_id, tx1_id=s.tx1_id, tx2_id=s.tx2_id, frame=s.frame)
                self.info[f"rft80/{s.name}"] = info
            except DeviceError as exc:
                self.missing.append(f"{exc} (on {bus}; ID set by {cfg.source} sensors[{i}].command_id)")
        for s in cfg.sensors:
            self.rft80[s.name].start_streaming()  # a sensor that did not answer starts when it comes

    def _start_xsens(self, on_imu: Callable[[ImuSample], None], on_pose: Callable[[PoseSample], None]) -> None:
        speed = self.speed
        for t in self.trackers:
            d = XbusTrackerDriver(
                t.port,
                t.name,
                sink=on_imu,
                rate_hz=t.rate_hz,
                baudrate=t.baud,
                stale_timeout_s=0.5 * speed,
                reconfigure_after_s=2.0 * speed,
            )
            d.start()
            self.xbus[t.name] = d
        mvn = self.config.xsens.mvn
        notice = self.notice
        self.mvn = MvnReceiver(
            on_pose,
            host=mvn.host,
            port=mvn.port,
            character_id=mvn.character_id,
            stale_timeout_s=0.5 * speed,
            on_notice=None if notice is None else (lambda kind, fields: notice("mvn", kind, fields)),
            reject_warn_s=1.0 * speed,
        )
        self.mvn.start()

    def _wait_for_xsens(self) -> None:
        assert self.mvn is not None
        deadline = time.monotonic() + self.startup_timeout_s
        pending = set(self.xbus) | {"mvn"}
        while pending and time.monotonic() < deadline:
            for name in list(pending):
                if name == "mvn":
                    if self.mvn.received:
                        pending.discard(name)
                elif self.xbus[name].device_id is not None and self.xbus[name].received:
                    pending.discard(name)
            time.sleep(0.02)
        keys = {t.name: f"xsens.trackers[{i}].port" for i, t in enumerate(self.config.xsens.trackers or ())}
        for name, d in self.xbus.items():
            if name in pending:
                self.missing.append(
                    f"tracker {name} on {d.port} ({self.config.source} {keys.get(name, 'xsens.trackers')}): "
                    f"not configured within {self.startup_timeout_s} s ({d.errors[-1] if d.errors else 'no answer'})"
                )
            else:
                self.info[f"xsens/{name}"] = {"device_id": f"0x{d.device_id:08X}", "port": d.port, "rate_hz": d.rate_hz}
        mvn = self.config.xsens.mvn
        if "mvn" in pending:
            self.missing.append(
                f"MVN stream: nothing received on UDP {mvn.host}:{mvn.port} ({self.config.source} xsens.mvn.host, "
                f".port, .character_id {mvn.character_id}) within {self.startup_timeout_s} s"
            )
        else:
            self.info["mvn"] = {"host": mvn.host, "port": mvn.port, "character_id": mvn.character_id}

    def counters(self) -> dict[str, Any]:
        """Every device's counters (drops, stale, errors), by device."""
        out: dict[str, Any] = {}
        if self.rft80 is not None:
            out["rft80"] = self.rft80.counters()
        for name, d in self.xbus.items():
            out[f"xsens/{name}"] = d.counters()
        if self.mvn is not None:
            out["mvn"] = self.mvn.counters()
        return out

    def stop(self) -> None:
        for d in list(self.xbus.values()):
            d.stop()
        if self.mvn is not None:
            self.mvn.stop()
        if self.rft80 is not None:
            try:
                self.rft80.stop()
            except DaqError as exc:
                self.warn(f"RFT80 bus stop: {exc}")
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None


def stale_streams(counters: Mapping[str, Any]) -> list[str]:
    """The names of the devices (rft80/<sensor>, xsens/<tracker>, mvn) whose counters say stale."""
    out: dict[str, bool] = {}
    for name, c in counters.items():
        if "sensors" in c:
            for s, sc in c["sensors"].items():
                out[f"rft80/{s}"] = bool(sc.get("stale"))
        else:
            out[name] = bool(c.get("stale"))
    return sorted(n for n, stale in out.items() if stale)
