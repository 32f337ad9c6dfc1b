"""Benchmark of hw_sim: how long `rhhi sim cohort` takes, and the CAN frame rate the RFT80 simulator sustains.

Usage: .venv/bin/python bench/sim.py [--pairs 14] [--jobs 1 2] [--skip-cohort] [--skip-can]

Cohort: wall time of the real CLI in a subprocess (one file per pair and task),
against an in-process baseline: one session simulated without writing it
(hw_sim.cohort.build_session) and one written (write_session), so the share of
the recording format is visible. CAN: three simulated RFT80 at 1000 Hz on one
python-can `virtual` bus, the shared SimClock run faster and faster; the
highest real frame rate received within 1 % of the nominal one, against a
bare python-can virtual-bus send/receive loop (the bus's own ceiling here).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RHHI = ROOT / ".venv" / "bin" / "rhhi"
# a worktree without its own venv runs this tree's CLI with the interpreter running the bench
RHHI_CMD = [str(RHHI)] if RHHI.exists() else [sys.executable, "-m", "rhhi"]


def bench_cohort(pairs: int, jobs: list[int]) -> None:
    from hw_sim import cohort as co
    from hw_sim import scenario as sc
    from rhhi.wiring import CalibrationProcedures

    pair = sc.make_pair(0, 1)
    body = sc.patient_body(pair)
    builds, writes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for persona in ("P1", "P2", "P3"):
            t0, c0 = time.perf_counter(), time.process_time()
            session = co.build_session(pair, persona, body, calibrator=CalibrationProcedures())  # as the CLI
            t1, c1 = time.perf_counter(), time.process_time()
            co.write_session(session, Path(tmp) / "one.mcap", body)
            t2, c2 = time.perf_counter(), time.process_time()
            builds.append(t1 - t0)
            writes.append(t2 - t1)
            print(
                f"  in-process {persona}: {session.t_s.shape[0]} ticks, simulate {t1 - t0:.2f} s "
                f"(CPU {c1 - c0:.2f} s), write {t2 - t1:.2f} s (CPU {c2 - c1:.2f} s)"
            )
    per_build, per_write = statistics.mean(builds), statistics.mean(writes)
    print(
        f"baseline (in process, one session): simulate {per_build:.2f} s, write {per_write:.2f} s "
        f"(write / simulate = {per_write / per_build:.1f}x)"
    )
    print(f"  -> {3 * pairs} sessions on one core: ~{3 * pairs * (per_build + per_write):.0f} s expected")
    for j in jobs:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                *RHHI_CMD,
                "sim",
                "cohort",
                "--pairs",
                str(pairs),
                "--seed",
                "0",
                "--out",
                tmp,
                "--jobs",
                str(j),
                "--no-progress",
            ]
            t0 = time.perf_counter()
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(cmd, check=True, stderr=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            size = sum(p.stat().st_size for p in Path(tmp).iterdir())
        print(
            f"rhhi sim cohort --pairs {pairs} --jobs {j}: {wall:.1f} s wall "
            f"({wall / (3 * pairs):.2f} s per session, {size / 1e6:.0f} MB; CPU {cpu:.0f} s, "
            f"{cpu / (3 * pairs):.2f} s per session) — target ≤ 90 s with --jobs 2"
        )


def _count(bus, stop: threading.Event, counter: list[int]) -> None:
    while not stop.is_set():
        msg = bus.recv(timeout=0.05)
        while msg is not None:
            counter[0] += 1
            msg = bus.recv(timeout=0.0)


def _virtual_baseline(seconds: float) -> float:
    """Frames/s of a bare send loop to a receiver on the virtual bus (one sender thread)."""
    import can

    channel = f"bench-base-{time.monotonic_ns()}"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    counter = [0]
    reader = threading.Thread(target=_count, args=(rx, stop, counter), daemon=True)
    reader.start()
    msg = can.Message(arbitration_id=0x01, data=bytes(8), is_extended_id=False)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(100):
            tx.send(msg)
    time.sleep(0.1)
    stop.set()
    reader.join()
    elapsed = time.perf_counter() - t0
    tx.shutdown()
    rx.shutdown()
    return counter[0] / elapsed


def _simulated_rate(speed: float, seconds: float) -> tuple[float, float]:
    """(received, nominal) frames per real second: three sensors at 1000 Hz, clock at `speed`."""
    import can

    from hw_sim.clock import SimClock
    from hw_sim.rft80 import CMD_SET_RATE, CMD_START_FT, LAB_IDS, SimulatedRft80Bus

    channel = f"bench-rft-{time.monotonic_ns()}"
    sim_side = can.Bus(interface="virtual", channel=channel)
    host = can.Bus(interface="virtual", channel=channel)
    clock = SimClock(speed=speed)
    sensors = SimulatedRft80Bus.lab(sim_side, [None, None, None], clock=clock)
    sensors.start()
    try:
        for command, _, _ in LAB_IDS:
            host.send(
                can.Message(
                    arbitration_id=command, data=bytes([CMD_SET_RATE, 8, 0, 0, 0, 0, 0, 0]), is_extended_id=False
                )
            )
        time.sleep(0.2)
        while host.recv(timeout=0.05) is not None:
            pass
        for command, _, _ in LAB_IDS:
            host.send(
                can.Message(
                    arbitration_id=command, data=bytes([CMD_START_FT, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False
                )
            )
        time.sleep(0.3)  # let streaming settle
        while host.recv(timeout=0.0) is not None:
            pass
        stop = threading.Event()
        counter = [0]
        reader = threading.Thread(target=_count, args=(host, stop, counter), daemon=True)
        t0 = time.perf_counter()
        reader.start()
        time.sleep(seconds)
        stop.set()
        reader.join()
        elapsed = time.perf_counter() - t0
    finally:
        sensors.stop()
        sim_side.shutdown()
        host.shutdown()
    return counter[0] / elapsed, 3 * 2 * 1000.0 * speed


def bench_can(seconds: float) -> None:
    base = _virtual_baseline(seconds)
    print(f"baseline: bare python-can virtual bus, one sender thread: {base:,.0f} frames/s")
    best = 0.0
    for speed in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0):
        got, nominal = _simulated_rate(speed, seconds)
        ok = got >= 0.99 * nominal
        print(
            f"  RFT80 x3 at 1000 Hz, clock x{speed:g}: {got:,.0f} of {nominal:,.0f} frames/s "
            f"({100 * got / nominal:.1f} %) {'sustained' if ok else 'NOT sustained'}"
        )
        if ok:
            best = max(best, got)
        else:
            break
    print(
        f"highest sustained RFT80 simulator frame rate: {best:,.0f} frames/s "
        f"({best / base:.2f} of the bare bus; the lab needs 6,000 frames/s, a real 1 Mbit/s bus "
        f"saturates near 7,400-9,000)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=14)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seconds", type=float, default=3.0, help="CAN measurement window (real s)")
    parser.add_argument("--skip-cohort", action="store_true")
    parser.add_argument("--skip-can", action="store_true")
    args = parser.parse_args(argv)
    if not args.skip_cohort:
        bench_cohort(args.pairs, args.jobs)
    if not args.skip_can:
        bench_can(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
