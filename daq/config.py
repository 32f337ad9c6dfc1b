"""The lab configuration: one TOML file describing a lab set-up, read into typed frozen dataclasses.

Every key, its unit and its default is documented in docs/lab-config.md and
in the commented embedded default, daq/default_lab.toml (the simulated lab).
A key left out takes its default; an unknown key, a wrong type or an
out-of-range value raises `daq.errors.ConfigError` naming the file, the
dotted key (``sensors[1].tx1_id``) and what was expected.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from daq.body import JOINT_NAMES, SEGMENT_NAMES
from daq.errors import ConfigError
from daq.samples import SENSOR_NAMES
from daq.tomlcheck import Checker, HexInt, Table, dumps, parse_toml, read_toml

DEFAULT_CONFIG_NAME = "default_lab.toml"
EMBEDDED_SOURCE = "<embedded default_lab.toml>"

# python-can interface names this configuration accepts (can.interfaces.VALID_INTERFACES
# at python-can 4.6, kept here so reading a config never imports python-can).
CAN_INTERFACES: tuple[str, ...] = (
    "virtual",
    "socketcan",
    "udp_multicast",
    "pcan",
    "kvaser",
    "ixxat",
    "vector",
    "slcan",
    "serial",
    "gs_usb",
    "nican",
    "iscan",
    "neovi",
    "canalystii",
    "systec",
    "seeedstudio",
    "cantact",
    "nixnet",
    "neousys",
    "etas",
    "socketcand",
    "robotell",
    "usb2can",
)

# RFT80 tables (protocols/rft80-can.md): output rate parameter 1-8 and filter parameter 1-14.
RFT80_OUTPUT_RATES_HZ: tuple[int, ...] = (10, 20, 50, 100, 200, 333, 500, 1000)
RFT80_FILTER_CUTOFFS_HZ: tuple[int, ...] = (500, 300, 200, 150, 100, 50, 40, 30, 20, 10, 5, 3, 2, 1)

# Xsens MTi output rates: the divisors of its 400 Hz internal rate (MTData2 rate field).
XBUS_OUTPUT_RATES_HZ: tuple[int, ...] = (1, 2, 4, 5, 8, 10, 16, 20, 25, 40, 50, 80, 100, 200, 400)
XBUS_BAUD_RATES: tuple[int, ...] = (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 2000000, 4000000,
)

# Body segments a cuff can sit on (the pelvis is fixed: a cuff there would carry nothing), and
# the segment each sensor frame sits on unless the file says otherwise (as daq.body.default_mounts).
CUFF_SEGMENTS: tuple[str, ...] = SEGMENT_NAMES[1:]
DEFAULT_SEGMENT_OF_FRAME: dict[str, str] = {
    "clavicle": "shoulder",
    "upper_arm": "upper_arm",
    "forearm": "forearm",
}

QDOT_METHODS: tuple[str, ...] = ("butterworth", "kalman")
_NAME_PATTERN = r"[A-Za-z0-9_-]+"
_NAME_WHAT = "a name of letters, digits, '_' or '-'"
_MAX_SOCKET_PATH_BYTES = 107  # sun_path is 108 bytes including the terminating NUL

DEFAULT_OUTPUT_RATE_HZ = 500  # 3 sensors x 2 frames x 500 Hz: about 40 % of the 1 Mbit/s bus
DEFAULT_FILTER_HZ: int | None = 100  # the sensor's own first-order anti-alias low-pass
DEFAULT_FORCE_DIVIDER = 50.0  # RFT80-6A01 counts per N
DEFAULT_TORQUE_DIVIDER = 1000.0  # RFT80-6A01 counts per N·m (not the 2000 of older vendor code)
DEFAULT_TRACKER_BAUD = 921600
DEFAULT_TRACKER_RATE_HZ = 100


@dataclass(frozen=True)
class CanConfig:
    """The CAN bus all three sensors share: python-can interface name, channel and bitrate (bit/s)."""

    interface: str = "virtual"
    channel: str = "rhhi"
    bitrate: int = 1_000_000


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

    name: str
    frame: str
    command_id: int
    tx1_id: int
    tx2_id: int
    output_rate_hz: int = DEFAULT_OUTPUT_RATE_HZ
    filter_hz: int | None = DEFAULT_FILTER_HZ
    force_divider: float = DEFAULT_FORCE_DIVIDER
    torque_divider: float = DEFAULT_TORQUE_DIVIDER
    segment: str = ""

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

    name: str
    sensor: str
    port: str
    baud: int = DEFAULT_TRACKER_BAUD
    rate_hz: int = DEFAULT_TRACKER_RATE_HZ


@dataclass(frozen=True)
class MvnConfig:
    """MVN network streaming input: the UDP address MVN sends to, and the character (avatar) ID."""

    host: str = "127.0.0.1"
    port: int = 9763
    character_id: int = 0


@dataclass(frozen=True)
class XsensConfig:
    trackers: tuple[TrackerConfig, ...]
    mvn: MvnConfig = field(default_factory=MvnConfig)

    def tracker_for(self, sensor: str) -> TrackerConfig:
        for tracker in self.trackers:
            if tracker.sensor == sensor:
                return tracker
        raise KeyError(sensor)


def default_trackers(sensors: tuple[SensorConfig, ...]) -> tuple[TrackerConfig, ...]:
    """One tracker per sensor, named after it, on /dev/ttyUSB0, 1, 2 in sensor order."""
    return tuple(
        TrackerConfig(name=s.name, sensor=s.name, port=f"/dev/ttyUSB{i}")
        for i, s in enumerate(sensors)
    )


@dataclass(frozen=True)
class SubjectConfig:
    """The patient (wearer) the body model is scaled to: height (m) and mass (kg)."""

    height_m: float = 1.70
    mass_kg: float = 65.0


@dataclass(frozen=True)
class ProcessingConfig:
    """On-line processing: grid rate, Butterworth cut-offs (Hz) and order, q̇ method, sync wait."""

    rate_hz: float = 100.0
    wrench_cutoff_hz: float = 10.0
    q_cutoff_hz: float = 10.0
    qdot_cutoff_hz: float = 1.5
    filter_order: int = 4
    qdot_method: str = "butterworth"
    sync_max_wait_ms: float = 50.0


@dataclass(frozen=True)
class RecordingConfig:
    """Where session MCAP files go (relative paths: from the command's working directory)."""

    directory: Path = Path("recordings")


@dataclass(frozen=True)
class ControlConfig:
    """The daemon's Unix-domain control socket."""

    socket_path: Path = Path("/tmp/rhhi-daq.sock")


@dataclass(frozen=True)
class CalibrationConfig:
    """The calibration file (daq/calibration_file.py) the daemon applies and the CLI writes."""

    file: Path = Path("calibration.toml")


DEFAULT_TORQUE_LIMITS_NM: tuple[float, ...] = (
    60.0, 60.0, 60.0, 30.0, 30.0, 40.0, 40.0, 40.0, 25.0, 10.0,
)


@dataclass(frozen=True)
class PredictionConfig:
    """On-line prediction output: UDP destination of τ̂, per-joint |τ̂| limits (N·m), step budget.

    torque_limits_nm: (10,) in JOINT_NAMES order; τ̂ is clipped to ±limit before it is sent.
    step_budget_ms: time one learner `step` may take before it is counted as late.
    """

    host: str = "127.0.0.1"
    port: int = 9764
    torque_limits_nm: tuple[float, ...] = DEFAULT_TORQUE_LIMITS_NM
    step_budget_ms: float = 5.0


@dataclass(frozen=True)
class LabConfig:
    """One lab set-up. `source` names the file it was read from (not part of equality)."""

    name: str = "simulated lab"
    can: CanConfig = field(default_factory=CanConfig)
    sensors: tuple[SensorConfig, ...] = DEFAULT_SENSORS
    xsens: XsensConfig = field(default_factory=lambda: XsensConfig(default_trackers(DEFAULT_SENSORS)))
    subject: SubjectConfig = field(default_factory=SubjectConfig)
    processing: ProcessingConfig = field(default_factory=ProcessingConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
    source: str = field(default="<defaults>", compare=False)

    def sensor(self, name: str) -> SensorConfig:
        for sensor in self.sensors:
            if sensor.name == name:
                return sensor
        raise KeyError(name)

    def tracker_segment(self, tracker: str) -> str:
        """The body segment the cuff tracker `tracker` is on (that of the sensor it belongs to)."""
        for t in self.xsens.trackers:
            if t.name == tracker:
                return self.sensor(t.sensor).segment
        raise KeyError(tracker)

    def sensors_by_frame(self) -> tuple[SensorConfig, ...]:
        """The sensors in body-model sensor-frame order (clavicle, upper_arm, forearm)."""
        by_frame = {s.frame: s for s in self.sensors}
        return tuple(by_frame[frame] for frame in SENSOR_NAMES)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str) -> LabConfig:
        """Build from parsed TOML (`tomllib` output); any wrong value raises `ConfigError`."""
        return _read_lab(Table.root(data, Checker(source, ConfigError)))


# ---------------------------------------------------------------- reading


def load_config(path: str | Path | None = None) -> LabConfig:
    """Read a lab configuration file; None reads the embedded default (the simulated lab)."""
    if path is None:
        raw = resources.files("daq").joinpath(DEFAULT_CONFIG_NAME).read_bytes()
        checker = Checker(EMBEDDED_SOURCE, ConfigError)
        data = parse_toml(raw, checker)
    else:
        data, checker = read_toml(path, ConfigError)
    return _read_lab(Table.root(data, checker))


def _read_lab(root: Table) -> LabConfig:
    d = LabConfig()
    name = root.string("name", d.name)
    can = _read_can(root.table("can"))
    sensors = _read_sensors(root)
    xsens = _read_xsens(root.table("xsens"), sensors)
    subject = _read_subject(root.table("subject"))
    processing = _read_processing(root.table("processing"))
    recording = _read_recording(root.table("recording"))
    control = _read_control(root.table("control"))
    calibration = _read_calibration(root.table("calibration"))
    prediction = _read_prediction(root.table("prediction"))
    root.finish()
    return LabConfig(
        name=name,
        can=can,
        sensors=sensors,
        xsens=xsens,
        subject=subject,
        processing=processing,
        recording=recording,
        control=control,
        calibration=calibration,
        prediction=prediction,
        source=root.checker.source,
    )


def _read_can(t: Table) -> CanConfig:
    d = CanConfig()
    cfg = CanConfig(
        interface=t.string("interface", d.interface, choices=CAN_INTERFACES),
        channel=t.string("channel", d.channel, what="a non-empty channel name"),
        bitrate=t.integer("bitrate", d.bitrate, min=10_000, max=1_000_000, what="a bitrate (bit/s)"),
    )
    t.finish()
    return cfg


def _read_sensors(root: Table) -> tuple[SensorConfig, ...]:
    tables = root.tables("sensors")
    if tables is None:
        return DEFAULT_SENSORS
    if len(tables) != len(SENSOR_NAMES):
        root.fail("sensors", f"exactly {len(SENSOR_NAMES)} [[sensors]] tables", len(tables))
    sensors = []
    seen_names: dict[str, str] = {}
    seen_frames: dict[str, str] = {}
    seen_ids: dict[int, str] = {}
    for t in tables:
        s = _read_sensor(t)
        if s.name in seen_names:
            t.fail("name", f"a name not already used by {seen_names[s.name]}", s.name)
        seen_names[s.name] = t.path
        if s.frame in seen_frames:
            t.fail("frame", f"a frame not already used by {seen_frames[s.frame]}", s.frame)
        seen_frames[s.frame] = t.path
        for key, can_id in zip(("command_id", "tx1_id", "tx2_id"), s.can_ids, strict=True):
            if can_id in seen_ids:
                t.fail(key, f"a CAN ID not already used by {seen_ids[can_id]}", HexShown(can_id))
            seen_ids[can_id] = t.key(key)
        sensors.append(s)
    return tuple(sensors)


class HexShown(int):
    """A CAN ID quoted in hex in an error message."""

    def __repr__(self) -> str:
        return f"0x{int(self):02X}"


def _read_sensor(t: Table) -> SensorConfig:
    name = t.string("name", pattern=_NAME_PATTERN, what=_NAME_WHAT)
    frame = t.string("frame", choices=SENSOR_NAMES)
    segment = t.string("segment", DEFAULT_SEGMENT_OF_FRAME[frame], choices=CUFF_SEGMENTS)
    ids = [t.integer(k, min=1, max=255, what="a CAN ID") for k in ("command_id", "tx1_id", "tx2_id")]
    rate = t.integer(
        "output_rate_hz", DEFAULT_OUTPUT_RATE_HZ, choices=RFT80_OUTPUT_RATES_HZ, what="an RFT80 output rate (Hz)"
    )
    filter_hz = _read_filter(t)
    force_divider = t.number(
        "force_divider", DEFAULT_FORCE_DIVIDER, min=0.0, min_exclusive=True, what="counts per N"
    )
    torque_divider = t.number(
        "torque_divider", DEFAULT_TORQUE_DIVIDER, min=0.0, min_exclusive=True, what="counts per N·m"
    )
    t.finish()
    return SensorConfig(
        name=name,
        frame=frame,
        segment=segment,
        command_id=ids[0],
        tx1_id=ids[1],
        tx2_id=ids[2],
        output_rate_hz=rate,
        filter_hz=filter_hz,
        force_divider=force_divider,
        torque_divider=torque_divider,
    )


def _read_filter(t: Table) -> int | None:
    value = t.take("filter_hz", DEFAULT_FILTER_HZ)
    if value == "off" or value is None:
        return None
    expected = '"off" or an RFT80 filter cut-off (Hz), one of ' + ", ".join(
        str(c) for c in RFT80_FILTER_CUTOFFS_HZ
    )
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value not in RFT80_FILTER_CUTOFFS_HZ:
        t.fail("filter_hz", expected, value)
    return value


def _read_xsens(t: Table, sensors: tuple[SensorConfig, ...]) -> XsensConfig:
    trackers_tables = t.tables("trackers")
    if trackers_tables is None:
        trackers = default_trackers(sensors)
    else:
        trackers = _read_trackers(t, trackers_tables, sensors)
    mvn_t = t.table("mvn")
    d = MvnConfig()
    mvn = MvnConfig(
        host=mvn_t.string("host", d.host, what="a host name or IP address"),
        port=mvn_t.integer("port", d.port, min=1, max=65535, what="a UDP port"),
        character_id=mvn_t.integer("character_id", d.character_id, min=0, max=255),
    )
    mvn_t.finish()
    t.finish()
    return XsensConfig(trackers=trackers, mvn=mvn)


def _read_trackers(
    parent: Table, tables: list[Table], sensors: tuple[SensorConfig, ...]
) -> tuple[TrackerConfig, ...]:
    sensor_names = tuple(s.name for s in sensors)
    if len(tables) != len(sensors):
        parent.fail("trackers", f"one [[xsens.trackers]] table per sensor ({len(sensors)})", len(tables))
    out = []
    used: dict[str, dict[str, str]] = {"name": {}, "sensor": {}, "port": {}}
    for t in tables:
        tracker = TrackerConfig(
            name=t.string("name", pattern=_NAME_PATTERN, what=_NAME_WHAT),
            sensor=t.string("sensor", choices=sensor_names),
            port=t.string("port", what="a serial port path"),
            baud=t.integer("baud", DEFAULT_TRACKER_BAUD, choices=XBUS_BAUD_RATES, what="a baud rate"),
            rate_hz=t.integer(
                "rate_hz", DEFAULT_TRACKER_RATE_HZ, choices=XBUS_OUTPUT_RATES_HZ, what="an Xsens output rate (Hz)"
            ),
        )
        t.finish()
        for key in used:
            value = getattr(tracker, key)
            if value in used[key]:
                t.fail(key, f"a {key} not already used by {used[key][value]}", value)
            used[key][value] = t.path
        out.append(tracker)
    return tuple(out)


def _read_subject(t: Table) -> SubjectConfig:
    d = SubjectConfig()
    cfg = SubjectConfig(
        height_m=t.number("height_m", d.height_m, min=0.5, max=2.5, what="a height in metres"),
        mass_kg=t.number("mass_kg", d.mass_kg, min=10.0, max=300.0, what="a mass in kg"),
    )
    t.finish()
    return cfg


def _read_processing(t: Table) -> ProcessingConfig:
    d = ProcessingConfig()
    rate = t.number("rate_hz", d.rate_hz, min=1.0, max=1000.0, what="a rate in Hz")
    nyquist = rate / 2.0
    cutoffs = {}
    for key in ("wrench_cutoff_hz", "q_cutoff_hz", "qdot_cutoff_hz"):
        cutoffs[key] = t.number(
            key,
            getattr(d, key),
            min=0.0,
            max=nyquist,
            min_exclusive=True,
            max_exclusive=True,
            what="a cut-off in Hz (below half of processing.rate_hz)",
        )
    cfg = ProcessingConfig(
        rate_hz=rate,
        filter_order=t.integer("filter_order", d.filter_order, min=1, max=10),
        qdot_method=t.string("qdot_method", d.qdot_method, choices=QDOT_METHODS),
        sync_max_wait_ms=t.number(
            "sync_max_wait_ms", d.sync_max_wait_ms, min=0.0, max=10_000.0, min_exclusive=True,
            what="a wait in ms",
        ),
        **cutoffs,
    )
    t.finish()
    return cfg


def _read_path(t: Table, key: str, default: Path, what: str) -> Path:
    value = t.string(key, str(default), what=what)
    if "\0" in value:
        t.fail(key, f"{what} without NUL characters", value)
    return Path(value)


def _read_recording(t: Table) -> RecordingConfig:
    cfg = RecordingConfig(
        directory=_read_path(t, "directory", RecordingConfig().directory, "a directory path")
    )
    t.finish()
    return cfg


def _read_control(t: Table) -> ControlConfig:
    value = t.string(
        "socket_path",
        str(ControlConfig().socket_path),
        what="a Unix socket path",
        max_len=_MAX_SOCKET_PATH_BYTES,
    )
    if "\0" in value:
        t.fail("socket_path", "a Unix socket path without NUL characters", value)
    t.finish()
    return ControlConfig(socket_path=Path(value))


def _read_calibration(t: Table) -> CalibrationConfig:
    cfg = CalibrationConfig(file=_read_path(t, "file", CalibrationConfig().file, "a file path"))
    t.finish()
    return cfg


def _read_prediction(t: Table) -> PredictionConfig:
    d = PredictionConfig()
    host = t.string("host", d.host, what="a host name or IP address")
    port = t.integer("port", d.port, min=1, max=65535, what="a UDP port")
    limits_t = t.table("torque_limits_nm")
    limits = tuple(
        limits_t.number(joint, default, min=0.0, min_exclusive=True, what="a torque limit in N·m")
        for joint, default in zip(JOINT_NAMES, d.torque_limits_nm, strict=True)
    )
    limits_t.finish()
    budget = t.number(
        "step_budget_ms", d.step_budget_ms, min=0.0, max=1000.0, min_exclusive=True,
        what="a time in ms",
    )
    t.finish()
    return PredictionConfig(host=host, port=port, torque_limits_nm=limits, step_budget_ms=budget)


# ---------------------------------------------------------------- writing


def config_to_mapping(cfg: LabConfig) -> dict[str, Any]:
    """The TOML document of `cfg`, every key written (defaults filled in)."""
    return {
        "name": cfg.name,
        "can": {"interface": cfg.can.interface, "channel": cfg.can.channel, "bitrate": cfg.can.bitrate},
        "sensors": [
            {
                "name": s.name,
                "frame": s.frame,
                "segment": s.segment,
                "command_id": HexInt(s.command_id),
                "tx1_id": HexInt(s.tx1_id),
                "tx2_id": HexInt(s.tx2_id),
                "output_rate_hz": s.output_rate_hz,
                "filter_hz": "off" if s.filter_hz is None else s.filter_hz,
                "force_divider": s.force_divider,
                "torque_divider": s.torque_divider,
            }
            for s in cfg.sensors
        ],
        "xsens": {
            "trackers": [
                {"name": k.name, "sensor": k.sensor, "port": k.port, "baud": k.baud, "rate_hz": k.rate_hz}
                for k in cfg.xsens.trackers
            ],
            "mvn": {
                "host": cfg.xsens.mvn.host,
                "port": cfg.xsens.mvn.port,
                "character_id": cfg.xsens.mvn.character_id,
            },
        },
        "subject": {"height_m": cfg.subject.height_m, "mass_kg": cfg.subject.mass_kg},
        "processing": {
            "rate_hz": cfg.processing.rate_hz,
            "wrench_cutoff_hz": cfg.processing.wrench_cutoff_hz,
            "q_cutoff_hz": cfg.processing.q_cutoff_hz,
            "qdot_cutoff_hz": cfg.processing.qdot_cutoff_hz,
            "filter_order": cfg.processing.filter_order,
            "qdot_method": cfg.processing.qdot_method,
            "sync_max_wait_ms": cfg.processing.sync_max_wait_ms,
        },
        "recording": {"directory": str(cfg.recording.directory)},
        "control": {"socket_path": str(cfg.control.socket_path)},
        "calibration": {"file": str(cfg.calibration.file)},
        "prediction": {
            "host": cfg.prediction.host,
            "port": cfg.prediction.port,
            "step_budget_ms": cfg.prediction.step_budget_ms,
            "torque_limits_nm": dict(zip(JOINT_NAMES, cfg.prediction.torque_limits_nm, strict=True)),
        },
    }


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
