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


def udp_receive_buffer_errors(path: str) -> int | None:
    """UDP datagrams a network namespace dropped for a full receive buffer (its net/snmp), None if unreadable."""
    try:
        with open(path) as f:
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
        help="run the simulators in their own process, as `rhhi daq run --simulate` does (CAN over "
        "python-can udp_multicast in a private network namespace, daq.netns: needs root), so the "
        "figures are the daemon's alone",
    )
    args = parser.parse_args()
    if args.switch_interval_ms is not None:
        sys.setswitchinterval(args.switch_interval_ms / 1000)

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

    from daq import clock

    # --split: the simulators in their own process, as `rhhi daq run --simulate` runs them (hw_sim.lab_process)
    lab = SimulatedLab(cfg, speed=1.0, pair=1, task="cup", duration_s=None, own_process=args.split)
    sim_cfg = lab.start()
    context = clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed)
    ground_truth = lab.ground_truth_tau
    snmp = f"/proc/{lab._child.pid}/net/snmp" if args.split else "/proc/self/net/snmp"  # the CAN namespace's
    cal = NO_CALIBRATION
    for sensor, (mass, com) in lab.cuff_gravity().items():
        cal = cal.with_gravity(sensor, mass, com, [0.0] * 6)

    rcvbuf0 = udp_receive_buffer_errors(snmp)
    with context:
        daemon = Daemon(sim_cfg, cal, tmp / "sessions", ground_truth=ground_truth, simulated=True)
        daemon.start()
        from daq.control import ControlClient

        with ControlClient(sim_cfg.control.socket_path, timeout_s=120.0) as client:  # a loaded host is slow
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
            rcvbuf1 = udp_receive_buffer_errors(snmp)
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
