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
step_kernel: Any = None  # the compiled _step_kernel (one call per on-line step)
_sqdist_compiled: Any = None
_nearest: Any = None  # what _step_kernel calls: the compiled _nearest_kernel (bound before it compiles)


def load() -> Any:
    """Compile (or load from numba's on-disk cache) the kernels; the nearest-sample kernel (None without numba)."""
    global nearest_kernel, step_kernel, _sqdist_compiled, _nearest
    if nearest_kernel is None and AVAILABLE:
        import numba

        _sqdist_compiled = numba.njit(cache=True, nogil=True)(_sqdist_kernel)
        _nearest = numba.njit(cache=True, nogil=True)(_nearest_kernel)
        step_kernel = numba.njit(cache=True, nogil=True)(_step_kernel)
        nearest_kernel = _nearest
    return nearest_kernel


def pack_index(
    data: np.ndarray,
    centres_g: np.ndarray,
    radii_g: np.ndarray,
    groups: np.ndarray,
    group_centres_t: np.ndarray,
    group_radii: np.ndarray,
    blocks_t: np.ndarray,
    slot_index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The search's operands (as `_nearest_kernel` takes them) in one float64 and one intp array.

    A numba call costs ~0.1 µs per array argument: the on-line step passes two instead of eight.
    ints = [M, F, nb, ng, B, G, groups (ng + 1), slot_index (nb·B)]; floats = the float arrays raveled in order.
    """
    m, f = data.shape
    nb, _, bs = blocks_t.shape
    ng, _, gs = centres_g.shape
    ints = np.concatenate([np.array([m, f, nb, ng, bs, gs]), groups, slot_index]).astype(np.intp)
    parts = (data, centres_g, radii_g, group_centres_t, group_radii, blocks_t)
    floats = np.concatenate([np.asarray(a, dtype=np.float64).ravel() for a in parts])
    return floats, ints


def unpack_index(floats: np.ndarray, ints: np.ndarray) -> tuple[np.ndarray, ...]:
    """Views of `pack_index`'s arrays: the operands of `_nearest_kernel` in its order."""
    m, f, nb, ng, bs, gs = (int(v) for v in ints[:6])
    shapes = [(m, f), (ng, f, gs), (ng, gs), (f, ng), (ng,), (nb, f, bs)]
    cuts = np.cumsum([0] + [int(np.prod(shape)) for shape in shapes])
    data, centres_g, radii_g, g_centres_t, g_radii, blocks_t = (
        floats[a:b].reshape(shape) for a, b, shape in zip(cuts[:-1], cuts[1:], shapes, strict=True)
    )
    groups = ints[6 : 6 + ng + 1]
    slots = ints[6 + ng + 1 : 6 + ng + 1 + nb * bs]
    return data, centres_g, radii_g, groups, g_centres_t, g_radii, blocks_t, slots


def _nearest_kernel(
    x: np.ndarray,
    hint: int,
    slack: float,
    far: float,
    data: np.ndarray,
    centres_g: np.ndarray,
    radii_g: np.ndarray,
    groups: np.ndarray,
    group_centres_t: np.ndarray,
    group_radii: np.ndarray,
    blocks_t: np.ndarray,
    slot_index: np.ndarray,
    d: np.ndarray,
) -> int:
    """plugins.lut.NearestSample._nearest_centred for the centred query x (F,): the stored index, or −1 when
    the query or the stored samples are too large for squared distances (the caller's scaled scan then).

    data (M, F): the centred stored samples; groups (ng + 1,): the first block of each group of G consecutive
    blocks; centres_g (ng, F, G) and radii_g (ng, G): the blocks' centres and radii by group (padding +inf
    and 0); group_centres_t (F, ng) and group_radii (ng,): a ball holding each group's blocks; blocks_t
    (nb, F, B): the members, transposed (padding +inf); d (B,) scratch. The distances to the group and block
    centres are summed over the features for all groups (all blocks of a group) at once, which the compiler
    vectorises; a sum per centre would be a chain of dependent additions.

    The upper bound U is the distance to the hint (for hint < 0, to the first member of the group with the
    nearest centre). A group, then a block, is searched only when |x − c|² ≤ (U + r)² (with a relative
    slack of `slack` for rounding), i.e. when it may hold a sample as near as U; members are compared in
    block then slot order and the first minimum wins, so the answer is the numpy path's whatever the hint.
    Each squared distance to a member is summed over the features in order, as `sqdist`.
    """
    f = x.shape[0]
    ng = group_radii.shape[0]
    gs = radii_g.shape[1]
    bs = blocks_t.shape[2]
    xn = 0.0
    for k in range(f):
        xn += x[k] * x[k]
    if not xn <= far:
        return -1
    vg = np.zeros(ng)
    for k in range(f):
        xk = x[k]
        for g in range(ng):
            t = group_centres_t[k, g] - xk
            vg[g] += t * t
    if hint < 0:
        low = np.inf
        g_low = 0
        for g in range(ng):
            if vg[g] < low:
                low = vg[g]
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
    vb = np.empty(gs)
    for g in range(ng):
        reach = u + group_radii[g]
        if vg[g] > reach * reach * grow:
            continue
        for j in range(gs):
            vb[j] = 0.0
        for k in range(f):
            xk = x[k]
            for j in range(gs):
                t = centres_g[g, k, j] - xk
                vb[j] += t * t
        for b in range(groups[g], groups[g + 1]):
            jb = b - groups[g]
            reach = u + radii_g[g, jb]
            if vb[jb] > reach * reach * grow:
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


def _step_kernel(
    q: np.ndarray,
    qdot: np.ndarray,
    hint: int,
    slack: float,
    far: float,
    floats: np.ndarray,
    ints: np.ndarray,
    torques: np.ndarray,
    ss: np.ndarray,
    state: np.ndarray,
    y: np.ndarray,
) -> int:
    """One on-line LUT step (plugins.lut.LutReproducer.step) in one call: centre (and scale) the query, find
    the nearest stored sample, run the filter's state update, write τ̂ into y. Returns the stored index, or
    −1 (nothing updated) when the search needs the numpy path's handling (not finite, or too large).

    floats, ints: `pack_index`; torques (M, D); ss (S, S): the filter as one state update; state: [1/scale
    (F), centre (F), x (F), scratch (B), v (S·D), w (S·D)] with v = [u; z] the filter's state after the last
    step, as LutReproducer keeps it.
    """
    m, f, nb, ng, bs, gs = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
    groups = ints[6 : 6 + ng + 1]
    slots = ints[6 + ng + 1 : 6 + ng + 1 + nb * bs]
    o = 0
    data = floats[o : o + m * f].reshape((m, f))
    o += m * f
    centres_g = floats[o : o + ng * f * gs].reshape((ng, f, gs))
    o += ng * f * gs
    radii_g = floats[o : o + ng * gs].reshape((ng, gs))
    o += ng * gs
    g_centres_t = floats[o : o + f * ng].reshape((f, ng))
    o += f * ng
    g_radii = floats[o : o + ng]
    o += ng
    blocks_t = floats[o : o + nb * f * bs].reshape((nb, f, bs))
    nq = q.shape[0]
    inv = state[:f]
    centre = state[f : 2 * f]
    x = state[2 * f : 3 * f]
    d = state[3 * f : 3 * f + bs]
    ns, nd = ss.shape[0], torques.shape[1]
    v = state[3 * f + bs : 3 * f + bs + ns * nd].reshape((ns, nd))
    w = state[3 * f + bs + ns * nd : 3 * f + bs + 2 * ns * nd].reshape((ns, nd))
    for k in range(nq):
        x[k] = q[k] * inv[k] - centre[k]
    for k in range(f - nq):
        x[nq + k] = qdot[k] * inv[nq + k] - centre[nq + k]
    i = _nearest(x, hint, slack, far, data, centres_g, radii_g, groups, g_centres_t, g_radii, blocks_t, slots, d)
    if i < 0:
        return i
    for c in range(nd):
        v[0, c] = torques[i, c]
    for r in range(ns):
        for c in range(nd):
            s = 0.0
            for t in range(ns):
                s += ss[r, t] * v[t, c]
            w[r, c] = s
    for r in range(ns):
        for c in range(nd):
            v[r, c] = w[r, c]
    for c in range(nd):
        y[c] = w[0, c]
    return i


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
    """Compile (or load from numba's cache) the kernels now and run them once."""
    if load() is None:
        return
    blocks = np.zeros((1, 3, 2))
    groups, slots = np.array([0, 1], dtype=np.intp), np.zeros(2, dtype=np.intp)
    operands = (np.zeros((2, 3)), np.zeros((1, 3, 1)), np.ones((1, 1)), groups, np.zeros((3, 1)), np.ones(1))
    operands += (blocks, slots)
    nearest_kernel(np.zeros(3), -1, 1e-10, 1e300, *operands, np.empty(2))
    sqdist(blocks.transpose(0, 2, 1))
    floats, ints = pack_index(*operands)
    state = np.zeros(3 * 3 + 2 + 2 * 2 * 3)
    state[:3] = 1.0
    step_kernel(
        np.zeros(2), np.zeros(1), -1, 1e-10, 1e300, floats, ints, np.zeros((2, 3)), np.eye(2), state, np.empty(3)
    )
