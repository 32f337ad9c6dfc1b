"""Benchmark of daq.rotations (scipy's Rotation underneath) against the hand-written numpy it replaced.

Run:  .venv/bin/python bench/rotations.py [--repeats 20000] [--batch-repeats 200]

Per-call wall time, median over many calls, in one process (old and new interleaved in rounds, so
a load spike on the shared machine hits both):

* quat_to_matrix: the daemon's per-tick conversion, three tracker quaternions (3, 4) with
  normalise=True, and a (10000, 4) batch (hw_sim, learners). The baseline `old_quat_to_matrix` is
  daq.rotations.quat_to_matrix as it was before it wrapped scipy, copied below.
* matrix_to_quat (the 10 Hz /tf, and hw_sim's batches) and the slerp of one pair (the resampler,
  three per tick) against their old hand-written forms, also copied below.

The per-tick conversion must not be slower (ratio new/old <= 1).
"""

from __future__ import annotations

import os
import sys

_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]  # bench/ must not shadow packages

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from daq import rotations  # noqa: E402


# --- the baselines: the hand-written numpy as it was (daq/rotations.py, daq/sync.py before scipy)
def old_quat_to_matrix(quat: np.ndarray, normalise: bool = False) -> np.ndarray:
    quat = np.asarray(quat, dtype=np.float64)
    if normalise:
        quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(quat, -1, 0)
    out = np.empty(quat.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def old_matrix_to_quat(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    candidates = np.stack(
        [
            np.stack(
                [
                    1 + m00 + m11 + m22,
                    R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    R[..., 2, 1] - R[..., 1, 2],
                    1 + m00 - m11 - m22,
                    R[..., 0, 1] + R[..., 1, 0],
                    R[..., 0, 2] + R[..., 2, 0],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 0, 1] + R[..., 1, 0],
                    1 - m00 + m11 - m22,
                    R[..., 1, 2] + R[..., 2, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    R[..., 1, 0] - R[..., 0, 1],
                    R[..., 0, 2] + R[..., 2, 0],
                    R[..., 1, 2] + R[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                axis=-1,
            ),
        ],
        axis=-2,
    )
    pivot = np.argmax(
        np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1), axis=-1
    )
    quat = np.take_along_axis(candidates, pivot[..., None, None], axis=-2)[..., 0, :]
    quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    return np.where(quat[..., :1] < 0, -quat, quat)


def old_slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1 = -q1
        dot = -dot
    if dot > 0.9995:
        out = q0 + u * (q1 - q0)
        return out / np.linalg.norm(out)
    theta = math.acos(min(dot, 1.0))
    s = math.sin(theta)
    return (math.sin((1.0 - u) * theta) / s) * q0 + (math.sin(u * theta) / s) * q1


def scipy_slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """The pair through scipy's Rotation (what daq.rotations does for arrays), for the record."""
    return rotations.quaternion_slerp(q0[None], q1[None], np.array([u]))[0]


# --- timing
def per_call_us(fn: Callable[[], object], calls: int) -> np.ndarray:
    clock = time.perf_counter_ns
    out = np.empty(calls)
    for i in range(calls):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out / 1e3


def compare(cases: list[tuple[str, Callable[[], object], Callable[[], object], int]], rounds: int = 5) -> None:
    print(f"{'case':58s} {'old µs':>10s} {'new µs':>10s} {'new/old':>8s}")
    for name, old, new, calls in cases:
        old(), new()  # warm up (scipy's import, caches)
        o, n = [], []
        for _ in range(rounds):  # interleaved, so both see the same machine
            o.append(per_call_us(old, calls // rounds))
            n.append(per_call_us(new, calls // rounds))
        mo, mn = float(np.median(np.concatenate(o))), float(np.median(np.concatenate(n)))
        print(f"{name:58s} {mo:10.2f} {mn:10.2f} {mn / mo:8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20_000, help="calls per small case (default 20000)")
    parser.add_argument("--batch-repeats", type=int, default=200, help="calls per 10000-batch case (default 200)")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    q3 = rng.normal(size=(3, 4))
    q3 /= np.linalg.norm(q3, axis=-1, keepdims=True)
    q10k = rng.normal(size=(10_000, 4))
    q10k /= np.linalg.norm(q10k, axis=-1, keepdims=True)
    R1, R10k = old_quat_to_matrix(q3[0]), old_quat_to_matrix(q10k)
    a, b = q3[0], q3[0] + 0.01 * q3[1]  # consecutive samples of one tracker: close
    b = b / np.linalg.norm(b)
    far = q3[1]
    agreement = [
        ("quat_to_matrix (3, 4)", old_quat_to_matrix(q3, True), rotations.quat_to_matrix(q3, True)),
        ("quat_to_matrix (10000, 4)", old_quat_to_matrix(q10k), rotations.quat_to_matrix(q10k)),
        ("matrix_to_quat (10000, 3, 3)", old_matrix_to_quat(R10k), rotations.matrix_to_quat(R10k)),
    ]
    for name, x, y in agreement:
        print(f"max |new - old| {name}: {np.max(np.abs(x - y)):.1e}")

    small, batch = args.repeats, args.batch_repeats
    compare(
        [
            (
                "quat_to_matrix (3, 4), normalise=True: the daemon's tick",
                lambda: old_quat_to_matrix(q3, True),
                lambda: rotations.quat_to_matrix(q3, True),
                small,
            ),
            ("quat_to_matrix (3, 4)", lambda: old_quat_to_matrix(q3), lambda: rotations.quat_to_matrix(q3), small),
            (
                "quat_to_matrix (10000, 4)",
                lambda: old_quat_to_matrix(q10k),
                lambda: rotations.quat_to_matrix(q10k),
                batch,
            ),
            (
                "matrix_to_quat (3, 3): one /tf frame",
                lambda: old_matrix_to_quat(R1),
                lambda: rotations.matrix_to_quat(R1),
                small,
            ),
            (
                "matrix_to_quat (10000, 3, 3)",
                lambda: old_matrix_to_quat(R10k),
                lambda: rotations.matrix_to_quat(R10k),
                batch,
            ),
            (
                "slerp, one close pair: the resampler",
                lambda: old_slerp(a, b, 0.3),
                lambda: rotations.quaternion_slerp(a, b, 0.3),
                small,
            ),
            (
                "slerp, one distant pair",
                lambda: old_slerp(a, far, 0.3),
                lambda: rotations.quaternion_slerp(a, far, 0.3),
                small,
            ),
            (
                "slerp, one pair through scipy's Rotation (not used)",
                lambda: old_slerp(a, far, 0.3),
                lambda: scipy_slerp(a, far, 0.3),
                small // 4,
            ),
        ]
    )


if __name__ == "__main__":
    main()
