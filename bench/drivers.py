"""Device codec throughput and the RFT80 driver's sustained rate on python-can's virtual bus.

Run: .venv/bin/python bench/drivers.py [--seconds 4] [--repeats 3]
Prints medians over repeats, with a bare-struct baseline decode of the same bytes for the codecs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import struct
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from daq.devices import mvn, rft80  # noqa: E402
from daq.devices.mvn_codec import build_header, parse_datagram  # noqa: E402
from daq.devices.rft80_codec import decode_ft  # noqa: E402
from daq.devices.xbus_codec import XbusParser, build_message, decode_mtdata2  # noqa: E402

FIXTURE = Path("/work/shared/fixtures/xbus/mti-5/output.bin")


BEST: dict[str, float] = {}


def rate(fn, n_items: int, repeats: int) -> float:
    """Median items per second of fn() which processes n_items (the best run is kept in BEST)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(n_items / (time.perf_counter() - t0))
    BEST[fn.__name__] = max(out)
    return statistics.median(out)


def bench_codecs(repeats: int) -> list[tuple[str, float, float]]:
    rows: list[tuple[str, float, float, str]] = []
    # RFT80: one F/T pair
    raw = [1234, -2345, 3456, -4567, 5678, -6789]
    b = b"".join(v.to_bytes(2, "big", signed=True) for v in raw)
    tx1, tx2 = bytes([0x0B]) + b[:7], b[7:] + bytes([0x21, 0, 0])
    n = 50_000

    def rft_codec():
        for _ in range(n):
            decode_ft(tx1, tx2)

    def rft_base():
        for _ in range(n):
            struct.unpack(">6hB", tx1[1:] + tx2[:6])

    rows.append(
        ("RFT80 decode_ft (frames/s, 2 per pair)", 2 * rate(rft_codec, n, repeats), 2 * rate(rft_base, n, repeats))
    )
    BEST["rft_codec"] *= 2

    # RFT80 driver path without a bus: routing + reassembly + WrenchSample per pair
    owner = rft80.Rft80Bus(None, [rft80.Rft80Sensor("s")], set_filters=False)
    owner["s"].streaming_wanted = True

    class Msg:
        __slots__ = (
            "arbitration_id",
            "data",
            "dlc",
            "timestamp",
            "is_extended_id",
            "is_error_frame",
            "is_remote_frame",
        )

        def __init__(self, arb, data):
            self.arbitration_id, self.data, self.dlc, self.timestamp = arb, data, 8, 1.0
            self.is_extended_id = self.is_error_frame = self.is_remote_frame = False

    m1, m2 = Msg(0x01, tx1), Msg(0x02, tx2)

    def rft_route():
        on = owner.on_message
        for _ in range(n):
            on(m1, 1)
            on(m2, 2)

    rows.append(("RFT80 routing+reassembly, no bus (frames/s)", 2 * rate(rft_route, n, repeats), float("nan")))
    BEST["rft_route"] *= 2

    # Xbus: the real mti-5 capture (100 messages), framing + full MTData2 decode
    stream = FIXTURE.read_bytes() if FIXTURE.exists() else build_message(0x36, bytes.fromhex("102002002a")) * 100
    copies = 100
    big = stream * copies
    n_msgs = len(XbusParser().feed(stream)) * copies

    def xbus_codec():
        for m in XbusParser().feed(big):
            decode_mtdata2(m.data)

    def xbus_frame_only():
        XbusParser().feed(big)

    rows.append(
        ("Xbus framing + decode_mtdata2, mti-5 capture (messages/s)", rate(xbus_codec, n_msgs, repeats), float("nan"))
    )
    rows.append(("Xbus framing only (messages/s)", rate(xbus_frame_only, n_msgs, repeats), float("nan")))
    # the tracker's own configuration: quaternion + counter + sample time
    payload = (
        struct.pack(">HBH", 0x1020, 2, 7)
        + struct.pack(">HBI", 0x1060, 4, 99)
        + struct.pack(">HB4f", 0x2010, 16, 1, 0, 0, 0)
    )
    msg = build_message(0x36, payload) * 20_000

    def xbus_tracker():
        for m in XbusParser().feed(msg):
            decode_mtdata2(m.data)

    def xbus_base():
        for i in range(0, len(msg), len(msg) // 20_000):
            struct.unpack_from(">HBHHBIHB4f", msg, i + 4)

    rows.append(
        (
            "Xbus tracker message (quat+counter+time) (messages/s)",
            rate(xbus_tracker, 20_000, repeats),
            rate(xbus_base, 20_000, repeats),
        )
    )

    # MVN: one 23-segment pose datagram
    seg = b"".join(struct.pack(">i7f", i, 0, 0, 1, 1, 0, 0, 0) for i in range(1, 24))
    dgram = build_header("02", 1, 0, True, 23, 0, 0, len(seg)) + seg
    nm = 20_000

    def mvn_codec():
        for _ in range(nm):
            parse_datagram(dgram)

    def mvn_base():
        for _ in range(nm):
            struct.unpack_from(">6sIBBIBBBBHH" + "i7f" * 23, dgram)

    rows.append(
        ("MVN parse_datagram, 23 segments (datagrams/s)", rate(mvn_codec, nm, repeats), rate(mvn_base, nm, repeats))
    )
    receiver = mvn.MvnReceiver()
    dgrams = [build_header("02", k, 0, True, 23, k, 0, len(seg)) + seg for k in range(nm)]

    def mvn_receiver():
        for d in dgrams:
            receiver.feed(d, 0)

    rows.append(
        (
            "MVN receiver feed (parse + reassemble + PoseSample) (datagrams/s)",
            rate(mvn_receiver, nm, repeats),
            float("nan"),
        )
    )
    return rows


NAMES = ["rft_codec", "rft_route", "xbus_codec", "xbus_frame_only", "xbus_tracker", "mvn_codec", "mvn_receiver"]


def thread_cpu_s(native_id: int) -> float:
    """utime + stime of one thread of this process (Linux /proc)."""
    with open(f"/proc/self/task/{native_id}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_driver(frames_per_s: float, seconds: float) -> dict[str, float]:
    """Three sensors' F/T pairs written to a virtual bus by a plain loop; the driver reads them."""
    import can

    channel = f"bench-{os.getpid()}-{frames_per_s}"
    host = can.Bus(interface="virtual", channel=channel)
    dev = can.Bus(interface="virtual", channel=channel)
    sensors = [
        rft80.Rft80Sensor(n, *ids)
        for n, ids in zip(("a", "b", "c"), ((0xF0, 0xF1, 0xF2), (0xF8, 0xF9, 0xFA), (0xE6, 0xE7, 0xE8)), strict=True)
    ]
    got = [0]

    def sink(_sample):
        got[0] += 1

    rb = rft80.Rft80Bus(host, sensors, sink=sink, stale_timeout_s=1.0)
    rb.start()
    for d in rb.drivers.values():
        d.streaming_wanted = True
    time.sleep(0.05)
    reader_id = rb._thread.native_id
    frames = []
    for s in sensors:
        raw = [100, -200, 300, -400, 500, -600]
        b = b"".join(v.to_bytes(2, "big", signed=True) for v in raw)
        frames.append(can.Message(arbitration_id=s.tx1_id, data=bytes([0x0B]) + b[:7], is_extended_id=False))
        frames.append(can.Message(arbitration_id=s.tx2_id, data=b[7:] + bytes([0, 0, 0]), is_extended_id=False))
    pairs_per_tick = 3
    tick_s = len(frames) / frames_per_s
    sent = 0
    cpu0 = thread_cpu_s(reader_id)
    t0 = time.monotonic()
    next_t = t0
    while time.monotonic() - t0 < seconds:
        for f in frames:
            dev.send(f)
        sent += pairs_per_tick
        next_t += tick_s
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - t0
    deadline = time.monotonic() + 2.0
    while got[0] < sent and time.monotonic() < deadline:
        time.sleep(0.01)
    cpu = thread_cpu_s(reader_id) - cpu0
    drain = time.monotonic() - t0
    rb.stop()
    host.shutdown()
    dev.shutdown()
    return {
        "offered_frames_per_s": 2 * sent / elapsed,
        "lost": sent - got[0],
        "dropped": sum(sum(c["dropped"].values()) for c in rb.counters()["sensors"].values()),
        "reader_cpu_fraction": cpu / drain,
    }


def bench_driver_with_simulator(seconds: float) -> dict[str, float] | None:
    """hw_sim's three simulated sensors at 1000 Hz (their own thread) feeding the driver."""
    try:
        import can

        from hw_sim.rft80 import LAB_IDS, SimulatedRft80Bus
    except ImportError:
        return None
    channel = f"bench-sim-{os.getpid()}"
    host = can.Bus(interface="virtual", channel=channel)
    dev = can.Bus(interface="virtual", channel=channel)
    sensors = [rft80.Rft80Sensor(n, *ids) for n, ids in zip(("a", "b", "c"), LAB_IDS, strict=True)]
    load = np.array([10.0, -20.0, 30.0, 0.5, -0.5, 1.0])
    sim = SimulatedRft80Bus.lab(dev, [lambda t: load] * 3)
    rb = rft80.Rft80Bus(host, sensors, stale_timeout_s=1.0)
    with sim, rb:
        for d in rb.drivers.values():
            d.set_rate_hz(1000)
        reader_id = rb._thread.native_id
        cpu0 = thread_cpu_s(reader_id)
        t0 = time.monotonic()
        rb.start_streaming()
        time.sleep(seconds)
        rb.stop_streaming()
        time.sleep(0.2)
        cpu = thread_cpu_s(reader_id) - cpu0
        wall = time.monotonic() - t0
    host.shutdown()
    dev.shutdown()
    sent = sum(s.stats.samples - s.stats.missed_ticks for s in sim.sensors)
    received = sum(d.received for d in rb.drivers.values())
    return {
        "frames_per_s": 2 * sent / seconds,
        "lost": sent - received,
        "sim_missed_ticks": sum(s.stats.missed_ticks for s in sim.sensors),
        "reader_cpu_fraction": cpu / wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=4.0, help="duration of each driver run (s)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats per figure (median reported)")
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, {os.cpu_count()} cores (shared)")
    print(f"load average {os.getloadavg()[0]:.1f} (others share the cores: 'best' is the least disturbed run)")
    print(f"{'codec':68s} {'median/s':>10s} {'best/s':>10s} {'baseline/s':>11s} {'ratio':>6s}")
    for (name, r, base), key in zip(bench_codecs(args.repeats), NAMES, strict=True):
        ratio = "" if base != base else f"{r / base:6.3f}"
        base_s = "" if base != base else f"{base:11,.0f}"
        print(f"{name:68s} {r:10,.0f} {BEST[key]:10,.0f} {base_s:>11s} {ratio:>6s}")
    print()
    print("RFT80 driver, three sensors on the virtual bus, frames written by a plain loop")
    print(f"{'target frames/s':>16s} {'offered':>9s} {'lost':>6s} {'dropped':>8s} {'reader CPU (median)':>20s}")
    for target in (6000, 8800):
        runs = [bench_driver(target, args.seconds) for _ in range(args.repeats)]
        cpu = statistics.median(r["reader_cpu_fraction"] for r in runs)
        offered = statistics.median(r["offered_frames_per_s"] for r in runs)
        lost = max(r["lost"] for r in runs)
        dropped = max(r["dropped"] for r in runs)
        print(f"{target:16d} {offered:9,.0f} {lost:6d} {dropped:8d} {100 * cpu:19.1f}%")
    runs = [r for r in (bench_driver_with_simulator(args.seconds) for _ in range(args.repeats)) if r]
    if runs:
        print()
        print("RFT80 driver fed by hw_sim.rft80 (three simulated sensors at 1000 Hz, same process)")
        cpu = statistics.median(r["reader_cpu_fraction"] for r in runs)
        fps = statistics.median(r["frames_per_s"] for r in runs)
        lost = max(r["lost"] for r in runs)
        missed = max(r["sim_missed_ticks"] for r in runs)
        print(
            f"frames/s {fps:,.0f}  lost by the driver {lost}  simulator missed ticks {missed}  "
            f"reader CPU {100 * cpu:.1f}%"
        )


if __name__ == "__main__":
    main()
