"""The README's "Before each session", walked from `rhhi config init` to a recorded session (tests/test_docs.py).

Every line runs as documented, each `rhhi` in its own process, in one private network namespace (`unshare -n`,
loopback alone): the devices are the simulated lab's in a driver process, reaching the commands over
python-can's udp_multicast CAN (cross-process CAN only inside a namespace), pseudo-terminals and loopback UDP.
The substitutions, each because the lab's hardware is not here:

* after `rhhi config check` has accepted the file `rhhi config init` wrote, lab.toml is rewritten to reach the
  simulator: its [can] becomes the udp_multicast group, the trackers' ports its pseudo-terminals, MVN its
  loopback port, the sensors' rate 100 Hz (a shared 2-core host), the control socket one in the work directory;
  every other key stays the template's;
* `rhhi daq run --config lab.toml` runs in the background (the README: "in its own terminal") and the later
  lines talk to it; it is shut down after the last line;
* `recordings/SESSION.mcap` is the file `session.stop` recorded.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NETNS_SETUP = 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$0" "$@"'

DRIVER = r"""
import dataclasses, json, shlex, subprocess, sys, time
from pathlib import Path

work, rhhi, commands = Path(sys.argv[1]), json.loads(sys.argv[2]), json.loads(sys.argv[3])
results, lab, daemon, session = {}, None, None, None


def run(words):
    p = subprocess.run([*rhhi, *words], cwd=work, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
    return {"args": words, "returncode": p.returncode, "stdout": p.stdout, "stderr": p.stderr}


def simulated_lab():
    from daq.config import config_to_toml, load_config
    from hw_sim.lab import SimulatedLab

    cfg = load_config(work / "lab.toml")  # the file `rhhi config init` wrote and `config check` accepted
    cfg = dataclasses.replace(
        cfg,
        sensors=tuple(dataclasses.replace(s, output_rate_hz=100) for s in cfg.sensors),
        control=dataclasses.replace(cfg.control, socket_path=work / "ctl.sock"),
    )
    sim = SimulatedLab(cfg, pair=1, task="reach_cup", can_interface="udp_multicast")
    (work / "lab.toml").write_text(config_to_toml(sim.start()))
    return sim


try:
    for id_, text in commands:
        words = shlex.split(text)[1:]
        if lab is None and words[0] in ("calibrate", "daq"):
            lab = simulated_lab()
            time.sleep(1.0)  # its bus, ptys and streamer running before the first command opens them
        if words[:2] == ["daq", "run"]:
            log = open(work / "daemon.log", "w")
            daemon = subprocess.Popen([*rhhi, *words], cwd=work, stdout=log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL)
            deadline = time.monotonic() + 90
            while not (work / "ctl.sock").is_socket() and daemon.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            ok = (work / "ctl.sock").is_socket()
            results[id_] = {"args": words, "returncode": 0 if ok else 1, "stdout": "", "stderr": "",
                            "background": True}
            if not ok:
                break
            continue
        if "recordings/SESSION.mcap" in words:
            words = [session if w == "recordings/SESSION.mcap" else w for w in words]
        results[id_] = run(words)
        if words[:3] == ["daq", "ctl", "--config"] and words[3:4] == ["lab.toml"] and "session.stop" in words:
            try:
                session = json.loads(results[id_]["stdout"]).get("path")
            except ValueError:
                pass
        if results[id_]["returncode"] != 0:
            break
finally:
    if daemon is not None:
        if daemon.poll() is None:
            run(["daq", "ctl", "--config", "lab.toml", "shutdown"])
            try:
                daemon.wait(timeout=60)
            except subprocess.TimeoutExpired:
                daemon.kill()
                daemon.wait()
        for r in results.values():
            if r.get("background"):
                r["returncode"] = daemon.returncode
                r["stdout"] = (work / "daemon.log").read_text()
    if lab is not None:
        lab.stop()
    (work / "walk.json").write_text(json.dumps(results))
"""


def netns_available() -> bool:
    import importlib.util

    if shutil.which("unshare") is None or importlib.util.find_spec("msgpack") is None:
        return False
    probe = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True, timeout=10)
    return probe.returncode == 0


def walk(work: Path, rhhi: list[str], commands: list[tuple[str, str]], env: dict[str, str]) -> dict[str, dict]:
    """Run the documented `commands` ((id, text) in order) in a fresh namespace; results by id."""
    env = {**env, "PYTHONPATH": os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])}
    argv = ["unshare", "-n", "sh", "-c", NETNS_SETUP, sys.executable, "-c", DRIVER]
    argv += [str(work), json.dumps(rhhi), json.dumps(commands)]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=900, env=env)
    out = work / "walk.json"
    if not out.exists():
        raise AssertionError(f"the walk did not finish (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(out.read_text())
