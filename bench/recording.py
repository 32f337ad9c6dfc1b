"""Benchmark daq.recording: CPU per second of a full-rate session, MCAP bytes per hour, read-back speed.

Full rate = three RFT80 at 1000 Hz, three Xsens trackers at 100 Hz, MVN at
100 Hz (23 segments, 22 joints), /interaction, one /prediction and /tf
(12 frames) at 100 Hz, /diagnostics at 1 Hz. Values are realistic (smooth
motion plus sensor noise at the RFT80's resolution, int16 counts), so compression is not flattered.

Baseline (in process): the same messages encoded with plain
`json.dumps(dict_of_lists)`, the obvious way, against the writer's codecs.

    .venv/bin/python bench/recording.py [--seconds 60] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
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
    encode_interaction,
    encode_pose,
    encode_wrench,
    encode_wrench_block,
    read_session,
)
from daq.samples import SENSOR_NAMES, ImuSample, InteractionSample, PoseSample, WrenchSample  # noqa: E402

MVN_SEGMENTS = 23
MVN_JOINTS = 22
TF_FRAMES = 12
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
            yield (
                "tf",
                (t, [Transform("world", f"seg{j}", q[:3] + j, np.array([1.0, 0, 0, 0])) for j in range(TF_FRAMES)]),
            )
        if ms % 1000 == 0:
            yield "diagnostics", (t, {"rates_hz": {s: 1000.0 for s in SENSOR_NAMES}, "drops": {}, "latency_ms": 1.2})


def _write(
    path: str, items, counts_only: bool, only: str | None = None, encoding: str = "protobuf", level: int = 3
) -> tuple[float, int]:
    dividers = {name: (50.0, 1000.0) for name in SENSOR_NAMES} if counts_only else None
    start = time.process_time()
    with SessionWriter(
        path, {"pair": "bench"}, wrench_dividers=dividers, encoding=encoding, zstd_level=level
    ) as w:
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
            else:
                w.write_diagnostics(*sample)
        count = sum(w.message_counts.values())
    return time.process_time() - start, count


def _baseline_dumps(kind: str, sample) -> bytes:
    if kind == "wrench":
        return json.dumps(
            {
                "mono_ns": sample.host_ns,
                "bus_time_s": sample.bus_time_s,
                "raw": sample.raw.tolist(),
                "wrench": sample.wrench.tolist(),
                "overload": sample.overload,
            }
        ).encode()
    if kind == "interaction":
        return json.dumps(
            {
                "mono_ns": sample.t_ns,
                "q": sample.q.tolist(),
                "qdot": sample.qdot.tolist(),
                "tau": sample.tau.tolist(),
                "wrenches": {n: sample.wrenches[i].tolist() for i, n in enumerate(SENSOR_NAMES)},
                "missing": list(sample.missing),
            }
        ).encode()
    return json.dumps(
        {
            "mono_ns": sample.host_ns,
            "segments": [
                {"id": k, "position": p.tolist(), "quaternion": q.tolist()} for k, (p, q) in sample.segments.items()
            ],
            "joints": [{"parent": a, "child": b, "angles_deg": v.tolist()} for (a, b), v in sample.joints.items()],
        }
    ).encode()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated session length per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--decoded-wrench",
        action="store_true",
        help="write RFT80 samples as counts and N/N·m (default: counts + dividers, as the daemon does)",
    )
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    items = list(_samples(args.seconds, 10_000_000_000, rng))

    cpu, sizes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.mcap")
        for _ in range(args.repeats):
            seconds_cpu, count = _write(path, items, counts_only=not args.decoded_wrench)
            cpu.append(seconds_cpu)
            sizes.append(os.path.getsize(path))
        breakdown = {}
        for kind in sorted({k for k, _ in items}):
            part = os.path.join(tmp, f"{kind}.mcap")
            _write(part, items, counts_only=not args.decoded_wrench, only=kind)
            breakdown[kind] = os.path.getsize(part) / args.seconds * 3600 / 1e6
        start = time.perf_counter()
        session = read_session(path)
        read_s = time.perf_counter() - start
        start = time.perf_counter()
        read_session(path, raw=False)
        read_lean_s = time.perf_counter() - start

    per_kind: dict[str, list] = {}
    for kind, sample in items:
        if kind in ("wrench", "interaction", "pose") and len(per_kind.setdefault(kind, [])) < 2000:
            per_kind[kind].append(sample)
    ours = {"wrench": encode_wrench, "interaction": encode_interaction, "pose": encode_pose}
    wrench_10 = [s for s in per_kind.get("wrench", []) if s.sensor == "forearm"][:1000]
    mode = "counts and N/N·m" if args.decoded_wrench else "counts only (dividers in channel metadata)"
    print(
        f"session: {args.seconds:.0f} s at full rate, {count} messages ({count / args.seconds:.0f}/s), RFT80 as {mode}"
    )
    med_cpu = statistics.median(cpu)
    print(
        f"write CPU: median {med_cpu / args.seconds * 100:.1f} % of one core "
        f"({med_cpu / count * 1e6:.1f} us/message; repeats {[round(c, 2) for c in cpu]})"
    )
    bytes_per_hour = statistics.median(sizes) / args.seconds * 3600
    print(f"file size: {statistics.median(sizes) / 1e6:.1f} MB -> {bytes_per_hour / 1e6:.0f} MB/hour")
    print(
        "MB/hour by topic kind (each written alone): "
        + ", ".join(f"{k} {v:.0f}" for k, v in sorted(breakdown.items(), key=lambda kv: -kv[1]))
    )
    print(
        f"read_session: {read_s:.2f} s ({count / read_s:.0f} messages/s); raw=False: {read_lean_s:.2f} s; "
        f"interaction ticks {session.interaction['t_ns'].size}"
    )
    for kind, samples in per_kind.items():

        def run(fn, samples=samples, kind=kind):
            t0 = time.perf_counter()
            for s in samples:
                fn(kind, s)
            return (time.perf_counter() - t0) / len(samples)

        enc = ours[kind]
        ours_t = statistics.median(run(lambda k, s, enc=enc: enc(s)) for _ in range(5))
        base_t = statistics.median(run(_baseline_dumps) for _ in range(5))
        size_ours = statistics.mean(len(ours[kind](s)) for s in samples)
        size_base = statistics.mean(len(_baseline_dumps(kind, s)) for s in samples)
        print(
            f"encode {kind:<11}: {ours_t * 1e6:6.1f} us vs json.dumps {base_t * 1e6:6.1f} us "
            f"(json.dumps / ours = {base_t / ours_t:.2f}), {size_ours:.0f} vs {size_base:.0f} bytes"
        )
    blocks = [wrench_10[i : i + 10] for i in range(0, len(wrench_10), 10)]
    t0 = time.perf_counter()
    for _ in range(5):
        for block in blocks:
            encode_wrench_block(block, decoded=False)
    per_sample = (time.perf_counter() - t0) / (5 * len(wrench_10))
    t0 = time.perf_counter()
    for _ in range(5):
        for sample in wrench_10:
            _baseline_dumps("wrench", sample)
    base = (time.perf_counter() - t0) / (5 * len(wrench_10))
    print(
        f"encode wrench in blocks of 10 (counts only, as written): {per_sample * 1e6:.1f} us per sample "
        f"vs json.dumps per sample {base * 1e6:.1f} us (json.dumps / ours = {base / per_sample:.2f})"
    )


if __name__ == "__main__":
    main()
