"""A/B of one cohort session in one process: the fast paths against the reference paths they replace.

Usage: .venv/bin/python bench/cohort_ab.py [--repeats 3] [--persona P1]

Each repeat builds and writes pair 1's session twice, interleaved: once as `rhhi sim cohort` does (the
closed loop's numba kernel, the kept forward kinematics, the whole-batch block encoders) and once with
each of them switched back to its reference (the numpy loop, the chain computed on every call, binary's
encoder one block per call). CPU seconds per phase (time.process_time), medians; the two files' messages
are compared (they must be equal).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


@contextmanager
def reference_paths():
    """Every fast path of the cohort switched back to the code it replaced, for the duration."""
    from daq.body.kinematics import BatchKinematics
    from daq.recording import bulk
    from hw_sim import patient_kernel

    saved = (
        patient_kernel.AVAILABLE,
        patient_kernel._kernel,
        BatchKinematics.chain,
        bulk._imu_blocks,
        bulk._wrench_blocks,
        bulk._pose_blocks,
    )

    patient_kernel.AVAILABLE, patient_kernel._kernel = False, None
    BatchKinematics.chain = BatchKinematics._chain  # type: ignore[method-assign]
    bulk._imu_blocks = bulk.imu_blocks_one_by_one
    bulk._wrench_blocks = bulk.wrench_blocks_one_by_one
    bulk._pose_blocks = bulk.pose_blocks_one_by_one
    try:
        yield
    finally:
        (
            patient_kernel.AVAILABLE,
            patient_kernel._kernel,
            BatchKinematics.chain,
            bulk._imu_blocks,
            bulk._wrench_blocks,
            bulk._pose_blocks,
        ) = saved  # type: ignore[method-assign]


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--persona", default="P1", choices=("P1", "P2", "P3"))
    args = parser.parse_args()

    from hw_sim import cohort as co
    from hw_sim import patient_kernel
    from hw_sim import scenario as sc
    from rhhi.wiring import CalibrationProcedures

    t0 = time.perf_counter()
    patient_kernel.load()
    print(f"numba import + kernel load: {time.perf_counter() - t0:.2f} s wall (once per cohort)")
    figures: dict[str, dict[str, list[float]]] = {"fast": {}, "reference": {}}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {}
        for r in range(args.repeats):
            for name in ("fast", "reference") if r % 2 == 0 else ("reference", "fast"):
                pair = sc.make_pair(0, 1)
                with reference_paths() if name == "reference" else _nothing():
                    body = sc.patient_body(pair)
                    c0 = time.process_time()
                    session = co.build_session(pair, args.persona, body, calibrator=CalibrationProcedures())
                    c1 = time.process_time()
                    paths[name] = co.write_session(session, Path(tmp) / f"{name}.mcap", body)
                    c2 = time.process_time()
                for phase, value in (("build", c1 - c0), ("write", c2 - c1), ("session", c2 - c0)):
                    figures[name].setdefault(phase, []).append(value)
        same = _messages(paths["fast"]) == _messages(paths["reference"])
    for phase in ("build", "write", "session"):
        fast, ref = statistics.median(figures["fast"][phase]), statistics.median(figures["reference"][phase])
        print(f"{phase:8s} CPU median: fast {fast:.2f} s, reference {ref:.2f} s, ratio {fast / ref:.2f}")
    print(f"messages equal: {same}; all: {figures}")
    return 0 if same else 1


@contextmanager
def _nothing():
    yield


if __name__ == "__main__":
    raise SystemExit(main())
