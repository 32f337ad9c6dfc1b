"""Made tests/daq/data/old_encoding.mcap and old_encoding.npz with the JSON encoder of format version 1.

Run once, before the binary encoding replaced JSON on the high-rate topics (it
uses the public SessionWriter API, so running it again now writes the new
encoding: keep the committed files). The .npz holds what read_session returned
for that file with the reader of that time; tests/daq/test_recording_encoding.py
checks that today's reader returns the same arrays from the old file, and from
the same values written with today's encoder.

    python tests/daq/data/make_old_encoding.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from daq.recording import SessionWriter, Transform, read_session
from daq.samples import SENSOR_NAMES, ImuSample, InteractionSample, PoseSample, WrenchSample

HERE = Path(__file__).resolve().parent
OFFSET_NS = 1_700_000_000_000_000_000
T0 = 5_000_000_000


def write(path: Path) -> None:
    rng = np.random.default_rng(11)
    n = 60  # 0.6 s at 100 Hz, 600 RFT80 samples per sensor
    dividers = {"clavicle": (50.0, 1000.0), "upper_arm": (50.0, 1000.0)}  # forearm: counts and N/N·m
    with SessionWriter(
        path, {"pair": "P01", "task": "reach_cup"}, wall_minus_monotonic_ns=OFFSET_NS, wrench_dividers=dividers
    ) as w:
        w.write_event("session.start", T0 - 5)
        w.write_event("trial.start", T0 + 10_000_000, variation="v1", repetition=1)
        w.write_event("mark", T0 + 200_000_000, index=0)
        w.write_event("trial.stop", T0 + 550_000_000)
        for ms in range(n * 10):
            t = T0 + ms * 1_000_000
            for k, sensor in enumerate(SENSOR_NAMES):
                raw = rng.integers(-3000, 3000, 6)
                host = t + 50_000 * k + int(rng.integers(0, 200_000))
                bus = None if ms % 97 == 0 else 1.765e9 + t / 1e9 + float(rng.uniform(0, 2e-5))
                ovl = int(ms % 50 == 0)
                w.write_wrench(
                    WrenchSample(
                        sensor,
                        host,
                        raw / np.array([50, 50, 50, 1000, 1000, 1000.0]),
                        ovl,
                        raw if ms % 131 else None,
                        bus,
                    )
                )
            if ms % 10:
                continue
            i = ms // 10
            for k, tracker in enumerate(SENSOR_NAMES):
                quat = rng.normal(0, 1, 4)
                quat /= np.linalg.norm(quat)
                w.write_imu(ImuSample(tracker, t + 300_000 + k, quat, None if i == 3 else i, None if k else i * 100))
            segs = {sid: (rng.normal(0, 1, 3), rng.normal(0, 1, 4)) for sid in (1, 2, 5, 23)}
            joints = {(1, 2): rng.normal(0, 30, 3), (5, 6): rng.normal(0, 30, 3)} if i % 4 else {}
            if i == 7:
                segs[2] = (np.array([np.nan, 0.0, 1.0]), segs[2][1])
            w.write_pose(PoseSample(t + 600_000, i, i * 10, segs, joints))
            q, qdot, tau = rng.normal(0, 1, 10), rng.normal(0, 2, 10), rng.normal(0, 10, 10)
            if i == 9:
                q[3] = np.nan
            wr = rng.normal(0, 10, (3, 6))
            w.write_interaction(InteractionSample(t, q, qdot, tau, wr, ("mvn",) if i == 5 else ()))
            w.write_prediction("tpgmm", t, tau + 0.1, ("warmup",) if i < 2 else ())
            w.write_prediction("lut", t, tau - 0.1)
            w.write_ground_truth(t, tau * 0.5)
            if i % 10 == 0:
                w.write_tf(t, [Transform("world", "pelvis", q[:3], np.array([1.0, 0, 0, 0]))])
                w.write_diagnostics(t, {"rates_hz": {"forearm": 1000.0}, "drops": {}})


def arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of read_session(path), flattened to npz keys."""
    s = read_session(path)
    out = {f"interaction.{k}": v for k, v in s.interaction.items()}
    for group, streams in (("wrench", s.wrench), ("imu", s.imu), ("predictions", s.predictions)):
        for name, d in streams.items():
            for k, v in d.items():  # flag names (a tuple per tick) as one joined string per tick
                out[f"{group}.{name}.{k}"] = np.array(["|".join(f) for f in v]) if k == "flags" else v
    assert s.pose is not None and s.ground_truth is not None
    out.update({f"pose.{k}": np.asarray(v) for k, v in s.pose.items()})
    out.update({f"ground_truth.{k}": v for k, v in s.ground_truth.items()})
    out["interaction_missing"] = np.array(["|".join(m) for m in s.interaction_missing])
    return out


if __name__ == "__main__":
    mcap = HERE / "old_encoding.mcap"
    write(mcap)
    np.savez_compressed(HERE / "old_encoding.npz", **arrays(mcap))
    print(mcap, mcap.stat().st_size, "bytes")
