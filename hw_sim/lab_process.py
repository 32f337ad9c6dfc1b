"""`python -m hw_sim.lab_process`: the simulated lab's simulators in their own process (SimulatedLab(own_process=True)).

Protocol on stdin/stdout, one JSON line each way. First line in: the lab's parameters (the configuration as
TOML text, speed, seed, pair, task, duration_s, mvn_rate_hz, subject, repeat, mvn_address, faults as
LabFaults.to_json, and can_group); the process builds its session meanwhile the parent builds its own, and
says {"ready"}. Then "start REAL0" (REAL0: the origin of the parent's clock, started once both are built)
→ {"netns", "channel", "ports", "mvn_host", "mvn_port"} once every simulator runs: CAN on udp_multicast in
a private network namespace this process made for it (daq.netns; its path is "netns"), the trackers' ptys
and MVN on the host. Then, in: "timeline T0" (the clock time of the timeline's first sample) → {"t0"};
"counts" → the samples sent per stream (and "skipped"); "stop" → the final counts, and the process ends.
End of input (the parent died) stops the simulators too. An error is answered {"error": "..."} and ends
the process.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, TextIO


def serve(stdin: TextIO, stdout: TextIO) -> int:
    from daq.config import load_config
    from hw_sim.clock import SimClock
    from hw_sim.lab import LabFaults, SimulatedLab

    def say(obj: Any) -> None:
        stdout.write(json.dumps(obj) + "\n")
        stdout.flush()

    first = stdin.readline()
    if not first:
        return 0
    lab = None
    try:
        spec = json.loads(first)
        with tempfile.TemporaryDirectory(prefix="rhhi-lab-") as tmp:
            path = Path(tmp) / "lab.toml"
            path.write_text(spec["config"])
            config = load_config(path)
        address = spec.get("mvn_address")
        lab = SimulatedLab(
            config,
            speed=spec["speed"],
            seed=spec["seed"],
            pair=spec["pair"],
            task=spec["task"],
            duration_s=spec["duration_s"],
            can_interface="udp_multicast",
            mvn_address=None if address is None else (str(address[0]), int(address[1])),
            mvn_rate_hz=spec["mvn_rate_hz"],
            subject=None if spec["subject"] is None else tuple(spec["subject"]),
            repeat=spec["repeat"],
            faults=LabFaults.from_json(spec.get("faults") or {}),
        )
        lab.enter_netns = True
        lab.can_group = spec.get("can_group")
        say({"ready": True})  # the session is built; the parent's clock starts once its own is too
        cmd, _, arg = stdin.readline().strip().partition(" ")
        if cmd != "start":
            return 0  # the parent gave up before starting (end of input)
        lab.clock = SimClock(speed=lab.speed, real0_ns=int(arg))
        cfg = lab.start()
        say(
            {
                "netns": f"/proc/{os.getpid()}/ns/net",
                "channel": cfg.can.channel,
                "ports": {t.name: t.port for t in cfg.xsens.trackers},
                "mvn_host": cfg.xsens.mvn.host,
                "mvn_port": cfg.xsens.mvn.port,
            }
        )
        for line in stdin:
            cmd, _, arg = line.strip().partition(" ")
            if cmd == "timeline":
                say({"t0": lab.start_timeline(float(arg))})
            elif cmd == "counts":
                say({**lab.sent_counts(), "skipped": lab.skipped_counts()})
            elif cmd == "stop":
                lab.stop()
                say({**lab.sent_counts(), "skipped": lab.skipped_counts()})
                return 0
            else:
                say({"error": f"unknown request {line.strip()!r}"})
        return 0
    except Exception as exc:  # noqa: BLE001 - the parent shows it as a SimError
        say({"error": f"{type(exc).__name__}: {exc}"})
        return 1
    finally:
        if lab is not None:
            lab.stop()


if __name__ == "__main__":
    import signal

    # Ctrl-C reaches the whole process group: the parent stops this process (or its end of input does)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise SystemExit(serve(sys.stdin, sys.stdout))
