"""Benchmark of the body model's wrench → joint-torque mapping against a plain Pinocchio per-sample loop.

Run: .venv/bin/python bench/body.py [--samples 100000] [--repeats 20000]
Targets (issue 2): single sample ≤ 30 µs median; batch ≥ 200,000 samples/s.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from daq.body import UpperBodyModel


def time_single(model: UpperBodyModel, qs: np.ndarray, ws: np.ndarray) -> np.ndarray:
    """Per-call wall time (ns) of one single-sample joint_torques, cycling through the samples."""
    times = np.empty(len(qs), dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(len(qs)):
        q, w = qs[i], ws[i]
        t0 = clock()
        model.joint_torques(q, w)
        times[i] = clock() - t0
    return times


def pinocchio_loop(model: UpperBodyModel, qs: np.ndarray, ws: np.ndarray) -> np.ndarray:
    """The in-process baseline: Pinocchio from Python, one sample at a time (Jacobians, then Σ Jᵀ w)."""
    pmodel, data = model.model, model.model.createData()
    fids = [pmodel.getFrameId(name) for name in model.sensor_frames]
    out = np.empty((len(qs), 10))
    for n in range(len(qs)):
        pin.computeJointJacobians(pmodel, data, qs[n])
        tau = np.zeros(10)
        for k, fid in enumerate(fids):
            tau += pin.getFrameJacobian(pmodel, data, fid, pin.LOCAL).T @ ws[n, k]
        out[n] = tau
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=100_000, help="batch size (default 100000)")
    parser.add_argument("--repeats", type=int, default=20_000, help="single-sample calls timed (default 20000)")
    args = parser.parse_args()

    model = UpperBodyModel.from_anthropometrics(1.70, 65.0)
    rng = np.random.default_rng(0)
    qs = rng.uniform(model.lower_limits, model.upper_limits, size=(args.samples, 10))
    ws = rng.normal(scale=[20, 20, 20, 2, 2, 2], size=(args.samples, 3, 6))

    model.joint_torques(qs[:2000], ws[:2000])  # warm up
    single = time_single(model, qs[: args.repeats], ws[: args.repeats]) / 1e3
    print(
        f"single sample joint_torques: median {np.median(single):.2f} us, p99 {np.percentile(single, 99):.2f} us "
        f"({args.repeats} calls)"
    )

    batch_times = []
    for _ in range(5):
        t0 = time.perf_counter()
        tau = model.joint_torques(qs, ws)
        batch_times.append(time.perf_counter() - t0)
    best, median = min(batch_times), float(np.median(batch_times))
    print(
        f"batch joint_torques on {args.samples} samples: {args.samples / median:,.0f} samples/s median "
        f"({args.samples / best:,.0f} best of 5)"
    )

    t0 = time.perf_counter()
    baseline = pinocchio_loop(model, qs, ws)
    loop_s = time.perf_counter() - t0
    print(
        f"baseline, plain Pinocchio per-sample loop: {args.samples / loop_s:,.0f} samples/s "
        f"({loop_s / args.samples * 1e6:.2f} us/sample)"
    )
    print(
        f"batch speed-up over the baseline: {loop_s / median:.1f}x; "
        f"max |batch - baseline| = {np.abs(tau - baseline).max():.2e} N*m"
    )


if __name__ == "__main__":
    main()
