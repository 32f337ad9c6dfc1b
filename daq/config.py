"""The lab configuration: one TOML file describing a lab set-up, each table declared once as a frozen dataclass.

Every key, its unit and its default is documented in docs/lab-config.md and
in the commented embedded default, daq/default_lab.toml (the simulated lab).
The dataclasses below are the declaration (`daq.config_fields`): reading
(`load_config`, `LabConfig.from_mapping`) and writing back
(`config_to_mapping`, `config_to_toml`, ``rhhi config show``) both follow it.
A key left out takes its default; an unknown key, a wrong type or an
out-of-range value raises `daq.errors.ConfigError` naming the file, the
dotted key (``sensors[1].tx1_id``) and what was expected. Checks across
fields (distinct CAN IDs, a tracker's sensor exists, cut-offs below Nyquist)
are made after decoding, in `_check`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from msgspec import Meta

from daq.body import JOINT_NAMES, SEGMENT_NAMES
from daq.body.joints import CuffSegment
from daq.config_fields import number, text, to_document
from daq.errors import ConfigError
from daq.samples import SENSOR_NAMES, SensorFrame
from daq.settings import (
    CUTOFF_FIELDS,
    CUTOFF_WHAT,
    QDOT_METHODS,  # noqa: F401 - the [processing] choices, named here as before
    ProcessingSettings,
)
from daq.tomlcheck import Checker, decode, number_expected, parse_toml, read_toml
from daq.tomlwriter import dumps, join_key

DEFAULT_CONFIG_NAME = "default_lab.toml"
EMBEDDED_SOURCE = "<embedded default_lab.toml>"

# RFT80 tables (protocols/rft80-can.md): output rate parameter 1-8 and filter parameter 1-14.
Rft80OutputRate = Literal[10, 20, 50, 100, 200, 333, 500, 1000]
Rft80FilterCutoff = Literal[500, 300, 200, 150, 100, 50, 40, 30, 20, 10, 5, 3, 2, 1]
RFT80_OUTPUT_RATES_HZ: tuple[int, ...] = get_args(Rft80OutputRate)
RFT80_FILTER_CUTOFFS_HZ: tuple[int, ...] = get_args(Rft80FilterCutoff)

# Xsens MTi output rates: the divisors of its 400 Hz internal rate (MTData2 rate field).
XbusOutputRate = Literal[1, 2, 4, 5, 8, 10, 16, 20, 25, 40, 50, 80, 100, 200, 400]
XbusBaudRate = Literal[9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 2000000, 4000000]
XBUS_OUTPUT_RATES_HZ: tuple[int, ...] = get_args(XbusOutputRate)
XBUS_BAUD_RATES: tuple[int, ...] = get_args(XbusBaudRate)

# Body segments a cuff can sit on (the pelvis is fixed: a cuff there would carry nothing), and
# the segment each sensor frame sits on unless the file says otherwise (as daq.body.default_mounts).
CUFF_SEGMENTS: tuple[str, ...] = SEGMENT_NAMES[1:]
DEFAULT_SEGMENT_OF_FRAME: dict[str, str] = {
    "clavicle": "shoulder",
    "upper_arm": "upper_arm",
    "forearm": "forearm",
}

_MAX_SOCKET_PATH_BYTES = 107  # sun_path is 108 bytes including the terminating NUL

DEFAULT_OUTPUT_RATE_HZ: Rft80OutputRate = 500  # 3 sensors x 2 frames x 500 Hz: about 40 % of the 1 Mbit/s bus
DEFAULT_FILTER_HZ: Rft80FilterCutoff | None = 100  # the sensor's own first-order anti-alias low-pass
DEFAULT_FORCE_DIVIDER = 50.0  # RFT80-6A01 counts per N
DEFAULT_TORQUE_DIVIDER = 1000.0  # RFT80-6A01 counts per N·m (not the 2000 of older vendor code)
DEFAULT_TRACKER_BAUD: XbusBaudRate = 921600
DEFAULT_TRACKER_RATE_HZ: XbusOutputRate = 100

Name = Annotated[str, text("a name of letters, digits, '_' or '-'", pattern=r"\A[A-Za-z0-9_-]+\Z")]
CanId = Annotated[int, Meta(ge=1, le=255, description="a CAN ID", extra={"hex": True})]
Host = Annotated[str, text("a host name or IP address")]
UdpPort = Annotated[int, Meta(ge=1, le=65535, description="a UDP port")]


def can_interfaces() -> frozenset[str]:
    """The python-can interface names a configuration may use: python-can's own and its installed plugins'."""
    import can.interfaces

    return can.interfaces.VALID_INTERFACES


# Keys of [can] that are rhhi's own fields; every other key is a python-can Bus keyword, passed through.
CAN_FIELDS = ("interface", "channel", "bitrate")
# Bus() keywords that would change how python-can resolves the configuration, not the bus: refused in [can].
CAN_RESERVED = ("bustype", "context", "config_context", "ignore_config")
CanOption = str | int | float | bool


@dataclass(frozen=True)
class CanConfig:
    """The CAN bus all three sensors share, as python-can opens it.

    A [can] table names the python-can `interface` (required in it), its `channel` and `bitrate`
    (bit/s); every further key (``fd``, ``data_bitrate``, ``serial``, ``app_name``, ``tty_baudrate``...)
    is passed to ``can.Bus`` as it is (`options`), and python-can's own configuration is ignored.
    A lab file without a [can] table (interface None) leaves the bus to python-can's configuration
    (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``~/.canrc``, ``can.ini``) exactly as
    ``can.Bus()`` resolves it; `daq.can_bus` opens and describes both.
    """

    interface: Annotated[str, text("a python-can interface name")] | None = None
    channel: Annotated[str, text("a non-empty channel name")] | None = None
    bitrate: Annotated[int, Meta(ge=10_000, le=1_000_000, description="a bitrate (bit/s)")] | None = None
    options: Annotated[tuple[tuple[str, CanOption], ...], Meta(extra={"in_file": False})] = ()

    @property
    def from_python_can(self) -> bool:
        """True when the bus is python-can's own configuration (no [can] table)."""
        return self.interface is None

    def bus_kwargs(self) -> dict[str, Any]:
        """The keywords for ``can.Bus`` (with ``ignore_config=True``); {} for python-can's own configuration."""
        if self.interface is None:
            return {}
        out: dict[str, Any] = {"interface": self.interface}
        if self.channel is not None:
            out["channel"] = self.channel
        if self.bitrate is not None:
            out["bitrate"] = self.bitrate
        out.update(self.options)
        return out

    def describe(self) -> str:
        """One short text naming the bus, for messages: ``pcan PCAN_USBBUS1 at 1000000 bit/s``."""
        if self.interface is None:
            return "python-can's own configuration (no [can] table)"
        words = [self.interface, self.channel or "(its default channel)"]
        if self.bitrate is not None:
            words.append(f"at {self.bitrate} bit/s")
        return " ".join(words)


@dataclass(frozen=True)
class SensorConfig:
    """One RFT80-6A01 cuff sensor.

    frame: the body-model sensor frame it is ("clavicle", "upper_arm", "forearm"); fixes its row
    in the (3, 6) wrench array. segment: the body segment its cuff is strapped to (default: the
    frame's usual segment, DEFAULT_SEGMENT_OF_FRAME).
    command_id / tx1_id / tx2_id: its three 11-bit CAN identifiers (1-255, distinct bus-wide).
    output_rate_hz: one of RFT80_OUTPUT_RATES_HZ. filter_hz: its built-in first-order
    low-pass cut-off (one of RFT80_FILTER_CUTOFFS_HZ) or None for off.
    force_divider / torque_divider: counts per N and per N·m (RFT80-6A01: 50 and 1000).
    """

    name: Name
    frame: SensorFrame
    command_id: CanId
    tx1_id: CanId
    tx2_id: CanId
    output_rate_hz: Annotated[Rft80OutputRate, Meta(description="an RFT80 output rate (Hz)")] = DEFAULT_OUTPUT_RATE_HZ
    filter_hz: Annotated[
        Rft80FilterCutoff | None,
        Meta(description="an RFT80 filter cut-off (Hz)", extra={"none": "off"}),
    ] = DEFAULT_FILTER_HZ
    force_divider: Annotated[float, number("counts per N", gt=0.0)] = DEFAULT_FORCE_DIVIDER
    torque_divider: Annotated[float, number("counts per N·m", gt=0.0)] = DEFAULT_TORQUE_DIVIDER
    segment: CuffSegment = ""  # type: ignore[assignment]  # "": the frame's usual segment

    def __post_init__(self) -> None:
        if not self.segment:
            object.__setattr__(self, "segment", DEFAULT_SEGMENT_OF_FRAME.get(self.frame, ""))

    @property
    def can_ids(self) -> tuple[int, int, int]:
        return (self.command_id, self.tx1_id, self.tx2_id)


DEFAULT_SENSORS: tuple[SensorConfig, ...] = (
    SensorConfig("clavicle", "clavicle", 0xF0, 0xF1, 0xF2),
    SensorConfig("upper_arm", "upper_arm", 0xF8, 0xF9, 0xFA),
    SensorConfig("forearm", "forearm", 0xE6, 0xE7, 0xE8),
)


@dataclass(frozen=True)
class TrackerConfig:
    """One Xsens cuff tracker on Xbus: serial port, baud rate, output rate (Hz), and its sensor."""

    name: Name
    sensor: Annotated[str, text("the name of one of the [[sensors]]")]
    port: Annotated[str, text("a serial port path")]
    baud: Annotated[XbusBaudRate, Meta(description="a baud rate")] = DEFAULT_TRACKER_BAUD
    rate_hz: Annotated[XbusOutputRate, Meta(description="an Xsens output rate (Hz)")] = DEFAULT_TRACKER_RATE_HZ


@dataclass(frozen=True)
class MvnConfig:
    """MVN network streaming input: the UDP address MVN sends to, and the character (avatar) ID."""

    host: Host = "127.0.0.1"
    port: UdpPort = 9763
    character_id: Annotated[int, Meta(ge=0, le=255)] = 0


@dataclass(frozen=True)
class XsensConfig:
    """The cuff trackers (None: one per sensor, `default_trackers`) and the MVN stream."""

    trackers: tuple[TrackerConfig, ...] | None = None
    mvn: MvnConfig = field(default_factory=MvnConfig)

    def tracker_for(self, sensor: str) -> TrackerConfig:
        for tracker in self.trackers or ():
            if tracker.sensor == sensor:
                return tracker
        raise KeyError(sensor)


def default_trackers(sensors: tuple[SensorConfig, ...]) -> tuple[TrackerConfig, ...]:
    """One tracker per sensor, named after it, on /dev/ttyUSB0, 1, 2 in sensor order."""
    return tuple(TrackerConfig(name=s.name, sensor=s.name, port=f"/dev/ttyUSB{i}") for i, s in enumerate(sensors))


@dataclass(frozen=True)
class SubjectConfig:
    """The patient (wearer) the body model is scaled to: height (m) and mass (kg)."""

    height_m: Annotated[float, number("a height in metres", ge=0.5, le=2.5)] = 1.70
    mass_kg: Annotated[float, number("a mass in kg", ge=10.0, le=300.0)] = 65.0


ProcessingConfig = ProcessingSettings
"""The [processing] table is the processing chain's settings (daq.settings), under its old name."""


@dataclass(frozen=True)
class RecordingConfig:
    """Where session MCAP files go (relative paths: from the command's working directory)."""

    directory: Annotated[Path, Meta(description="a directory path")] = Path("recordings")
    zstd_level: Annotated[int, Meta(ge=1, le=22, description="a zstd compression level (1-22)")] = 14


@dataclass(frozen=True)
class ControlConfig:
    """The daemon's Unix-domain control socket (at most 107 bytes: checked in `_check`).

    A leading ``$XDG_RUNTIME_DIR`` is the user's private runtime directory (daq.control.resolve_socket_path).
    """

    socket_path: Annotated[Path, Meta(description="a Unix socket path")] = Path("$XDG_RUNTIME_DIR/rhhi-daq.sock")


@dataclass(frozen=True)
class CalibrationConfig:
    """The calibration file (daq/calibration_file.py) the daemon applies and the CLI writes."""

    file: Annotated[Path, Meta(description="a file path")] = Path("calibration.toml")


DEFAULT_TORQUE_LIMITS_NM: tuple[float, ...] = (
    60.0,
    60.0,
    60.0,
    30.0,
    30.0,
    40.0,
    40.0,
    40.0,
    25.0,
    10.0,
)


# 20 N·m/s: 0.2 N·m a 10 ms tick, where TP-GMM's output was seen to step by up to 0.9 N·m at a task
# point; a therapist's torques change far slower (seconds per reach).
DEFAULT_RATE_LIMIT_NM_PER_S = 20.0


@dataclass(frozen=True)
class PredictionConfig:
    """On-line prediction output: UDP destination of τ̂, per-joint |τ̂| limits (N·m), step budget.

    torque_limits_nm: (10,) in JOINT_NAMES order; τ̂ is clipped to ±limit before it is sent.
    In the file, a table keyed by joint name. step_budget_ms: time one learner `step` may take
    before it is counted as late. rate_limit_nm_per_s: the most any joint's sent τ̂ may change per
    second (a learner's step at a task point must not reach the robot as a step); None ("off") sends
    the learner's output unchanged. Ticks where it acted carry the flag ``rate_limited``.
    """

    host: Host = "127.0.0.1"
    port: UdpPort = 9764
    torque_limits_nm: Annotated[
        tuple[Annotated[float, number("a torque limit in N·m", gt=0.0)], ...], Meta(extra={"keys": JOINT_NAMES})
    ] = DEFAULT_TORQUE_LIMITS_NM
    step_budget_ms: Annotated[float, number("a time in ms", gt=0.0, le=1000.0)] = 5.0
    rate_limit_nm_per_s: Annotated[
        Annotated[float, number("a torque rate in N·m/s", gt=0.0, le=1e6)] | None, Meta(extra={"none": "off"})
    ] = DEFAULT_RATE_LIMIT_NM_PER_S


@dataclass(frozen=True)
class LslOutputConfig:
    """Lab Streaming Layer outlets (needs the extra ``lsl``): /interaction, each predictor's τ̂, the events.

    enabled: publish them (``rhhi daq run --lsl`` turns it on too). source_id: the prefix of the
    streams' source IDs, which LabRecorder uses to find a stream again after a restart.
    """

    enabled: bool = False
    source_id: Name = "rhhi"


@dataclass(frozen=True)
class OutputsConfig:
    """Streams for the lab's other tools."""

    lsl: LslOutputConfig = field(default_factory=LslOutputConfig)


@dataclass(frozen=True)
class LabConfig:
    """One lab set-up. `source` names the file it was read from (not part of equality, not a key)."""

    name: Annotated[str, text()] = "simulated lab"
    can: CanConfig = field(default_factory=CanConfig)
    sensors: Annotated[tuple[SensorConfig, ...], Meta(min_length=len(SENSOR_NAMES), max_length=len(SENSOR_NAMES))] = (
        DEFAULT_SENSORS
    )
    xsens: XsensConfig = field(default_factory=XsensConfig)
    subject: SubjectConfig = field(default_factory=SubjectConfig)
    processing: ProcessingSettings = field(default_factory=ProcessingSettings)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    source: Annotated[str, Meta(extra={"in_file": False})] = field(default="<defaults>", compare=False)

    def __post_init__(self) -> None:
        if self.xsens.trackers is None:
            object.__setattr__(self, "xsens", replace(self.xsens, trackers=default_trackers(self.sensors)))

    def sensor(self, name: str) -> SensorConfig:
        for sensor in self.sensors:
            if sensor.name == name:
                return sensor
        raise KeyError(name)

    def tracker_segment(self, tracker: str) -> str:
        """The body segment the cuff tracker `tracker` is on (that of the sensor it belongs to)."""
        for t in self.xsens.trackers or ():
            if t.name == tracker:
                return self.sensor(t.sensor).segment
        raise KeyError(tracker)

    def sensors_by_frame(self) -> tuple[SensorConfig, ...]:
        """The sensors in body-model sensor-frame order (clavicle, upper_arm, forearm)."""
        by_frame = {s.frame: s for s in self.sensors}
        return tuple(by_frame[frame] for frame in SENSOR_NAMES)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str, lab: bool = True) -> LabConfig:
        """Build from parsed TOML (`tomllib` output); any wrong value raises `ConfigError`.

        lab: the document is a lab's (it must name its devices: `DEVICE_TABLES`); False for the
        embedded simulated lab's.
        """
        return _read_lab(data, Checker(source, ConfigError), lab)


# ---------------------------------------------------------------- reading

# What a lab file must name itself: left out, a default would be the simulated lab's (a virtual bus,
# /dev/ttyUSB0-2, MVN on 127.0.0.1), and the failure would show only later, far from its cause.
DEVICE_TABLES: dict[str, str] = {
    "sensors": "three [[sensors]] tables, one per RFT80 (its name, frame and CAN IDs)",
    "xsens.trackers": "one [[xsens.trackers]] table per sensor (its serial port)",
    "xsens.mvn": "an [xsens.mvn] table (the UDP host and port MVN streams to)",
}
CONFIG_INIT_HINT = "`rhhi config init --out lab.toml` writes a commented one to start from"


def load_config(path: str | Path | None = None, require_devices: bool = False) -> LabConfig:
    """Read a lab configuration file; None reads the embedded default (the simulated lab).

    require_devices: the file must name its devices (`DEVICE_TABLES`), as every command that opens
    them asks (`load_lab_config`, `rhhi config check`); a command that only reads the control
    socket's path, or a simulator that replaces the devices, need not. A file's [can] table may be
    left out, and then the bus is python-can's own configuration.
    """
    if path is None:
        raw = resources.files("daq").joinpath(DEFAULT_CONFIG_NAME).read_bytes()
        checker = Checker(EMBEDDED_SOURCE, ConfigError)
        data = parse_toml(raw, checker)
        return _read_lab(data, checker, lab=False)
    data, checker = read_toml(path, ConfigError)
    return _read_lab(data, checker, lab=require_devices)


def _read_lab(data: object, checker: Checker, lab: bool) -> LabConfig:
    options: tuple[tuple[str, CanOption], ...] = ()
    if isinstance(data, Mapping):
        if lab:
            _require_devices(data, checker)
        if isinstance(data.get("can"), Mapping):
            table = data["can"]
            options = _can_options(table, checker)
            data = {**data, "can": {k: v for k, v in table.items() if k in CAN_FIELDS}}
            if "interface" not in table:
                checker.fail(
                    "can.interface",
                    "a python-can interface name (a [can] table names its bus; leave the table out to use "
                    "python-can's own configuration: CAN_INTERFACE, ~/.canrc, can.ini)",
                )
    cfg = replace(decode(data, LabConfig, checker), source=checker.source)
    if options:
        cfg = replace(cfg, can=replace(cfg.can, options=options))
    _check(cfg, checker)
    return cfg


def _require_devices(data: Mapping[str, Any], checker: Checker) -> None:
    for key, what in DEVICE_TABLES.items():
        table: Any = data
        for part in key.split("."):
            table = table.get(part) if isinstance(table, Mapping) else None
        if table is None:
            checker.fail(key, f"{what}: a lab configuration names its devices ({CONFIG_INIT_HINT})")


def _can_options(table: Mapping[str, Any], checker: Checker) -> tuple[tuple[str, CanOption], ...]:
    """The [can] keys that are python-can Bus keywords (everything but `CAN_FIELDS`), checked for type."""
    out: list[tuple[str, CanOption]] = []
    for key, value in table.items():
        if key in CAN_FIELDS:
            continue
        if key in CAN_RESERVED or not key.isidentifier():
            checker.fail(join_key("can", key), "a python-can Bus keyword (interface, channel, bitrate or its own)")
        if not isinstance(value, str | int | float | bool):
            checker.fail(join_key("can", key), "a string, number or boolean (passed to python-can's Bus)", value)
        out.append((key, value))
    return tuple(out)


class HexShown(int):
    """A CAN ID quoted in hex in an error message."""

    def __repr__(self) -> str:
        return f"0x{int(self):02X}"


def _check(cfg: LabConfig, checker: Checker) -> None:
    """The checks across fields and those msgspec cannot state, in the order of the file."""
    interfaces = can_interfaces()
    if cfg.can.interface is not None and cfg.can.interface not in interfaces:
        checker.fail("can.interface", "one of " + ", ".join(repr(n) for n in sorted(interfaces)), cfg.can.interface)
    _check_sensors(cfg.sensors, checker)
    _check_trackers(cfg.xsens.trackers or (), cfg.sensors, checker)
    p = cfg.processing
    for key in CUTOFF_FIELDS:
        if not getattr(p, key) < p.rate_hz / 2.0:
            expected = number_expected(CUTOFF_WHAT, gt=0.0, lt=p.rate_hz / 2.0)
            checker.fail(f"processing.{key}", expected, getattr(p, key))
    socket_path = str(cfg.control.socket_path)
    if len(socket_path.encode("utf-8", "surrogatepass")) > _MAX_SOCKET_PATH_BYTES:
        checker.fail(
            "control.socket_path", f"a Unix socket path of at most {_MAX_SOCKET_PATH_BYTES} bytes", socket_path
        )


def _check_sensors(sensors: tuple[SensorConfig, ...], checker: Checker) -> None:
    seen_names: dict[str, str] = {}
    seen_frames: dict[str, str] = {}
    seen_ids: dict[int, str] = {}
    for i, s in enumerate(sensors):
        at = f"sensors[{i}]"
        if s.name in seen_names:
            checker.fail(f"{at}.name", f"a name not already used by {seen_names[s.name]}", s.name)
        seen_names[s.name] = at
        if s.frame in seen_frames:
            checker.fail(f"{at}.frame", f"a frame not already used by {seen_frames[s.frame]}", s.frame)
        seen_frames[s.frame] = at
        for key, can_id in zip(("command_id", "tx1_id", "tx2_id"), s.can_ids, strict=True):
            if can_id in seen_ids:
                checker.fail(f"{at}.{key}", f"a CAN ID not already used by {seen_ids[can_id]}", HexShown(can_id))
            seen_ids[can_id] = f"{at}.{key}"


def _check_trackers(trackers: tuple[TrackerConfig, ...], sensors: tuple[SensorConfig, ...], checker: Checker) -> None:
    if len(trackers) != len(sensors):
        checker.fail("xsens.trackers", f"one [[xsens.trackers]] table per sensor ({len(sensors)})", len(trackers))
    sensor_names = [s.name for s in sensors]
    used: dict[str, dict[str, str]] = {"name": {}, "sensor": {}, "port": {}}
    for i, tracker in enumerate(trackers):
        at = f"xsens.trackers[{i}]"
        if tracker.sensor not in sensor_names:
            checker.fail(f"{at}.sensor", "one of " + ", ".join(repr(n) for n in sensor_names), tracker.sensor)
        for key, seen in used.items():
            value = getattr(tracker, key)
            if value in seen:
                checker.fail(f"{at}.{key}", f"a {key} not already used by {seen[value]}", value)
            seen[value] = at


# ---------------------------------------------------------------- writing


def config_to_mapping(cfg: LabConfig) -> dict[str, Any]:
    """The TOML document of `cfg`, every key written (defaults filled in).

    The [can] table is written only when the configuration has one (python-can's own configuration
    otherwise), its python-can keywords beside interface, channel and bitrate.
    """
    doc = to_document(cfg)
    if cfg.can.from_python_can:
        doc.pop("can", None)
    else:
        doc["can"] = {**doc.get("can", {}), **dict(cfg.can.options)}
    return doc


def config_to_toml(cfg: LabConfig) -> str:
    """`cfg` as a TOML document that `load_config` reads back to an equal `LabConfig`."""
    return dumps(
        config_to_mapping(cfg),
        header=(f"rhhi lab configuration (from {_one_line(cfg.source)}; defaults filled in)",),
    )


def _one_line(text: str) -> str:
    return "".join(ch if ch.isprintable() else "?" for ch in text)


def default_config_text() -> str:
    """The embedded default configuration file, comments included."""
    return resources.files("daq").joinpath(DEFAULT_CONFIG_NAME).read_text(encoding="utf-8")


LAB_TEMPLATE_NAME = "lab_template.toml"


def lab_template_text() -> str:
    """The commented starting configuration `rhhi config init` writes (a lab's, not the simulator's)."""
    return resources.files("daq").joinpath(LAB_TEMPLATE_NAME).read_text(encoding="utf-8")


def load_lab_config(path: str | Path | None, simulate: bool, command: str) -> LabConfig:
    """The configuration a command that opens devices runs with: a lab file, or the embedded lab with --simulate.

    No silent fallback: without --config the embedded default is the simulated lab, and its
    devices (a virtual bus, /dev/ttyUSB0-2, MVN on 127.0.0.1) are only the simulator's.
    """
    if path is None and not simulate:
        raise ConfigError(
            command,
            "--config",
            f"a lab configuration FILE naming the lab's devices ({CONFIG_INIT_HINT}), "
            "or --simulate for the embedded simulated lab",
        )
    return load_config(path, require_devices=not simulate)
