"""LSL from the CLI: `rhhi daq run --lsl` publishes /interaction, τ̂ and the events to an inlet in another process.

LSL finds streams by multicast, so every test here runs inside a private network namespace (`unshare -n`, loopback
alone, 224.0.0.0/4 routed to it) and is skipped where none can be made: LSL traffic never reaches the host's
network. The lab's path is the one tested: the real daemon on the real clock (`rhhi daq run --config`, not
--simulate), the simulated devices in the driver's process reaching it over udp_multicast CAN, pseudo-terminals
and loopback UDP, and a pylsl inlet in a third process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from learners.online.output import lsl_available

REPO = Path(__file__).resolve().parents[2]
NETNS_SETUP = 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$0" "$@"'


def _netns_available() -> bool:
    if shutil.which("unshare") is None or importlib.util.find_spec("msgpack") is None or not lsl_available():
        return False
    probe = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True, timeout=10)
    return probe.returncode == 0


pytestmark = [
    pytest.mark.netns,
    pytest.mark.skipif(not _netns_available(), reason="needs pylsl (extra 'lsl'), msgpack and `unshare -n`"),
]


def run_in_netns(script: str, *args: str, timeout_s: float = 180.0) -> subprocess.CompletedProcess[str]:
    """Run a Python script in a fresh private network namespace (loopback only); its output, checked."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        ["unshare", "-n", "sh", "-c", NETNS_SETUP, sys.executable, "-c", textwrap.dedent(script), *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=env,
    )
    assert proc.returncode == 0, (
        f"exit {proc.returncode}\n--- stdout\n{proc.stdout[-4000:]}\n--- stderr\n{proc.stderr[-4000:]}"
    )
    return proc


INLET = """
import json, sys, time
import pylsl

out_path, seconds = sys.argv[1], float(sys.argv[2])
names = ["rhhi.interaction", "rhhi.events", "rhhi.prediction.lut"]
inlets, got, desc = {}, {n: [] for n in names}, {}
deadline = time.monotonic() + seconds
while len(inlets) < len(names) and time.monotonic() < deadline:
    for info in pylsl.resolve_streams(wait_time=0.5):
        if info.name() in names and info.name() not in inlets:
            inlet = pylsl.StreamInlet(info, max_buflen=60)
            inlet.open_stream(timeout=5)
            inlets[info.name()] = inlet
            full = inlet.info(timeout=5)
            ch = full.desc().child("channels").child("channel")
            labels = []
            while not ch.empty():
                labels.append((ch.child_value("label"), ch.child_value("unit")))
                ch = ch.next_sibling()
            desc[info.name()] = {"labels": labels, "channels": full.channel_count(), "type": full.type()}
print("inlets", sorted(inlets), flush=True)
with open(out_path + ".ready", "w") as f:
    f.write("ready")
while time.monotonic() < deadline:
    for name, inlet in inlets.items():
        samples, stamps = inlet.pull_chunk(timeout=0.0)
        got[name].extend(zip(stamps, samples))
    if all(name in inlets for name in names) and any(m[1][0].startswith('{"kind":"session.stop"')
                                                      for m in got["rhhi.events"]):
        break
    time.sleep(0.02)
quiet_since = time.monotonic()
while time.monotonic() - quiet_since < 1.5:  # what is still on its way: until 1.5 s bring nothing more
    for name, inlet in inlets.items():
        samples, stamps = inlet.pull_chunk(timeout=0.0)
        if samples:
            quiet_since = time.monotonic()
        got[name].extend(zip(stamps, samples))
    time.sleep(0.05)
json.dump({"samples": got, "desc": desc}, open(out_path, "w"))
"""

DRIVER = """
import dataclasses, json, os, subprocess, sys, time
from pathlib import Path
from daq.config import config_to_toml, load_config
from daq.control import ControlClient
from hw_sim.lab import SimulatedLab

work, model, inlet_script = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
config = load_config()
config = dataclasses.replace(config, sensors=tuple(dataclasses.replace(s, output_rate_hz=100) for s in config.sensors))
lab = SimulatedLab(config, pair=1, task="cup", can_interface="udp_multicast")
reached = lab.start()
sock = work / "ctl.sock"
reached = dataclasses.replace(reached, control=dataclasses.replace(reached.control, socket_path=sock))
(work / "lab.toml").write_text(config_to_toml(reached))
inlet = subprocess.Popen([sys.executable, "-c", inlet_script, str(work / "lsl.json"), "60"])
daemon = subprocess.Popen(
    [sys.executable, "-m", "rhhi", "daq", "run", "--config", str(work / "lab.toml"), "--lsl", "--model", model,
     "--out", str(work / "sessions")],
    stdout=open(work / "daemon.log", "w"), stderr=subprocess.STDOUT, cwd=work,
)
try:
    deadline = time.monotonic() + 60
    while not (sock.is_socket() and (work / "lsl.json.ready").exists()) and daemon.poll() is None:
        assert time.monotonic() < deadline, "no daemon socket or inlet within 60 s"
        time.sleep(0.05)
    with ControlClient(str(sock), timeout_s=30) as c:
        def ask(cmd, **params):
            reply = c.request(cmd, **params)
            assert reply.get("ok"), (cmd, reply)
            return reply
        ask("session.start", pair="1", persona="P1", task="reach_cup")
        ask("trial.start", variation="V1", repetition=1)
        time.sleep(1.0)
        ask("mark", task_point=0)
        time.sleep(1.0)
        ask("trial.stop")
        print(json.dumps(ask("session.stop")), flush=True)
        ask("shutdown")
    assert daemon.wait(timeout=60) == 0, (work / "daemon.log").read_text()
    assert inlet.wait(timeout=60) == 0
finally:
    for p in (daemon, inlet):
        if p.poll() is None:
            p.kill()
    lab.stop()
"""


@pytest.fixture(scope="module")
def lsl_session(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from learners.registry import create_learner
    from learners.testing import synthetic_demonstrations

    work = Path(os.environ.get("TMPDIR", "/tmp")) / f"rhhi-lsl-{os.getpid()}"  # a short path: the control socket
    work.mkdir(exist_ok=True)
    model = create_learner("lut").fit(synthetic_demonstrations()).save(work / "lut.npz")
    try:
        proc = run_in_netns(DRIVER, str(work), str(model), INLET)
        stop_reply = json.loads(proc.stdout.strip().splitlines()[-1])
        got = json.loads((work / "lsl.json").read_text())
        for d in got["desc"].values():
            d["labels"] = [tuple(pair) for pair in d["labels"]]
        yield {"stop": stop_reply, **got, "log": (work / "daemon.log").read_text()}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _mcap_messages(path: str, topic: str) -> list[tuple[int, dict]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def test_the_streams_are_described_with_labels_and_units(lsl_session):
    from daq.body import JOINT_NAMES

    desc = lsl_session["desc"]
    interaction = desc["rhhi.interaction"]
    assert interaction["channels"] == 30
    assert interaction["labels"][:10] == [(f"q.{j}", "rad") for j in JOINT_NAMES]
    assert interaction["labels"][10:20] == [(f"qdot.{j}", "rad/s") for j in JOINT_NAMES]
    assert interaction["labels"][20:] == [(f"tau.{j}", "N.m") for j in JOINT_NAMES]
    assert desc["rhhi.prediction.lut"]["labels"][:10] == [(f"tau_hat.{j}", "N.m") for j in JOINT_NAMES]
    assert desc["rhhi.events"]["type"] == "Markers"


def test_interaction_samples_carry_the_session_files_log_time_within_2_ms(lsl_session):
    from daq.recording import read_session

    path = lsl_session["stop"]["path"]
    session = read_session(path)
    offset_ns = session.wall_minus_monotonic_ns
    recorded = _mcap_messages(path, "/interaction")
    assert len(recorded) > 100, lsl_session["log"][-2000:]
    log_times = np.array([t for t, _ in recorded], dtype=np.int64)
    q_recorded = np.array([m["q"] for _, m in recorded])
    streamed = lsl_session["samples"]["rhhi.interaction"]
    stamps_ns = np.array([ts for ts, _ in streamed]) * 1e9 + offset_ns  # LSL's clock is the host's monotonic one
    q_streamed = np.array([s[:10] for _, s in streamed])
    matched = 0
    for stamp, q in zip(stamps_ns, q_streamed, strict=True):
        i = int(np.argmin(np.abs(log_times - stamp)))
        if abs(log_times[i] - stamp) <= 2e6 and np.allclose(q_recorded[i], q, atol=1e-6):  # 6 decimals in the file
            matched += 1
    # every tick the session file recorded was streamed, with its log time to within 2 ms
    assert matched >= len(recorded) - 1, (matched, len(recorded), len(streamed))


def test_predictions_and_events_reach_the_inlet(lsl_session):
    path = lsl_session["stop"]["path"]
    predictions = lsl_session["samples"]["rhhi.prediction.lut"]
    assert len(predictions) > 100 and all(len(s) == 11 for _, s in predictions)
    markers = [(ts, json.loads(s[0])) for ts, s in lsl_session["samples"]["rhhi.events"]]
    kinds = [m["kind"] for _, m in markers]
    for kind in ("session.start", "trial.start", "mark", "trial.stop", "session.stop"):
        assert kind in kinds, kinds
    trial = next(m for _, m in markers if m["kind"] == "trial.start")
    assert trial["variation"] == "V1" and trial["repetition"] == 1
    from daq.recording import read_session

    session = read_session(path)
    recorded = {e.kind: e.t_ns + session.wall_minus_monotonic_ns for e in session.events}
    for ts, m in markers:
        if m["kind"] in ("trial.start", "mark", "trial.stop"):
            assert abs(ts * 1e9 + session.wall_minus_monotonic_ns - recorded[m["kind"]]) <= 2e6, m


def test_daq_run_lsl_without_pylsl_says_which_extra(tmp_path):
    # pylsl hidden: the one-line error names the extra to install (no namespace needed: nothing is published)
    hide = tmp_path / "hide"
    hide.mkdir()
    (hide / "pylsl.py").write_text("raise ImportError('pylsl hidden for this test')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(hide), str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhhi",
            "daq",
            "run",
            "--simulate",
            "--lsl",
            "--duration",
            "1",
            "--no-progress",
            "--socket",
            str(tmp_path / "s.sock"),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 2 and "pip install 'rhhi[lsl]'" in proc.stderr and "Traceback" not in proc.stderr


CONFIG_TABLE = """
import dataclasses
from daq.config import LabConfig, load_config
from daq.daemon import Daemon
from learners.online import install_predictor

data = {"can": {"interface": "virtual", "channel": "x"}, "outputs": {"lsl": {"enabled": True, "source_id": "room2"}}}
config = LabConfig.from_mapping(data, "lab.toml", lab=False)
assert config.outputs.lsl.enabled and config.outputs.lsl.source_id == "room2"
predictor = install_predictor(Daemon(config, None, "."), udp=False)
assert predictor.lsl is not None, "[outputs.lsl] enabled = true gave no outlets"
assert predictor.lsl.interaction.get_info().source_id() == "room2.interaction"
assert predictor.lsl.events.get_info().source_id() == "room2.events"
off = install_predictor(Daemon(load_config(), None, "."), udp=False)
assert off.lsl is None  # off by default
print("ok")
"""


def test_the_outputs_lsl_table_turns_the_outlets_on():
    assert run_in_netns(CONFIG_TABLE).stdout.strip().endswith("ok")
