"""RFT80 set-up and checks: identity, rate, filter and overload counts per sensor; re-addressing one sensor."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from calibration.errors import CalibrationError
from daq.config import LabConfig, SensorConfig
from daq.errors import DaqError

if TYPE_CHECKING:
    import can

    from daq.devices.rft80 import Rft80Driver

FACTORY_IDS = (0x64, 0x01, 0x02)


@dataclass(frozen=True)
class SensorReport:
    """What one sensor says about itself (after its rate and filter were set, when they were)."""

    name: str
    command_id: int
    model: str
    serial: str
    firmware: str
    rate_hz: float
    filter_hz: float | None
    overload_counts: tuple[int, ...]
    changed: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        filt = _filter_text(self.filter_hz)
        over = ", ".join(
            f"{axis} {n}" for axis, n in zip(("Fx", "Fy", "Fz", "Tx", "Ty", "Tz"), self.overload_counts, strict=True)
        )
        out = [
            f"{self.name} (command ID 0x{self.command_id:02X}): {self.model}, serial {self.serial}, "
            f"firmware {self.firmware}",
            f"  output rate {self.rate_hz:g} Hz, filter {filt}",
            f"  overload counts: {over}" + ("  <- the sensor was overloaded" if any(self.overload_counts) else ""),
        ]
        if self.changed:
            out.append("  set from the configuration: " + "; ".join(self.changed))
        return out


def _filter_text(cutoff_hz: float | None) -> str:
    return "off" if cutoff_hz is None else f"{cutoff_hz:g} Hz"


def check_sensor(driver: Rft80Driver, cfg: SensorConfig, apply: bool = True) -> SensorReport:
    """Read one sensor's identity and settings; with `apply`, set rate and filter from `cfg` first."""
    changed: list[str] = []
    try:
        ident = driver.identity()
        if apply:
            rate, cutoff = driver.read_rate_hz(), driver.read_filter_cutoff_hz()
            driver.apply_settings(cfg.output_rate_hz, cfg.filter_hz)
            if rate != float(cfg.output_rate_hz):
                changed.append(f"output rate {rate:g} -> {cfg.output_rate_hz} Hz")
            want = None if cfg.filter_hz is None else float(cfg.filter_hz)
            if cutoff != want:
                changed.append(f"filter {_filter_text(cutoff)} -> {_filter_text(want)}")
        return SensorReport(
            cfg.name,
            cfg.command_id,
            ident["model"],
            ident["serial"],
            ident["firmware"],
            driver.read_rate_hz(),
            driver.read_filter_cutoff_hz(),
            tuple(driver.read_overload_counts()),
            tuple(changed),
        )
    except DaqError as exc:
        raise CalibrationError(
            f"sensor {cfg.name!r} (command ID 0x{cfg.command_id:02X}, TX 0x{cfg.tx1_id:02X}/0x{cfg.tx2_id:02X}): {exc}"
        ) from exc


def check_sensors(bus: can.BusABC, config: LabConfig, apply: bool = True) -> tuple[list[SensorReport], list[str]]:
    """Every configured sensor on an opened python-can bus: (reports, errors of those that failed)."""
    from daq.devices.rft80 import Rft80Bus, Rft80Sensor

    rft = Rft80Bus(bus, [Rft80Sensor.from_config(s) for s in config.sensors])
    reports, errors = [], []
    with rft:
        for s in config.sensors:
            try:
                reports.append(check_sensor(rft[s.name], s, apply))
            except CalibrationError as exc:
                errors.append(str(exc))
    return reports, errors


def ids_from_reply(arbitration_id: int, data: bytes, command_id: int) -> tuple[int, int, int] | None:
    """(command, TX1, TX2) if this frame is the TX1 of a read-IDs reply of the sensor on `command_id`,
    else None (any other frame on the bus is ignored)."""
    from daq.devices.rft80_codec import CMD_READ_IDS

    # TX1 of the reply: D1 = 0x05, then the current command, TX1, TX2 IDs; it is sent on that TX1 ID
    if len(data) != 8 or data[0] != CMD_READ_IDS or data[1] != command_id or arbitration_id != data[2]:
        return None
    if len({data[1], data[2], data[3]}) != 3 or 0 in (data[2], data[3]):
        return None
    return data[1], data[2], data[3]


def discover_ids(bus: can.BusABC, command_id: int, timeout_s: float = 0.5) -> tuple[int, int, int]:
    """Ask the sensor listening on `command_id` for its IDs (read-IDs reply), whatever its TX IDs are."""
    import can

    from daq.devices.rft80_codec import CMD_READ_IDS, encode_command

    bus.send(can.Message(arbitration_id=command_id, data=encode_command(CMD_READ_IDS), is_extended_id=False))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(max(0.0, deadline - time.monotonic()))
        if msg is None:
            break
        ids = ids_from_reply(msg.arbitration_id, bytes(msg.data), command_id)
        if ids is not None:
            return ids
    raise CalibrationError(
        f"re-address: no sensor answers on command ID 0x{command_id:02X} within {timeout_s:g} s "
        f"(factory default 0x{FACTORY_IDS[0]:02X}; is it alone on the bus and powered?)"
    )


def readdress(bus: can.BusABC, old_command_id: int, new_ids: tuple[int, int, int]) -> tuple[int, int, int]:
    """Give the one sensor on the bus answering `old_command_id` the IDs `new_ids` (after its next power
    cycle). Returns the IDs it had; CalibrationError if it refuses or does not take them."""
    from daq.devices.rft80 import Rft80Bus, Rft80Sensor

    ids = tuple(int(i) for i in new_ids)
    if len(set(ids)) != 3 or not all(1 <= i <= 255 for i in ids):
        raise CalibrationError(f"--readdress: expected three distinct new IDs 1-255, got {ids}")
    old = discover_ids(bus, old_command_id)
    rft = Rft80Bus(bus, [Rft80Sensor("sensor", *old)])
    with rft:
        try:
            rft["sensor"].set_ids(*ids)
            current, pending = rft["sensor"].read_ids()
        except DaqError as exc:
            raise CalibrationError(f"re-address sensor 0x{old_command_id:02X}: {exc}") from exc
    if pending != ids:
        raise CalibrationError(f"re-address: the sensor reports pending IDs {pending}, expected {ids}")
    return current
