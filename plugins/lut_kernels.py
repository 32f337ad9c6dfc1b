"""Compiled kernels of the LUT's on-line search (numba, optional): one call per step instead of ~15 numpy calls.

`AVAILABLE` says whether numba is installed; without it plugins.lut keeps its numpy path, which gives the same
index (the kernels compute the same squared distances, summed in the same order as `sqdist` here, which the
batch search then also uses). Compiled on first use and cached on disk next to this file (numba's cache);
`warm_up()` triggers that compilation so a model load, not the first 100 Hz tick, pays for it.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Any

import numpy as np

# numba is an optional extra ("fast"), imported on first use (it costs ~0.5 s); RHHI_NO_NUMBA=1 forces the
# numpy path (tests compare both)
AVAILABLE = os.environ.get("RHHI_NO_NUMBA") != "1" and importlib.util.find_spec("numba") is not None
nearest_kernel: Any = None  # the compiled _nearest_kernel once load() ran
_sqdist_compiled: Any = None


def load() -> Any:
    """Compile (or load from numba's on-disk cache) both kernels; the nearest-sample kernel (None without numba)."""
    global nearest_kernel, _sqdist_compiled
    if nearest_kernel is None and AVAILABLE:
        import numba

        _sqdist_compiled = numba.njit(cache=True, nogil=True)(_sqdist_kernel)
        nearest_kernel = numba.njit(cache=True, nogil=True)(_nearest_kernel)
    return nearest_kernel


def _nearest_kernel(
    x: np.ndarray,
    hint: int,
    slack: float,
    far: float,
    data: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    groups: np.ndarray,
    group_centres: np.ndarray,
    group_radii: np.ndarray,
    blocks_t: np.ndarray,
    slot_index: np.ndarray,
    d: np.ndarray,
) -> int:
    """plugins.lut.NearestSample._nearest_centred for the centred query x (F,): the stored index, or −1 when
    the query or the stored samples are too large for squared distances (the caller's scaled scan then).

    data (M, F): the centred stored samples; centres (nb, F) and radii (nb,): the blocks'; groups (ng + 1,):
    the first block of each group of consecutive blocks, group_centres (ng, F) and group_radii (ng,) a ball
    holding each group's blocks; blocks_t (nb, F, B): the members, transposed (padding +inf); d (B,) scratch.

    The upper bound U is the distance to the hint (for hint < 0, to the first member of the group with the
    nearest centre). A group, then a block, is searched only when |x − c|² ≤ (U + r)² (with a relative
    slack of `slack` for rounding), i.e. when it may hold a sample as near as U; members are compared in
    block then slot order and the first minimum wins, so the answer is the numpy path's whatever the hint.
    Each squared distance to a member is summed over the features in order, as `sqdist`.
    """
    f = x.shape[0]
    ng = group_radii.shape[0]
    bs = blocks_t.shape[2]
    xn = 0.0
    for k in range(f):
        xn += x[k] * x[k]
    if not xn <= far:
        return -1
    if hint < 0:
        low = np.inf
        g_low = 0
        for g in range(ng):
            v = 0.0
            for k in range(f):
                t = group_centres[g, k] - x[k]
                v += t * t
            if v < low:
                low = v
                g_low = g
        hint = slot_index[groups[g_low] * bs]
    u2 = 0.0
    for k in range(f):
        t = data[hint, k] - x[k]
        u2 += t * t
    if not u2 <= far:
        return -1
    u = np.sqrt(u2) * (1.0 + slack) + 1e-300
    grow = 1.0 + 4.0 * slack
    best = np.inf
    best_b = -1
    best_j = -1
    for g in range(ng):
        v = 0.0
        for k in range(f):
            t = group_centres[g, k] - x[k]
            v += t * t
        reach = u + group_radii[g]
        if v > reach * reach * grow:
            continue
        for b in range(groups[g], groups[g + 1]):
            v = 0.0
            for k in range(f):
                t = centres[b, k] - x[k]
                v += t * t
            reach = u + radii[b]
            if v > reach * reach * grow:
                continue
            for j in range(bs):
                d[j] = 0.0
            for k in range(f):
                xk = x[k]
                for j in range(bs):
                    t = blocks_t[b, k, j] - xk
                    d[j] += t * t
            for j in range(bs):
                if d[j] < best:
                    best = d[j]
                    best_b = b
                    best_j = j
    if best_b < 0 or not best <= far:
        return -1
    return slot_index[best_b * bs + best_j]


def _sqdist_kernel(diff: np.ndarray) -> np.ndarray:
    n, bs, f = diff.shape
    out = np.zeros((n, bs))
    for i in range(n):
        for k in range(f):
            for j in range(bs):
                t = diff[i, j, k]
                out[i, j] += t * t
    return out


def sqdist(diff: np.ndarray) -> np.ndarray:
    """Squared norms (n, B) of differences (n, B, F), summed over F in order (the kernels' formula)."""
    if AVAILABLE:
        if _sqdist_compiled is None:
            load()
        return _sqdist_compiled(np.ascontiguousarray(diff))
    return np.einsum("ijk,ijk->ij", diff, diff)


def warm_up() -> None:
    """Compile (or load from numba's cache) both kernels now and run them once."""
    if load() is None:
        return
    blocks = np.zeros((1, 3, 2))
    one, row = np.ones(1), np.zeros((1, 3))
    groups, slots = np.array([0, 1], dtype=np.intp), np.zeros(2, dtype=np.intp)
    nearest_kernel(
        np.zeros(3), -1, 1e-10, 1e300, np.zeros((2, 3)), row, one, groups, row, one, blocks, slots, np.empty(2)
    )
    sqdist(blocks.transpose(0, 2, 1))
