"""A lab's CAN bus and devices: no silent simulator fallback, any python-can bus, python-can's own configuration."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.can_bus import describe_bus, open_lab_bus, resolved_bus
from daq.config import (
    DEVICE_TABLES,
    CanConfig,
    LabConfig,
    config_to_mapping,
    config_to_toml,
    lab_template_text,
    load_config,
    load_lab_config,
)
from daq.errors import ConfigError, DeviceError
from rhhi.cli import main as rhhi_main

REPO = Path(__file__).resolve().parents[2]
RHHI = [sys.executable, "-m", "rhhi"]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}


def _template() -> dict:
    return tomllib.loads(lab_template_text())


def _write(tmp_path: Path, doc: dict, name: str = "lab.toml") -> Path:
    from daq.tomlwriter import dumps

    path = tmp_path / name
    path.write_text(dumps(doc), encoding="utf-8")
    return path


@pytest.fixture
def no_python_can_config(monkeypatch, tmp_path):
    """python-can's configuration sources emptied: no CAN_* variables, a HOME without ~/.canrc, cwd without can.ini."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(can, "rc", {})
    return home


# ------------------------------------------------------------------ item 1: a lab file names its devices


@pytest.mark.parametrize("key", list(DEVICE_TABLES))
def test_a_lab_file_without_its_devices_is_refused_naming_the_table(tmp_path, key):
    doc = _template()
    table = doc
    *parents, last = key.split(".")
    for part in parents:
        table = table[part]
    del table[last]
    path = _write(tmp_path, doc)
    with pytest.raises(ConfigError) as info:
        load_lab_config(path, simulate=False, command="rhhi daq run")
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: expected ") and "rhhi config init" in message
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(path, require_devices=True)  # as `rhhi config check` reads it
    assert rhhi_main(["config", "check", "--config", str(path)]) == 2
    load_config(path)  # a command that needs only the control socket, or a simulator, reads it
    assert "\n" not in message


def test_the_embedded_simulated_lab_only_with_simulate(tmp_path):
    for argv in (
        ["daq", "run"],
        ["calibrate", "sensors"],
        ["calibrate", "gravity"],
        ["calibrate", "bias", "--variation", "V1"],
    ):
        proc = subprocess.run([*RHHI, *argv], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=ENV)
        assert proc.returncode == 2, (argv, proc.stderr)
        line = proc.stderr.strip()
        assert "\n" not in line and "Traceback" not in line
        assert "--config" in line and "--simulate" in line and "rhhi config init" in line, line


def test_a_device_that_does_not_answer_is_named_with_its_bus_and_config_key(tmp_path):
    from daq.lab_devices import LabDevices

    doc = _template()
    doc["can"] = {"interface": "virtual", "channel": f"nobody-{os.getpid()}"}
    for i, tracker in enumerate(doc["xsens"]["trackers"]):
        tracker["port"] = str(tmp_path / f"no-such-tty{i}")
    from hw_sim.lab import free_udp_port

    doc["xsens"]["mvn"].update(host="127.0.0.1", port=free_udp_port())
    cfg = load_config(_write(tmp_path, doc))
    devices = LabDevices(cfg, list(cfg.xsens.trackers or ()), startup_timeout_s=0.5, warn=lambda _: None)
    try:
        devices.start(lambda _: None, lambda _: None, lambda _: None)
    finally:
        devices.stop()
    text = " | ".join(devices.missing)
    assert "RFT80 clavicle (command ID 0xF0): no answer" in text
    assert f"(on CAN bus virtual:nobody-{os.getpid()} ({cfg.source} [can]); ID set by {cfg.source} sensors[0]" in text
    assert f"tracker clavicle on {tmp_path / 'no-such-tty0'} ({cfg.source} xsens.trackers[0].port)" in text
    assert f"({cfg.source} xsens.mvn.host" in text


# ------------------------------------------------------------------ item 2: rhhi config init


def test_config_init_writes_a_file_config_check_accepts(tmp_path, capsys):
    out = tmp_path / "lab.toml"
    assert rhhi_main(["config", "init", "--out", str(out)]) == 0
    assert rhhi_main(["config", "check", "--config", str(out)]) == 0
    assert capsys.readouterr().out == "ok\n"
    assert rhhi_main(["config", "check", str(out)]) == 0  # the positional form stays
    cfg = load_config(out)
    assert cfg.can == CanConfig("socketcan", "can0", 1_000_000)
    # a second init does not overwrite the lab's edited file
    assert rhhi_main(["config", "init", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert rhhi_main(["config", "init", "--out", str(out), "--force"]) == 0
    assert rhhi_main(["config", "init"]) == 0
    assert capsys.readouterr().out == lab_template_text()


def test_config_init_names_every_key_its_unit_and_where_to_find_it():
    from tests.daq.test_config import _flat_keys

    text = lab_template_text()
    assert _flat_keys(tomllib.loads(text)) == _flat_keys(config_to_mapping(load_config()))
    for hint in ("/dev/serial/by-id", "ip link", "Network Streamer", "--readdress", "python-can"):
        assert hint in text, hint
    # every key line carries a comment, on it or above it
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if "=" in line and not line.startswith("#"):
            above = lines[i - 1] if i else ""
            assert "#" in line or above.startswith("#") or lines[i - 1].startswith("[") or "=" in above, line


# ------------------------------------------------------------------ item 3: any python-can bus


def test_can_keywords_are_passed_through_and_written_back(tmp_path):
    doc = _template()
    doc["can"] = {
        "interface": "virtual",
        "channel": "passthrough",
        "bitrate": 500000,
        "fd": True,
        "data_bitrate": 2000000,
        "app_name": "CANalyzer",
        "serial": 12345,
        "tty_baudrate": 115200,
        "receive_own_messages": True,
    }
    cfg = load_config(_write(tmp_path, doc))
    assert cfg.can.bus_kwargs() == doc["can"]
    assert tomllib.loads(config_to_toml(cfg))["can"] == doc["can"]
    assert LabConfig.from_mapping(tomllib.loads(config_to_toml(cfg)), "again") == cfg
    bus = open_lab_bus(cfg)
    try:
        assert isinstance(bus, can.interfaces.virtual.VirtualBus)
        bus.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        assert bus.recv(1.0) is not None  # receive_own_messages reached the bus
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    ("can_table", "key", "fragment"),
    [
        ({"channel": "can0"}, "can.interface", "python-can's own configuration"),
        ({"interface": "virtual", "ignore_config": False}, "can.ignore_config", "a python-can Bus keyword"),
        ({"interface": "virtual", "bustype": "pcan"}, "can.bustype", "a python-can Bus keyword"),
        ({"interface": "virtual", "fd": [1]}, "can.fd", "a string, number or boolean"),
        ({"interface": "virtual", "x": {"y": 1}}, "can.x", "a string, number or boolean"),
        ({"interface": "nonesuch"}, "can.interface", "one of"),
    ],
)
def test_bad_can_tables_are_one_line_errors(tmp_path, can_table, key, fragment):
    doc = _template()
    doc["can"] = can_table
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, doc))
    assert info.value.key == key and fragment in str(info.value), str(info.value)


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(
        st.text(max_size=12),
        st.one_of(st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=False), st.text(max_size=8)),
        max_size=4,
    )
)
def test_any_can_keywords_are_kept_or_one_line_errors(extra):
    table = {"interface": "virtual", "channel": "x", **extra}
    doc = {**_template(), "can": table}
    try:
        cfg = LabConfig.from_mapping(doc, "lab.toml")
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("lab.toml: can")
        return
    assert cfg.can.bus_kwargs() == {k: v for k, v in table.items()}


def test_a_plugin_interface_opens_with_its_keywords(tmp_path):
    # A python-can plugin: a distribution with a "can.interface" entry point; no rhhi code names it.
    site = tmp_path / "site"
    dist = site / "rhhi_test_canplugin-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: rhhi-test-canplugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[can.interface]\nrhhi_test_bus = rhhi_test_canplugin:TestBus\n")
    (site / "rhhi_test_canplugin.py").write_text(
        "import can\n"
        "class TestBus(can.BusABC):\n"
        "    def __init__(self, channel, **kwargs):\n"
        "        self.channel_info = f'{channel} {sorted(kwargs.items())}'\n"
        "        super().__init__(channel, **kwargs)\n"
        "    def send(self, msg, timeout=None):\n"
        "        pass\n"
        "    def _recv_internal(self, timeout):\n"
        "        return None, False\n"
    )
    doc = _template()
    doc["can"] = {"interface": "rhhi_test_bus", "channel": "ch7", "bitrate": 1000000, "serial": 42}
    lab = _write(tmp_path, doc)
    code = (
        "from daq.can_bus import open_lab_bus; from daq.config import load_config\n"
        f"bus = open_lab_bus(load_config({str(lab)!r})); print(type(bus).__name__, bus.channel_info); bus.shutdown()"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(REPO), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "TestBus ch7 [('bitrate', 1000000), ('serial', 42)]\n"


def _lab_without_can(tmp_path: Path) -> Path:
    doc = _template()
    del doc["can"]
    return _write(tmp_path, doc, "nocan.toml")


def test_no_can_table_is_python_cans_own_configuration(tmp_path, no_python_can_config, monkeypatch, capsys):
    path = _lab_without_can(tmp_path)
    cfg = load_config(path)
    assert cfg.can.from_python_can and "can" not in config_to_mapping(cfg)
    # nothing configured anywhere: a clear error naming what to set, at open and in `config show`
    with pytest.raises(DeviceError, match="names no interface .*CAN_INTERFACE"):
        open_lab_bus(cfg)
    assert rhhi_main(["config", "show", str(path)]) == 0
    assert "names no interface" in capsys.readouterr().out
    # ~/.canrc, as python-can reads it: every key of it, the interface included
    (no_python_can_config / ".canrc").write_text(
        "[default]\ninterface = virtual\nchannel = from-canrc\nbitrate = 250000\n"
    )
    assert resolved_bus(cfg) == {"interface": "virtual", "channel": "from-canrc", "bitrate": 250000}
    bus = open_lab_bus(cfg)
    try:
        assert bus.channel_info == "Virtual bus channel from-canrc"
    finally:
        bus.shutdown()
    assert rhhi_main(["config", "show", "--config", str(path)]) == 0
    shown = capsys.readouterr().out
    assert "interface = 'virtual', channel = 'from-canrc', bitrate = 250000" in shown
    # the environment comes before the files, as python-can orders them
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert resolved_bus(cfg)["channel"] == "from-env"
    assert "python-can's configuration" in describe_bus(cfg)


def test_a_can_table_ignores_python_cans_configuration(tmp_path, no_python_can_config):
    # today's leak: ~/.canrc's other keys reached a bus the file names
    (no_python_can_config / ".canrc").write_text(
        "[default]\ninterface = pcan\nchannel = PCAN_USBBUS1\nreceive_own_messages = True\n"
    )
    doc = _template()
    doc["can"] = {"interface": "virtual", "channel": "named"}
    cfg = load_config(_write(tmp_path, doc))
    assert resolved_bus(cfg) == {"interface": "virtual", "channel": "named"}
    bus = open_lab_bus(cfg)
    try:
        bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
        assert bus.recv(0.05) is None  # receive_own_messages from ~/.canrc did not leak in
    finally:
        bus.shutdown()
