"""Benchmark daq.recording: CPU per second of a full-rate session, MCAP bytes per hour, read-back speed.

Full rate = three RFT80 at 1000 Hz, three Xsens trackers at 100 Hz, MVN at
100 Hz (23 segments, 22 joints), /interaction and one /prediction at 100 Hz,
/tf (the body chain and cuff frames: 9) at 10 Hz and /scene/cuffs at 5 Hz as the daemon
writes them, /diagnostics at 1 Hz. Values are realistic (smooth motion plus
sensor noise at the RFT80's resolution, int16 counts), so compression is not flattered.

Baseline (in process): the same session written in format 1 (JSON throughout,
zstd level 3: the encoding before format 2), against this tree's protobuf device
blocks (format 3; format 2 in trees before it) at each zstd level asked for; then
read_session of both.

    .venv/bin/python bench/recording.py [--seconds 60] [--repeats 3] [--levels 14,3,19]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from daq.recording import (  # noqa: E402
    SessionWriter,
    Transform,
    read_session,
)
from daq.samples import SENSOR_NAMES, ImuSample, InteractionSample, PoseSample, WrenchSample  # noqa: E402

MVN_SEGMENTS = 23
MVN_JOINTS = 22
TF_FRAMES = 9
BUS_EPOCH_S = 1.765e9  # python-can interfaces stamp frames in seconds since the epoch
WRENCH_AMPLITUDE = np.array([1.0, 1, 1, 0.1, 0.1, 0.1])  # 10 N, 1 N·m
WRENCH_NOISE = np.array([0.1, 0.1, 0.1, 0.005, 0.005, 0.005])


def _samples(seconds: float, t0_ns: int, rng: np.random.Generator):
    """Yield, in arrival order, ("kind", sample) for `seconds` of a full-rate session."""
    n_ms = int(seconds * 1000)
    phase = rng.uniform(0, 2 * np.pi, 60)
    for ms in range(n_ms):
        t = t0_ns + ms * 1_000_000
        s = ms / 1000.0
        for k, sensor in enumerate(SENSOR_NAMES):
            # noise at the RFT80's stated resolution (0.1 N, 5 mN·m), i.e. ~5 counts
            signal = 10 * np.sin(s * 1.3 + phase[k * 6 : k * 6 + 6]) * WRENCH_AMPLITUDE
            wrench = signal + rng.normal(0, 1, 6) * WRENCH_NOISE
            raw = np.round(wrench * np.array([50, 50, 50, 1000, 1000, 1000])).astype(int)
            # reception jitter (USB-CAN polling) on host time; the interface's epoch timestamps jitter less
            host = t + 50_000 * k + int(rng.integers(0, 200_000))
            bus_time = BUS_EPOCH_S + t / 1e9 + float(rng.uniform(0, 2e-5))
            decoded = raw / np.array([50, 50, 50, 1000, 1000, 1000.0])
            yield "wrench", WrenchSample(sensor, host, decoded, 0, raw, bus_time)
        if ms % 10 == 0:
            i = ms // 10
            for k, tracker in enumerate(SENSOR_NAMES):
                ang = 0.5 * np.sin(s + phase[k])
                quat = np.array([np.cos(ang / 2), np.sin(ang / 2), 0.0, 0.0]) + rng.normal(0, 1e-5, 4)
                host = t + 300_000 + k + int(rng.integers(0, 500_000))
                yield "imu", ImuSample(tracker, host, quat / np.linalg.norm(quat), i % 65536, i * 100)
            segs = {}
            for sid in range(1, MVN_SEGMENTS + 1):
                ang = 0.3 * np.sin(s + phase[sid])
                segs[sid] = (
                    np.array([0.1 * sid, 0.2 * np.sin(s), 1.0 + 0.01 * sid]) + rng.normal(0, 1e-4, 3),
                    np.array([np.cos(ang), 0.0, np.sin(ang), 0.0]),
                )
            joints = {
                (j, j + 1): 30 * np.sin(s + phase[j + 20 if j < 40 else 0] + np.arange(3))
                for j in range(1, MVN_JOINTS + 1)
            }
            yield "pose", PoseSample(t + 600_000 + int(rng.integers(0, 500_000)), i, i * 10, segs, joints)
            q = 0.8 * np.sin(s + phase[:10])
            qdot = 0.8 * np.cos(s + phase[:10])
            tau = 5 * np.sin(s * 0.7 + phase[10:20]) + rng.normal(0, 0.02, 10)
            wr = 10 * np.sin(s + phase[20:38]).reshape(3, 6)
            yield "interaction", InteractionSample(t - 20_000_000, q, qdot, tau, wr)
            yield "prediction", (t - 20_000_000, tau + 0.1)
            if i % 10 == 0:  # the daemon's /tf and cuff arrows: every 10th tick
                yield (
                    "tf",
                    (t, [Transform("world", f"seg{j}", q[:3] + j, np.array([1.0, 0, 0, 0])) for j in range(TF_FRAMES)]),
                )
                if i % 20 == 0:
                    yield "scene", (t, wr)
        if ms % 1000 == 0:
            yield "diagnostics", (t, {"rates_hz": {s: 1000.0 for s in SENSOR_NAMES}, "drops": {}, "latency_ms": 1.2})


def _write(
    path: str, items, counts_only: bool, only: str | None = None, encoding: str = "protobuf", level: int = 3
) -> tuple[float, int]:
    dividers = {name: (50.0, 1000.0) for name in SENSOR_NAMES} if counts_only else None
    start = time.process_time()
    with SessionWriter(path, {"pair": "bench"}, wrench_dividers=dividers, encoding=encoding, zstd_level=level) as w:
        for kind, sample in items:
            if only is not None and kind != only:
                continue
            if kind == "wrench":
                w.write_wrench(sample)
            elif kind == "imu":
                w.write_imu(sample)
            elif kind == "pose":
                w.write_pose(sample)
            elif kind == "interaction":
                w.write_interaction(sample)
            elif kind == "prediction":
                w.write_prediction("tpgmm", sample[0], sample[1])
            elif kind == "tf":
                w.write_tf(*sample)
            elif kind == "scene":
                if encoding == "protobuf":
                    w.write_scene(*sample)
            else:
                w.write_diagnostics(*sample)
        count = sum(w.message_counts.values())
    return time.process_time() - start, count


def _median_read(path: str, repeats: int, raw: bool = True) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        read_session(path, raw=raw)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated session length per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--levels", default="14,3,19", help="zstd levels of the protobuf format to measure (first: read too)"
    )
    parser.add_argument(
        "--decoded-wrench",
        action="store_true",
        help="write RFT80 samples as counts and N/N·m (default: counts + dividers, as the daemon does)",
    )
    args = parser.parse_args()
    levels = [int(v) for v in args.levels.split(",")]
    rng = np.random.default_rng(0)
    items = list(_samples(args.seconds, 10_000_000_000, rng))
    per_hour = 3600 / args.seconds
    counts_only = not args.decoded_wrench

    def measure(path: str, encoding: str, level: int) -> tuple[float, int, int]:
        cpu, sizes = [], []
        for _ in range(args.repeats):
            seconds_cpu, count = _write(path, items, counts_only, encoding=encoding, level=level)
            cpu.append(seconds_cpu)
            sizes.append(os.path.getsize(path))
        return statistics.median(cpu), statistics.median(sizes), count

    mode = "counts and N/N·m" if args.decoded_wrench else "counts only (dividers in channel metadata)"
    with tempfile.TemporaryDirectory() as tmp:
        old = os.path.join(tmp, "format1.mcap")
        cpu_old, size_old, count_old = measure(old, "json", 3)
        read_old = _median_read(old, args.repeats)
        lean_old = _median_read(old, args.repeats, raw=False)
        print(f"session: {args.seconds:.0f} s at full rate, RFT80 as {mode}; medians of {args.repeats}")
        print(
            f"format 1 (JSON, zstd 3), the baseline: {size_old * per_hour / 1e6:.0f} MB/hour, write CPU "
            f"{cpu_old / args.seconds * 100:.1f} % of one core ({count_old} messages), read_session "
            f"{read_old * per_hour:.0f} s per hour of session (raw=False {lean_old * per_hour:.0f} s)"
        )
        for k, level in enumerate(levels):
            new = os.path.join(tmp, f"format2_{level}.mcap")
            cpu_new, size_new, count_new = measure(new, "protobuf", level)
            line = (
                f"protobuf (format 3), zstd {level:>2}: {size_new * per_hour / 1e6:.0f} MB/hour "
                f"({size_new / size_old:.2f}x), "
                f"write CPU {cpu_new / args.seconds * 100:.1f} % of one core ({cpu_new / cpu_old:.2f}x, "
                f"{count_new} messages)"
            )
            if k == 0:
                read_new = _median_read(new, args.repeats)
                lean_new = _median_read(new, args.repeats, raw=False)
                line += (
                    f", read_session {read_new * per_hour:.0f} s per hour ({read_new / read_old:.2f}x; "
                    f"raw=False {lean_new * per_hour:.0f} s, {lean_new / lean_old:.2f}x)"
                )
                breakdown = {}
                for kind in sorted({kind for kind, _ in items}):
                    part = os.path.join(tmp, f"{kind}.mcap")
                    _write(part, items, counts_only, only=kind, encoding="protobuf", level=level)
                    breakdown[kind] = os.path.getsize(part) * per_hour / 1e6
            print(line, flush=True)
        print(
            f"protobuf (format 3), zstd {levels[0]}, MB/hour by topic kind (each written alone): "
            + ", ".join(f"{k} {v:.0f}" for k, v in sorted(breakdown.items(), key=lambda kv: -kv[1]))
        )


if __name__ == "__main__":
    main()
