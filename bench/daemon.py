"""Benchmark of the daemon at full rate: a simulated session in real time, three RFT80 at 1000 Hz, three trackers
and MVN at 100 Hz, through the real transports (virtual CAN, ptys, loopback UDP).

Prints frames received vs sent, CPU (the daemon's threads alone, and the whole process with the simulators),
tick latency p50/p99 (arrival of a tick's last input → its InteractionSample handed to the consumers, real
time) against the in-process baseline of the same processing chain fed directly, and MCAP bytes per hour.

    .venv/bin/python bench/daemon.py --minutes 10
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIM_THREADS = ("SimulatedRft80", "SimulatedXbusTracker", "MvnStreamer")


def thread_cpu_s() -> dict[int, float]:
    """CPU seconds (user + system) of every thread of this process, by native thread ID."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(tid)] = (int(fields[11]) + int(fields[12])) / tick
    return out


def udp_receive_buffer_errors() -> int | None:
    """UDP datagrams this network namespace dropped for a full receive buffer (/proc/net/snmp), None if unreadable."""
    try:
        with open("/proc/net/snmp") as f:
            rows = [line.split() for line in f if line.startswith("Udp:")]
        return int(rows[1][rows[0].index("RcvbufErrors")])
    except (OSError, ValueError, IndexError):
        return None


def baseline_latency_us(n: int = 2000) -> float:
    """Median µs of one tick of the same chain with no threads or transports: processor.step + quaternion maps."""
    from daq.body import UpperBodyModel
    from daq.processing import OnlineProcessor
    from daq.rotations import quat_to_matrix

    proc = OnlineProcessor(UpperBodyModel.from_anthropometrics(1.7, 65.0))
    rng = np.random.default_rng(0)
    times = []
    for i in range(n):
        q, w, quats = rng.normal(0, 0.3, 10), rng.normal(0, 5, (3, 6)), rng.normal(0, 1, (3, 4))
        t0 = time.perf_counter_ns()
        proc.step(i * 10_000_000, q, w, quat_to_matrix(quats))
        times.append(time.perf_counter_ns() - t0)
    return float(np.median(times)) / 1e3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0, help="session length in minutes (default 10)")
    parser.add_argument("--sensor-rate", type=int, default=1000, help="RFT80 output rate, Hz (default 1000)")
    parser.add_argument(
        "--switch-interval-ms",
        type=float,
        default=None,
        help="sys.setswitchinterval for the process (default: Python's 5 ms)",
    )
    parser.add_argument(
        "--split",
        action="store_true",
        help="run the simulators in another process (CAN over python-can udp_multicast inside a "
        "private network namespace made with `unshare -n`: needs root or user namespaces), "
        "so the figures are the daemon's alone",
    )
    parser.add_argument("--sim-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.switch_interval_ms is not None:
        sys.setswitchinterval(args.switch_interval_ms / 1000)
    if args.sim_child:
        return sim_child(args)
    if args.split and os.environ.get("RHHI_BENCH_NETNS") != "1":
        import subprocess

        setup = 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$0" "$@"'
        env = {**os.environ, "RHHI_BENCH_NETNS": "1"}
        return subprocess.call(["unshare", "-n", "sh", "-c", setup, sys.executable, __file__, *sys.argv[1:]], env=env)

    from daq.calibration_file import NO_CALIBRATION
    from daq.config import load_config
    from daq.daemon import Daemon
    from hw_sim.lab import SimulatedLab

    seconds = args.minutes * 60.0
    tmp = Path(tempfile.mkdtemp(prefix="rhhi-bench-daemon-"))
    cfg = load_config()
    cfg = dataclasses.replace(
        cfg,
        sensors=tuple(dataclasses.replace(s, output_rate_hz=args.sensor_rate, filter_hz=None) for s in cfg.sensors),
        control=dataclasses.replace(cfg.control, socket_path=tmp / "ctl.sock"),
    )
    # The whole session has ~4 min of timeline; past its end the simulators hold the last posture and load.
    import contextlib

    from daq import clock

    if args.split:
        lab = ChildLab(args.sensor_rate)
        sim_cfg = lab.configure(cfg)
        context = contextlib.nullcontext()
        ground_truth = None
    else:
        lab = SimulatedLab(cfg, speed=1.0, pair=1, task="cup", duration_s=None)
        sim_cfg = lab.start()
        context = clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed)
        ground_truth = lab.ground_truth_tau
    cal = NO_CALIBRATION
    for sensor, (mass, com) in lab.cuff_gravity().items():
        cal = cal.with_gravity(sensor, mass, com, [0.0] * 6)

    rcvbuf0 = udp_receive_buffer_errors()
    with context:
        daemon = Daemon(sim_cfg, cal, tmp / "sessions", ground_truth=ground_truth, simulated=True)
        daemon.start()
        from daq.control import ControlClient

        with ControlClient(sim_cfg.control.socket_path) as client:
            lab.script()
            reply = client.request("session.start", pair="1", persona="P1", task="reach_cup")
            assert reply["ok"], reply
            sent0, cpu0 = lab.sent_counts(), thread_cpu_s()
            received0 = _received(daemon)
            rusage0, wall0 = os.times(), time.monotonic()
            ticks0 = daemon.diagnostics.ticks
            lat0 = len(daemon.diagnostics.latencies_ns)
            client.request("trial.start", variation="close/external", repetition=1)
            last = time.monotonic()
            while time.monotonic() - wall0 < seconds:
                time.sleep(1.0)
                if time.monotonic() - last > 30:
                    last = time.monotonic()
                    print(
                        f"  {time.monotonic() - wall0:5.0f} s, ticks {daemon.diagnostics.ticks - ticks0}",
                        file=sys.stderr,
                        flush=True,
                    )
            wall = time.monotonic() - wall0
            rusage1, cpu1 = os.times(), thread_cpu_s()
            ticks = daemon.diagnostics.ticks - ticks0
            client.request("trial.stop")
            lab.stop()
            time.sleep(0.5)
            sent1, received1 = lab.sent_counts(), _received(daemon)
            rft_counters = daemon.device_counters()["rft80"]
            rcvbuf1 = udp_receive_buffer_errors()
            reply = client.request("session.stop")
        daemon.stop()
    sim_cpu = daemon_cpu = 0.0
    per_thread: dict[str, float] = {}
    for tid, cpu in cpu1.items():
        used = cpu - cpu0.get(tid, 0.0)
        name = _thread_names.get(tid, f"thread {tid}")
        per_thread[name] = per_thread.get(name, 0.0) + used
        if name.startswith(SIM_THREADS):
            sim_cpu += used
        else:
            daemon_cpu += used
    process_cpu = rusage1.user + rusage1.system - rusage0.user - rusage0.system
    lat = np.array(daemon.diagnostics.latencies_ns[lat0:], dtype=np.float64) / 1e6
    size = Path(reply["path"]).stat().st_size
    where = "in another process (--split)" if args.split else "in this process"
    print(
        f"session: {wall:.0f} s real at speed 1, sensors {args.sensor_rate} Hz, trackers 100 Hz, MVN 100 Hz; "
        f"simulators {where}"
    )
    print(
        f"ticks: {ticks} ({ticks / wall:.2f} Hz); emitted by the bounded wait with a stream missing: "
        f"{ticks - lat.size} ({100 * (ticks - lat.size) / max(ticks, 1):.1f} %); missing by stream: "
        f"{daemon.diagnostics.missing_ticks}"
    )
    print("samples received vs sent (RFT80: the whole run, the simulators stopped and the bus drained first;")
    print("trackers and MVN: the measured window, +-1 in flight at its edges):")
    for key in sorted(sent1):
        if key.startswith("rft/"):
            s, r = sent1[key], received1[key]
        else:
            s, r = sent1[key] - sent0.get(key, 0), received1.get(key, 0) - received0.get(key, 0)
        print(f"  {key:16s} sent {s:8d}  received {r:8d}  lost {s - r:6d}")
    drops = {name: c["dropped"] for name, c in rft_counters["sensors"].items()}
    print(f"  RFT80 frames dropped: bus {rft_counters['dropped']}, by sensor {drops}")
    if args.split and rcvbuf0 is not None and rcvbuf1 is not None:
        print(f"  UDP datagrams dropped for a full receive buffer (this namespace): {rcvbuf1 - rcvbuf0}")
    print(f"CPU, daemon threads: {100 * daemon_cpu / wall:.1f} % of one core  (target < 25 %)")
    print(f"CPU, simulators' threads: {100 * sim_cpu / wall:.1f} %;  whole process: {100 * process_cpu / wall:.1f} %")
    print(
        "  by thread: "
        + ", ".join(
            f"{n} {100 * c / wall:.1f} %"
            for n, c in sorted(per_thread.items(), key=lambda x: -x[1])
            if c / wall > 0.002
        )
    )
    print(
        f"tick latency (ms, real): p50 {np.percentile(lat, 50):.3f}  p99 {np.percentile(lat, 99):.3f}  "
        f"max {lat.max():.3f}  (target p99 <= 1.5 ms quiet, <= 5 ms loaded; n = {lat.size})"
    )
    print(f"baseline: the same chain called directly, median {baseline_latency_us():.0f} µs per tick")
    print(f"MCAP: {size / 1e6:.1f} MB for {wall:.0f} s = {size / wall * 3600 / 1e6:.0f} MB/hour  (target <= 500)")
    return 0


_thread_names: dict[int, str] = {}


def _sim_config(sensor_rate: int):
    from daq.config import load_config

    cfg = load_config()
    return dataclasses.replace(
        cfg, sensors=tuple(dataclasses.replace(s, output_rate_hz=sensor_rate, filter_hz=None) for s in cfg.sensors)
    )


def sim_child(args) -> int:
    """--split's other process: the simulators on udp_multicast, ptys and UDP; answers report/stop on stdin."""
    import json

    from hw_sim.lab import SimulatedLab

    lab = SimulatedLab(_sim_config(args.sensor_rate), speed=1.0, pair=1, task="cup", can_interface="udp_multicast")
    cfg = lab.start()
    lab.script()
    info = {
        "can_channel": cfg.can.channel,
        "ports": {t.name: t.port for t in cfg.xsens.trackers},
        "mvn_port": cfg.xsens.mvn.port,
        "subject": [cfg.subject.height_m, cfg.subject.mass_kg],
        "cuffs": {k: [m, c.tolist()] for k, (m, c) in lab.cuff_gravity().items()},
    }
    print(json.dumps(info), flush=True)
    for line in sys.stdin:
        if line.strip() == "stop":
            lab.stop()
            print(json.dumps(lab.sent_counts()), flush=True)
            return 0
        print(json.dumps(lab.sent_counts()), flush=True)
    lab.stop()
    return 0


class ChildLab:
    """The simulated lab in a child process (what `--split` runs), with SimulatedLab's calls the bench uses."""

    def __init__(self, sensor_rate: int) -> None:
        import json
        import subprocess

        self._json = json
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--sim-child", "--sensor-rate", str(sensor_rate)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.info = json.loads(self.proc.stdout.readline())
        self._final: dict[str, int] | None = None

    def configure(self, cfg):
        i = self.info
        return dataclasses.replace(
            cfg,
            can=dataclasses.replace(cfg.can, interface="udp_multicast", channel=i["can_channel"]),
            xsens=dataclasses.replace(
                cfg.xsens,
                trackers=tuple(dataclasses.replace(t, port=i["ports"][t.name]) for t in cfg.xsens.trackers),
                mvn=dataclasses.replace(cfg.xsens.mvn, port=i["mvn_port"]),
            ),
            subject=dataclasses.replace(cfg.subject, height_m=i["subject"][0], mass_kg=i["subject"][1]),
        )

    def cuff_gravity(self):
        return {k: (m, np.array(c)) for k, (m, c) in self.info["cuffs"].items()}

    def script(self):
        return []  # the child fixed its own timeline

    def _ask(self, line: str) -> dict[str, int]:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self._json.loads(self.proc.stdout.readline())

    def sent_counts(self) -> dict[str, int]:
        return self._final if self._final is not None else self._ask("report")

    def stop(self) -> None:
        if self._final is None:
            self._final = self._ask("stop")
            self.proc.wait(timeout=30)


def _received(daemon) -> dict[str, int]:
    for t in threading.enumerate():
        if t.native_id is not None:
            _thread_names[t.native_id] = t.name
    out = {}
    for name, c in daemon.device_counters()["rft80"]["sensors"].items():
        out[f"rft/{name}"] = c["received"]
    for name, d in daemon.devices.xbus.items():
        out[f"imu/{name}"] = d.received
    out["mvn"] = daemon.diagnostics.samples["q"]  # one q per MVN frame (from its joint-angle message)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
