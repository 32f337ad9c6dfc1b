"""The batch writes' whole-batch block encoders (daq.recording.bulk) give binary's bytes, block by block."""

from __future__ import annotations

import numpy as np
import pytest

from daq.recording import binary, bulk


def _smooth(rng: np.random.Generator, n: int, w: int, scale: float) -> np.ndarray:
    """A slow sinusoid per column: second differences are shorter than first ones."""
    s = np.linspace(0.0, 3.0, n)[:, None] * (1.0 + np.arange(w)) + rng.uniform(0.0, 6.0, w)
    return scale * np.sin(s)


@pytest.mark.parametrize(("n", "size"), [(100, 50), (137, 50), (49, 50), (3, 2), (7, 1)])
def test_imu_blocks_are_binarys(n, size):
    rng = np.random.default_rng(n)
    t = 10**12 + np.cumsum(rng.integers(9_000_000, 11_000_000, n))
    q = _smooth(rng, n, 4, 1.0)
    q[n // 3, 2] = np.nan  # a value that is not finite
    q[: n // 4] = rng.normal(size=(n // 4, 4))  # noisy blocks (first differences) beside smooth ones
    pcs = np.arange(n) % 65536
    stf = rng.integers(0, 1 << 32, n)
    for counters in ((pcs, stf), (None, None)):
        got = bulk._imu_blocks(t, q, *counters, size)
        want = [
            binary.encode_imu_arrays(
                t[lo : lo + size],
                q[lo : lo + size],
                None if counters[0] is None else counters[0][lo : lo + size],
                None if counters[1] is None else counters[1][lo : lo + size],
            )
            for lo in range(0, n, size)
        ]
        assert got == want


@pytest.mark.parametrize(("n", "size"), [(100, 100), (250, 100), (30, 10), (5, 100)])
def test_wrench_blocks_are_binarys(n, size):
    rng = np.random.default_rng(n)
    t = 10**12 + np.arange(n) * 1_000_000
    counts = rng.integers(-32768, 32768, (n, 6))
    wrench = counts / 50.0
    wrench[n // 2, 4] = np.inf
    bits = rng.integers(0, 64, n)
    for c, w in ((counts, None), (counts, wrench), (None, wrench)):
        got = bulk._wrench_blocks(t, c, w, bits, size)
        want = [
            binary.encode_wrench_arrays(
                t[lo : lo + size],
                None if c is None else c[lo : lo + size],
                None if w is None else w[lo : lo + size],
                bits[lo : lo + size],
                None,
            )
            for lo in range(0, n, size)
        ]
        assert got == want


@pytest.mark.parametrize(("n", "size"), [(100, 50), (173, 50), (20, 50)])
def test_pose_blocks_are_binarys(n, size):
    rng = np.random.default_rng(n)
    t = 10**12 + np.arange(n) * 10_000_000 + 30_000_000
    counters = list(range(7, 7 + n))
    codes = (np.arange(n) * 10).tolist()
    ids = [1, 2, 3, 4, 5, 8, 9, 10, 11]
    joints = [(0x0102, 0x0201), (0x0802, 0x0901), (0x0902, 0x0A01)]
    positions = _smooth(rng, n, 27, 1.0).reshape(n, 9, 3)
    quaternions = _smooth(rng, n, 36, 1.0).reshape(n, 9, 4)
    angles = _smooth(rng, n, 9, 100.0).reshape(n, 3, 3)
    angles[: n // 5] = rng.normal(0.0, 50.0, (n // 5, 3, 3))
    positions[n - 1, 3, 1] = np.nan
    for jts, ang in ((joints, angles), ([], np.zeros((n, 0, 3)))):
        got = bulk._pose_blocks(t, counters, codes, ids, positions, quaternions, jts, ang, size)
        want = bulk.pose_blocks_one_by_one(t, counters, codes, ids, positions, quaternions, jts, ang, size)
        assert got == want


def test_both_orders_occur_in_the_blocks_tested():
    """The tests above see blocks coded with first and with second differences (the choice is compared)."""
    rng = np.random.default_rng(0)
    q = np.concatenate([rng.normal(size=(50, 4)), _smooth(rng, 50, 4, 1.0)])
    _, _, second = bulk._block_deltas(q, 2, 50, 7)
    assert second == [False, True]


def test_the_array_quantisation_is_binarys():
    rng = np.random.default_rng(3)
    x = np.concatenate(
        [
            rng.normal(0.0, 10.0, 5000),
            np.arange(-2000, 2000) / 2000.0 + 0.00005,  # halves in decimal, not in binary
            np.array([0.5, -0.5, 1.5, 2.5, 0.125, -0.375, 1e-9, -1e-9, 0.0, -0.0]),
            np.array([np.nan, np.inf, -np.inf, 1e300, -1e300]),
        ]
    )
    for decimals in (0, 3, 4, 5, 7):
        got, gone = bulk._quantize(x, decimals)
        assert got.tolist() == binary.quantize(x, decimals)
        np.testing.assert_array_equal(gone, got == binary.MISSING)
