"""The lab configuration: every key parsed, defaults, round trip, and one-line errors for bad input."""

from __future__ import annotations

import copy
import dataclasses
import os
import re
import subprocess
import sys
import tomllib
from dataclasses import replace
from datetime import UTC
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daq import config as cfgmod
from daq.config import (
    DEFAULT_SENSORS,
    JOINT_NAMES,
    RFT80_FILTER_CUTOFFS_HZ,
    RFT80_OUTPUT_RATES_HZ,
    XBUS_BAUD_RATES,
    XBUS_OUTPUT_RATES_HZ,
    CalibrationConfig,
    CanConfig,
    ControlConfig,
    LabConfig,
    MvnConfig,
    PredictionConfig,
    ProcessingConfig,
    RecordingConfig,
    SensorConfig,
    SubjectConfig,
    TrackerConfig,
    XsensConfig,
    config_to_mapping,
    config_to_toml,
    load_config,
)
from daq.errors import ConfigError
from daq.samples import SENSOR_NAMES
from rhhi.cli import main as rhhi_main

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "lab-config.md"
DEFAULT_TOML = REPO / "daq" / "default_lab.toml"

# A file that sets every key to a value different from its default.
EVERY_KEY = """
name = "lab B"
[can]
interface = "socketcan"
channel = "can1"
bitrate = 500000
[[sensors]]
name = "s_fore"
frame = "forearm"
segment = "hand"
command_id = 0x10
tx1_id = 0x11
tx2_id = 0x12
output_rate_hz = 1000
filter_hz = "off"
force_divider = 25.0
torque_divider = 2000.0
[[sensors]]
name = "s_up"
frame = "upper_arm"
segment = "upper_arm"
command_id = 0x20
tx1_id = 0x21
tx2_id = 0x22
output_rate_hz = 333
filter_hz = 20
force_divider = 50
torque_divider = 1000
[[sensors]]
name = "s_clav"
frame = "clavicle"
command_id = 0x30
tx1_id = 0x31
tx2_id = 0x32
[[xsens.trackers]]
name = "t1"
sensor = "s_clav"
port = "/dev/ttyACM0"
baud = 115200
rate_hz = 400
[[xsens.trackers]]
name = "t2"
sensor = "s_up"
port = "/dev/ttyACM1"
[[xsens.trackers]]
name = "t3"
sensor = "s_fore"
port = "/dev/ttyACM2"
rate_hz = 50
[xsens.mvn]
host = "0.0.0.0"
port = 9000
character_id = 2
[subject]
height_m = 1.82
mass_kg = 80
[processing]
rate_hz = 200
wrench_cutoff_hz = 12.5
q_cutoff_hz = 8
qdot_cutoff_hz = 2.0
filter_order = 2
qdot_method = "kalman"
sync_max_wait_ms = 20
[recording]
directory = "/data/sessions"
[control]
socket_path = "/run/rhhi/daq.sock"
[calibration]
file = "/data/cal.toml"
[prediction]
host = "192.168.1.20"
port = 5005
step_budget_ms = 2.5
[prediction.torque_limits_nm]
elbow_flexion = 15.0
"""


def test_every_key_is_parsed():
    cfg = LabConfig.from_mapping(tomllib.loads(EVERY_KEY), "every.toml")
    assert cfg.name == "lab B"
    assert cfg.can == CanConfig("socketcan", "can1", 500000)
    assert cfg.sensors[0] == SensorConfig("s_fore", "forearm", 0x10, 0x11, 0x12, 1000, None, 25.0, 2000.0, "hand")
    assert cfg.sensors[1] == SensorConfig("s_up", "upper_arm", 0x20, 0x21, 0x22, 333, 20, 50.0, 1000.0)
    # Keys left out take the documented defaults.
    assert cfg.sensors[2] == SensorConfig("s_clav", "clavicle", 0x30, 0x31, 0x32, 500, 100, 50.0, 1000.0)
    assert cfg.sensors[2].segment == "shoulder"  # the clavicle frame's default segment
    assert [s.name for s in cfg.sensors_by_frame()] == ["s_clav", "s_up", "s_fore"]
    assert cfg.xsens.trackers == (
        TrackerConfig("t1", "s_clav", "/dev/ttyACM0", 115200, 400),
        TrackerConfig("t2", "s_up", "/dev/ttyACM1", 921600, 100),
        TrackerConfig("t3", "s_fore", "/dev/ttyACM2", 921600, 50),
    )
    assert cfg.xsens.tracker_for("s_up").name == "t2"
    assert cfg.xsens.mvn == MvnConfig("0.0.0.0", 9000, 2)
    assert cfg.subject == SubjectConfig(1.82, 80.0)
    assert cfg.processing == ProcessingConfig(200.0, 12.5, 8.0, 2.0, 2, "kalman", 20.0)
    assert cfg.recording == RecordingConfig(Path("/data/sessions"))
    assert cfg.control == ControlConfig(Path("/run/rhhi/daq.sock"))
    assert cfg.calibration == CalibrationConfig(Path("/data/cal.toml"))
    limits = list(PredictionConfig().torque_limits_nm)
    limits[JOINT_NAMES.index("elbow_flexion")] = 15.0
    assert cfg.prediction == PredictionConfig("192.168.1.20", 5005, tuple(limits), 2.5)
    assert cfg.source == "every.toml"
    assert isinstance(cfg.processing.filter_order, int) and isinstance(cfg.subject.mass_kg, float)


def test_embedded_default_is_the_simulated_lab():
    cfg = load_config()
    # LabConfig()'s bus is python-can's own configuration; the embedded file names the simulator's virtual bus
    assert cfg == dataclasses.replace(LabConfig(), can=CanConfig("virtual", "rhhi", 1_000_000))
    assert cfg == LabConfig.from_mapping(
        {"can": {"interface": "virtual", "channel": "rhhi", "bitrate": 1_000_000}}, "e.toml", lab=False
    )
    assert cfg.source == cfgmod.EMBEDDED_SOURCE
    assert cfg.can.interface == "virtual" and cfg.can.bitrate == 1_000_000
    assert [s.can_ids for s in cfg.sensors] == [(0xF0, 0xF1, 0xF2), (0xF8, 0xF9, 0xFA), (0xE6, 0xE7, 0xE8)]
    assert [s.frame for s in cfg.sensors] == list(SENSOR_NAMES)
    assert [s.segment for s in cfg.sensors] == ["shoulder", "upper_arm", "forearm"]
    assert all(s.force_divider == 50.0 and s.torque_divider == 1000.0 for s in cfg.sensors)
    assert (cfg.xsens.mvn.host, cfg.xsens.mvn.port) == ("127.0.0.1", 9763)
    assert cfg.processing == ProcessingConfig(100.0, 10.0, 10.0, 1.5, 4, "butterworth", 50.0)
    assert cfg.prediction.host == "127.0.0.1" and len(cfg.prediction.torque_limits_nm) == 10
    # The shipped file on disk is the same one the package reads as data.
    assert load_config(DEFAULT_TOML) == cfg


def _flat_keys(mapping, prefix=""):
    keys = set()
    for name, value in mapping.items():
        path = f"{prefix}.{name}" if prefix else name
        if isinstance(value, dict):
            keys |= _flat_keys(value, path)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for item in value:
                keys |= _flat_keys(item, path)
        else:
            keys.add(path)
    return keys


def test_every_key_is_in_the_commented_default_and_the_docs():
    all_keys = _flat_keys(config_to_mapping(load_config()))
    assert _flat_keys(tomllib.loads(DEFAULT_TOML.read_text())) == all_keys
    doc = DOC.read_text()
    # The reference page holds a complete example that loads, and names every key.
    blocks = re.findall(r"```toml\n(.*?)```", doc, flags=re.S)
    assert blocks, "docs/lab-config.md has no ```toml example"
    example = tomllib.loads(blocks[0])
    assert _flat_keys(example) == all_keys
    LabConfig.from_mapping(example, str(DOC))
    for key in all_keys:
        assert f"`{key}`" in doc, f"{key} is not described in docs/lab-config.md"


def test_interface_names_are_python_cans():
    import can.interfaces

    assert cfgmod.can_interfaces() == can.interfaces.VALID_INTERFACES
    data = _mapping()
    for name in sorted(can.interfaces.VALID_INTERFACES):
        data["can"]["interface"] = name
        assert LabConfig.from_mapping(data, "lab.toml").can.interface == name


def test_a_plugin_interface_is_accepted(tmp_path):
    # A python-can plugin is a distribution with a "can.interface" entry point; no rhhi code names it.
    site = tmp_path / "site"
    dist = site / "rhhi_test_canplugin-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: rhhi-test-canplugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[can.interface]\nrhhi_test_bus = rhhi_test_canplugin:TestBus\n")
    lab = tmp_path / "lab.toml"
    lab.write_text(EVERY_KEY.replace('"socketcan"', '"rhhi_test_bus"'), encoding="utf-8")
    code = f"from daq.config import load_config; print(load_config({str(lab)!r}).can.interface)"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(REPO), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "rhhi_test_bus\n"
    # Without the plugin installed the same file is refused, naming python-can's interfaces.
    with pytest.raises(ConfigError, match=r"can\.interface: expected one of .*'socketcan'.*got 'rhhi_test_bus'"):
        load_config(lab)


def test_the_processing_table_is_the_processing_chains_settings():
    from daq.processing import ProcessingSettings

    assert ProcessingConfig is ProcessingSettings
    processing = LabConfig.from_mapping(tomllib.loads(EVERY_KEY), "every.toml").processing
    assert isinstance(processing, ProcessingSettings) and processing.order == processing.filter_order == 2
    # Reading a configuration does not pull in the processing chain (scipy).
    code = "import sys, daq.config; print(sorted({'scipy', 'daq.processing'} & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert result.stdout == "[]\n", result.stderr


def test_tracker_segment_follows_its_sensor():
    cfg = LabConfig.from_mapping(tomllib.loads(EVERY_KEY), "every.toml")
    assert [cfg.tracker_segment(n) for n in ("t1", "t2", "t3")] == ["shoulder", "upper_arm", "hand"]
    with pytest.raises(KeyError):
        cfg.tracker_segment("t4")


def test_error_carries_the_bad_value():
    err = _error(lambda d: d["sensors"][1].update(tx1_id=300))
    assert (err.source, err.key, err.got) == ("lab.toml", "sensors[1].tx1_id", 300)
    err = _error(lambda d: d["can"].update(interface="x" * 500))
    assert len(repr(err.got)) <= 60 and str(err).endswith("...")


def test_default_segments_are_the_body_models():
    from daq.body import SEGMENT_NAMES, default_mounts

    mounts = default_mounts(1.70)
    assert cfgmod.DEFAULT_SEGMENT_OF_FRAME == {frame: m.segment for frame, m in mounts.items()}
    assert set(cfgmod.CUFF_SEGMENTS) == set(SEGMENT_NAMES) - {"pelvis"}


def test_tables_agree_with_the_driver_when_it_exists():
    rft80_codec = pytest.importorskip("daq.devices.rft80_codec")
    if hasattr(rft80_codec, "OUTPUT_RATES_HZ"):
        assert set(RFT80_OUTPUT_RATES_HZ) <= set(_values(rft80_codec.OUTPUT_RATES_HZ))
    if hasattr(rft80_codec, "FILTER_CUTOFFS_HZ"):
        assert set(RFT80_FILTER_CUTOFFS_HZ) == set(_values(rft80_codec.FILTER_CUTOFFS_HZ)) - {0, None}


def _values(table):
    values = table.values() if isinstance(table, dict) else table
    return {int(v) if v is not None else None for v in values}


# ---------------------------------------------------------------- specific wrong values


def _mapping():
    return tomllib.loads(config_to_toml(load_config()))


def _error(mutate) -> ConfigError:
    data = _mapping()
    mutate(data)
    with pytest.raises(ConfigError) as info:
        LabConfig.from_mapping(data, "lab.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("lab.toml: ")
    return info.value


@pytest.mark.parametrize(
    ("mutate", "key", "fragment"),
    [
        (lambda d: d["sensors"][1].update(tx1_id=0), "sensors[1].tx1_id", "1-255"),
        (lambda d: d["sensors"][2].update(command_id=256), "sensors[2].command_id", "1-255"),
        (lambda d: d["sensors"][1].update(tx1_id="0xF9"), "sensors[1].tx1_id", "CAN ID"),
        (lambda d: d["sensors"][2].update(tx2_id=0xF1), "sensors[2].tx2_id", "sensors[0].tx1_id"),
        (lambda d: d["sensors"][0].update(tx2_id=0xF0), "sensors[0].tx2_id", "not already used"),
        (lambda d: d["sensors"][0].update(output_rate_hz=250), "sensors[0].output_rate_hz", "333"),
        (lambda d: d["sensors"][0].update(filter_hz=7), "sensors[0].filter_hz", '"off"'),
        (lambda d: d["sensors"][0].update(filter_hz="on"), "sensors[0].filter_hz", '"off"'),
        (lambda d: d["sensors"][0].update(force_divider=0), "sensors[0].force_divider", "> 0"),
        (lambda d: d["sensors"][0].update(frame="hand"), "sensors[0].frame", "'forearm'"),
        (lambda d: d["sensors"][1].update(frame="clavicle"), "sensors[1].frame", "sensors[0]"),
        (lambda d: d["sensors"][0].update(segment="clavicle"), "sensors[0].segment", "'shoulder'"),
        (lambda d: d["sensors"][0].update(segment="pelvis"), "sensors[0].segment", "'trunk'"),
        (lambda d: d["sensors"][1].update(name="clavicle"), "sensors[1].name", "sensors[0]"),
        (lambda d: d["sensors"][1].update(name="upper arm"), "sensors[1].name", "letters"),
        (lambda d: d["sensors"][0].pop("tx1_id"), "sensors[0].tx1_id", "required"),
        (lambda d: d["sensors"].pop(), "sensors", "exactly 3"),
        (lambda d: d["sensors"][0].update(tx_id=3), "sensors[0].tx_id", "one of the keys"),
        (lambda d: d["xsens"]["trackers"][0].update(sensor="elbow"), "xsens.trackers[0].sensor", "'clavicle'"),
        (lambda d: d["xsens"]["trackers"][1].update(port="/dev/ttyUSB0"), "xsens.trackers[1].port", "trackers[0]"),
        (lambda d: d["xsens"]["trackers"][0].update(baud=100000), "xsens.trackers[0].baud", "921600"),
        (lambda d: d["xsens"]["trackers"][0].update(rate_hz=60), "xsens.trackers[0].rate_hz", "400"),
        (lambda d: d["xsens"]["mvn"].update(port=70000), "xsens.mvn.port", "1-65535"),
        (lambda d: d["subject"].update(height_m=-1.7), "subject.height_m", ">= 0.5"),
        (lambda d: d["subject"].update(mass_kg=float("nan")), "subject.mass_kg", "mass"),
        (lambda d: d["subject"].update(hieght_m=1.7), "subject.hieght_m", "height_m"),
        (lambda d: d["processing"].update(q_cutoff_hz=50.0), "processing.q_cutoff_hz", "< 50"),
        (lambda d: d["processing"].update(qdot_method="ekf"), "processing.qdot_method", "'kalman'"),
        (lambda d: d["processing"].update(filter_order=True), "processing.filter_order", "1-10"),
        (lambda d: d["control"].update(socket_path="/" + "s" * 120), "control.socket_path", "107 bytes"),
        (lambda d: d["recording"].update(directory=""), "recording.directory", "directory"),
        (
            lambda d: d["prediction"]["torque_limits_nm"].update(elbow=3.0),
            "prediction.torque_limits_nm.elbow",
            "elbow_flexion",
        ),
        (
            lambda d: d["prediction"]["torque_limits_nm"].update(elbow_flexion=-1.0),
            "prediction.torque_limits_nm.elbow_flexion",
            "> 0",
        ),
        (lambda d: d["can"].update(interface="vcan"), "can.interface", "'socketcan'"),
        (lambda d: d.update(can=3), "can", "a table"),
        (lambda d: d.update(sensors={"a": 1}), "sensors", "array of tables"),
    ],
)
def test_wrong_value_names_the_key_and_what_was_expected(mutate, key, fragment):
    err = _error(mutate)
    assert err.key == key
    assert fragment in err.expected or fragment in str(err)


def test_hex_ids_and_integral_floats_are_accepted():
    data = _mapping()
    data["sensors"][0]["output_rate_hz"] = 1000.0
    data["sensors"][0]["filter_hz"] = 50.0
    cfg = LabConfig.from_mapping(data, "x")
    assert cfg.sensors[0].output_rate_hz == 1000 and cfg.sensors[0].filter_hz == 50
    assert isinstance(cfg.sensors[0].output_rate_hz, int)


def _leaf_paths(value, path=()):
    if isinstance(value, dict):
        for name, item in value.items():
            yield from _leaf_paths(item, (*path, name))
    elif isinstance(value, list) and value and isinstance(value[0], dict):
        for i, item in enumerate(value):
            yield from _leaf_paths(item, (*path, i))
    else:
        yield path


def _dotted(path) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _set(data, path, value):
    for part in path[:-1]:
        data = data[part]
    data[path[-1]] = value


LEAVES = list(_leaf_paths(_mapping()))


@pytest.mark.parametrize("path", LEAVES, ids=_dotted)
def test_a_table_where_a_value_belongs_is_an_error_at_that_key(path):
    err = _error(lambda d: _set(d, path, {"x": 1}))
    assert err.key == _dotted(path)


# ---------------------------------------------------------------- hypothesis: never another exception

toml_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-300, max_value=300),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["off", "virtual", "kalman", "clavicle", "forearm", ""]),
    st.datetimes(),
    st.dates(),
)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=3)),
    max_leaves=8,
)


def _assert_one_line_or_valid(data, source="lab.toml"):
    try:
        cfg = LabConfig.from_mapping(data, source)
    except ConfigError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith(f"{source}: ")
        assert exc.key and exc.expected
        return exc
    assert isinstance(cfg, LabConfig)
    return None


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(LEAVES), value=toml_values)
def test_any_value_at_any_key_is_valid_or_one_line_error(path, value):
    data = _mapping()
    _set(data, path, value)
    err = _assert_one_line_or_valid(data)
    if err is not None:
        # The error is about the changed key, or about what refers to it or collides with it:
        # sensor names are referred to by trackers, rates bound the cut-offs of the same table.
        top = path[0]
        related = {"sensors": ("sensors", "xsens.trackers"), "xsens": ("xsens",)}.get(top, (top,))
        assert err.key.startswith(related), (path, err.key)


@settings(max_examples=200)
@given(
    where=st.sampled_from(
        [
            (),  # [can] takes any python-can Bus keyword: tests/daq/test_can_bus.py
            ("sensors", 1),
            ("xsens",),
            ("xsens", "trackers", 2),
            ("xsens", "mvn"),
            ("subject",),
            ("processing",),
            ("recording",),
            ("control",),
            ("calibration",),
            ("prediction",),
            ("prediction", "torque_limits_nm"),
        ]
    ),
    name=st.text(min_size=1, max_size=12),
    value=toml_values,
)
def test_unknown_keys_are_errors(where, name, value):
    data = _mapping()
    table = data
    for part in where:
        table = table[part]
    if name in table:
        return
    table[name] = value
    err = _assert_one_line_or_valid(data)
    assert err is not None, f"unknown key {name!r} in {where} passed silently"


@settings(max_examples=200)
@given(st.dictionaries(st.text(max_size=10), toml_values, max_size=5))
def test_arbitrary_documents_are_valid_or_one_line_error(data):
    _assert_one_line_or_valid(data)


@settings(max_examples=200)
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode)))
def test_arbitrary_bytes_as_the_file(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("cfg") / "lab.toml"
    path.write_bytes(raw)
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(f"{path}: ")
    else:
        assert isinstance(cfg, LabConfig)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: <file>: expected an existing file"):
        load_config(tmp_path / "nope.toml")


# ---------------------------------------------------------------- round trip

names = st.from_regex(r"[A-Za-z0-9_-]{1,10}", fullmatch=True)
free_text = st.text(min_size=1, max_size=20)
path_text = st.text(min_size=1, max_size=30).filter(lambda s: "\0" not in s)
positive = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False)


@st.composite
def lab_configs(draw) -> LabConfig:
    ids = draw(st.lists(st.integers(1, 255), min_size=9, max_size=9, unique=True))
    sensor_names = draw(st.lists(names, min_size=3, max_size=3, unique=True))
    frames = draw(st.permutations(SENSOR_NAMES))
    sensors = tuple(
        SensorConfig(
            name=sensor_names[i],
            frame=frames[i],
            segment=draw(st.sampled_from(cfgmod.CUFF_SEGMENTS)),
            command_id=ids[3 * i],
            tx1_id=ids[3 * i + 1],
            tx2_id=ids[3 * i + 2],
            output_rate_hz=draw(st.sampled_from(RFT80_OUTPUT_RATES_HZ)),
            filter_hz=draw(st.one_of(st.none(), st.sampled_from(RFT80_FILTER_CUTOFFS_HZ))),
            force_divider=draw(positive),
            torque_divider=draw(positive),
        )
        for i in range(3)
    )
    tracker_names = draw(st.lists(names, min_size=3, max_size=3, unique=True))
    ports = draw(st.lists(free_text, min_size=3, max_size=3, unique=True))
    owners = draw(st.permutations(sensor_names))
    trackers = tuple(
        TrackerConfig(
            tracker_names[i],
            owners[i],
            ports[i],
            draw(st.sampled_from(XBUS_BAUD_RATES)),
            draw(st.sampled_from(XBUS_OUTPUT_RATES_HZ)),
        )
        for i in range(3)
    )
    rate = draw(st.floats(min_value=1.0, max_value=1000.0))
    cutoff = st.floats(min_value=0.0, max_value=rate / 2, exclude_min=True, exclude_max=True)
    socket = draw(path_text.filter(lambda s: len(s.encode()) <= 107))
    return LabConfig(
        name=draw(free_text),
        can=CanConfig(
            draw(st.sampled_from(sorted(cfgmod.can_interfaces()))),
            draw(free_text),
            draw(st.integers(10_000, 1_000_000)),
        ),
        sensors=sensors,
        xsens=XsensConfig(trackers, MvnConfig(draw(free_text), draw(st.integers(1, 65535)), draw(st.integers(0, 255)))),
        subject=SubjectConfig(draw(st.floats(0.5, 2.5)), draw(st.floats(10.0, 300.0))),
        processing=ProcessingConfig(
            rate,
            draw(cutoff),
            draw(cutoff),
            draw(cutoff),
            draw(st.integers(1, 10)),
            draw(st.sampled_from(cfgmod.QDOT_METHODS)),
            draw(st.floats(1e-3, 10_000.0)),
        ),
        recording=RecordingConfig(Path(draw(path_text))),
        control=ControlConfig(Path(socket)),
        calibration=CalibrationConfig(Path(draw(path_text))),
        prediction=PredictionConfig(
            draw(free_text),
            draw(st.integers(1, 65535)),
            tuple(draw(st.lists(positive, min_size=10, max_size=10))),
            draw(st.floats(1e-3, 1000.0)),
        ),
    )


@settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(lab_configs())
def test_round_trip_config_toml_config(cfg):
    text = config_to_toml(cfg)
    again = LabConfig.from_mapping(tomllib.loads(text), "round.toml")
    assert again == cfg
    assert config_to_toml(replace(again, source=cfg.source)) == text


def test_round_trip_through_a_file(tmp_path):
    cfg = LabConfig.from_mapping(tomllib.loads(EVERY_KEY), "every.toml")
    path = tmp_path / "lab.toml"
    path.write_text(config_to_toml(cfg), encoding="utf-8")
    assert load_config(path) == cfg and load_config(str(path)).source == str(path)


def test_default_sensors_are_distinct_on_the_bus():
    ids = [i for s in DEFAULT_SENSORS for i in s.can_ids]
    assert len(set(ids)) == 9 and all(1 <= i <= 255 for i in ids)


# ---------------------------------------------------------------- CLI


def test_cli_check_ok_and_show(tmp_path, capsys):
    path = tmp_path / "lab.toml"
    path.write_text(EVERY_KEY, encoding="utf-8")
    assert rhhi_main(["config", "check", str(path)]) == 0
    assert capsys.readouterr().out == "ok\n"
    assert rhhi_main(["config", "show", str(path)]) == 0
    shown = capsys.readouterr().out
    assert LabConfig.from_mapping(tomllib.loads(shown), "shown") == load_config(path)
    assert rhhi_main(["config", "show"]) == 0
    assert LabConfig.from_mapping(tomllib.loads(capsys.readouterr().out), "s", lab=False) == load_config()
    assert rhhi_main(["config", "show", "--commented"]) == 0
    assert capsys.readouterr().out == DEFAULT_TOML.read_text(encoding="utf-8")


def test_cli_check_bad_file_in_process(tmp_path, capsys):
    data = copy.deepcopy(_mapping())
    data["sensors"][1]["tx1_id"] = 300
    path = tmp_path / "bad.toml"
    path.write_text(cfgmod.dumps(data), encoding="utf-8")
    assert rhhi_main(["config", "check", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"rhhi: error: {path}: sensors[1].tx1_id: expected a CAN ID 1-255, got 300\n"


def test_cli_check_bad_file_subprocess_has_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"[subject]\nheight_m = -1.0\n\xff")
    result = subprocess.run(
        [sys.executable, "-m", "rhhi", "config", "check", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert lines[0].startswith(f"rhhi: error: {path}: <file>: expected UTF-8 text")


# ---------------------------------------------------------------- the TOML writer itself (daq.tomlwriter)

toml_keys = st.one_of(st.from_regex(r"[A-Za-z0-9_-]{1,6}", fullmatch=True), st.text(max_size=6))
writer_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=False),
    st.text(max_size=12),
    st.datetimes(timezones=st.just(UTC)),
)
writer_arrays = st.recursive(
    st.lists(writer_scalars, max_size=3), lambda inner: st.lists(inner, max_size=3), max_leaves=6
)


def _documents(depth: int):
    values = st.one_of(writer_scalars, writer_arrays)
    if depth == 0:
        return st.dictionaries(toml_keys, values, max_size=4)
    sub = _documents(depth - 1)
    return st.dictionaries(toml_keys, st.one_of(values, sub, st.lists(sub, min_size=1, max_size=2)), max_size=4)


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(_documents(2))
def test_writer_round_trips_any_document_of_its_types(doc):
    assert tomllib.loads(cfgmod.dumps(doc)) == doc
