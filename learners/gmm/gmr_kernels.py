"""Compiled kernel of GMR's batch prediction (numba, optional): only the components a bound cannot rule out.

`AVAILABLE` says whether numba is installed (and RHHI_NO_NUMBA is not 1); without it learners.gmm.gmr keeps
its numpy path, which gives the same conditional means up to floating-point rounding (tests compare both).
Compiled on first use and cached on disk next to this file (numba's cache).

What the kernel does instead of whitening every row against every component (the numpy path's (n, I+1) ×
(I+1, K·I) product), for rows in blocks of consecutive samples (a trial's trajectory):
- per block, the Mahalanobis distance d_k(x̄) of the block's mean x̄ to every component, and for each row
  the lower bound d_k(x) ≥ d_k(x̄) − ‖L_k⁻¹‖₂ ‖x − x̄‖ (triangle inequality in the component's metric);
- per row, the component nearest x̄ (or the one that carried the row before) in full: its log weight is
  the row's first `top`; any other component whose bound puts its log weight below top − 80 is skipped
  (GMR's NEGLIGIBLE_LOG_WEIGHT: it would change no digit of the mean); for the rest, the squared whitened
  coordinates are summed one by one (each term ≥ 0, so every partial sum is a lower bound) and the
  component is dropped as soon as a partial sum says the same;
- the regression A_k x + c_k only for the components kept, weighted as the numpy path weights them.
A row whose input is not finite, or so far from every component that its squared distances overflow, is
left to the numpy path (`status` ≠ 0).
"""

from __future__ import annotations

import importlib.util
import math
import os
from typing import Any

import numpy as np

# numba is the optional "fast" extra, imported on first use; RHHI_NO_NUMBA=1 forces the numpy path
AVAILABLE = os.environ.get("RHHI_NO_NUMBA") != "1" and importlib.util.find_spec("numba") is not None
BLOCK = 24  # rows per block of the bound (16–32 measured alike on trajectories; bench/README.md)
predict_rows: Any = None  # the compiled kernel once load() ran


def load() -> bool:
    """Compile (or load from numba's on-disk cache) the kernel; True when it is there."""
    global predict_rows
    if predict_rows is None and AVAILABLE:
        import numba

        predict_rows = numba.njit(cache=True, nogil=True, fastmath={"contract"})(_predict_rows_kernel)
    return predict_rows is not None


def operands(whiten: np.ndarray, whitened_mean: np.ndarray, regression: np.ndarray) -> tuple[np.ndarray, ...]:
    """The kernel's arrays from GMR's W_k = L_k⁻ᵀ (K, I, I), W_k μ_k (K, I) and A_k (K, O, I).

    Returns (rows (K, I(I+1)/2): the rows of L_k⁻¹ packed, lower triangle; cols (I(I+1)/2, K): the same
    component-minor; wmean_t (I, K); spectral (K,): ‖L_k⁻¹‖₂ with a margin; stack (K, I, I+O): [W_k, A_kᵀ]).
    """
    k, ni, _ = whiten.shape
    linv = np.swapaxes(whiten, -1, -2)  # L⁻¹, lower triangular
    lower = np.tril_indices(ni)
    rows = np.ascontiguousarray(linv[:, lower[0], lower[1]])
    cols = np.ascontiguousarray(rows.T)
    spectral = np.linalg.norm(linv, 2, axis=(1, 2)) * (1.0 + 1e-6)
    stack = np.ascontiguousarray(np.concatenate([whiten, np.swapaxes(regression, -1, -2)], axis=2))
    return rows, cols, np.ascontiguousarray(whitened_mean.T), spectral, stack


def _predict_rows_kernel(
    X: np.ndarray,
    block: int,
    negligible: float,
    rows: np.ndarray,
    cols: np.ndarray,
    wmean_t: np.ndarray,
    log_norm: np.ndarray,
    spectral: np.ndarray,
    stack: np.ndarray,
    offset: np.ndarray,
    out: np.ndarray,
    status: np.ndarray,
) -> int:
    """GMR conditional means of X (n, I) into out (n, O); status[r] = 1 where the row is left to the caller.

    rows, cols, wmean_t, spectral, stack: from `operands`; log_norm (K,): log π_k − ½ log|Σ_II,k|;
    offset (K, O): c_k. Returns the number of rows left to the caller.
    """
    n, ni = X.shape
    k = log_norm.shape[0]
    no = offset.shape[1]
    nw = ni + no
    centre = np.empty(ni)
    dc = np.empty(k)  # squared distance of the block's mean to each component, then its root (less a margin)
    tmp = np.empty(k)
    lw = np.empty(k)
    kept = np.zeros(k, dtype=np.bool_)
    acc = np.empty(nw)
    tc = np.empty(no)
    t = np.empty(no)
    res = np.empty(no)
    lim_w = 2.0 * -negligible  # in squared-distance units
    left = 0
    for a in range(0, n, block):
        e = min(a + block, n)
        # the block's mean over its finite rows
        for i in range(ni):
            centre[i] = 0.0
        m = 0
        for r in range(a, e):
            ok = True
            for i in range(ni):
                if not math.isfinite(X[r, i]):
                    ok = False
            status[r] = 0 if ok else 1
            if ok:
                m += 1
                for i in range(ni):
                    centre[i] += X[r, i]
        if m == 0:
            left += e - a
            continue
        for i in range(ni):
            centre[i] /= m
        # d_k(x̄)² for every component, vectorised over k: z_j = Σ_{i ≤ j} L⁻¹[j, i] x̄_i − (W μ)_j
        for kk in range(k):
            dc[kk] = 0.0
        p = 0
        for j in range(ni):
            for kk in range(k):
                tmp[kk] = -wmean_t[j, kk]
            for i in range(j + 1):
                xi = centre[i]
                for kk in range(k):
                    tmp[kk] += cols[p, kk] * xi
                p += 1
            for kk in range(k):
                dc[kk] += tmp[kk] * tmp[kk]
        cand = 0
        best = -np.inf
        for kk in range(k):
            v = log_norm[kk] - 0.5 * dc[kk]
            if v > best:
                best = v
                cand = kk
            dc[kk] = math.sqrt(dc[kk]) * (1.0 - 1e-9) if math.isfinite(dc[kk]) else 0.0
        for r in range(a, e):
            if status[r] != 0:
                left += 1
                continue
            x = X[r]
            dl = 0.0
            for i in range(ni):
                u = x[i] - centre[i]
                dl += u * u
            dl = math.sqrt(dl) * (1.0 + 1e-9)
            # the candidate in full, its regression in the same pass: [z + Wμ, A x] = x · [W, Aᵀ]
            for o in range(nw):
                acc[o] = 0.0
            for i in range(ni):
                xi = x[i]
                for o in range(nw):
                    acc[o] += xi * stack[cand, i, o]
            d2 = 0.0
            for j in range(ni):
                u = acc[j] - wmean_t[j, cand]
                d2 += u * u
            top = log_norm[cand] - 0.5 * d2
            if not math.isfinite(top):  # squared distances overflow: the numpy path's scaled weights
                status[r] = 1
                left += 1
                continue
            for o in range(no):
                tc[o] = acc[ni + o] + offset[cand, o]
            lw[cand] = top
            kept[cand] = True
            bad = False
            for kk in range(k):
                if kk == cand:
                    continue
                lim = 2.0 * (log_norm[kk] - top) + lim_w  # below top + negligible when d² > lim
                lb = dc[kk] - spectral[kk] * dl
                if lb > 0.0 and lb * lb > lim:
                    continue
                # partial sums of the squared whitened coordinates, stopped once beyond lim
                d2 = 0.0
                q = 0
                far = False
                for j in range(ni):
                    s = -wmean_t[j, kk]
                    for i in range(j + 1):
                        s += rows[kk, q + i] * x[i]
                    q += j + 1
                    d2 += s * s
                    if d2 > lim:
                        far = True
                        break
                if far:
                    continue
                v = log_norm[kk] - 0.5 * d2
                if not math.isfinite(v):  # NaN from overflowing terms: the numpy path's scaled weights
                    bad = True
                    break
                lw[kk] = v
                kept[kk] = True
                if v > top:
                    top = v
            if bad:
                for kk in range(k):
                    kept[kk] = False
                status[r] = 1
                left += 1
                continue
            den = 0.0
            for o in range(no):
                res[o] = 0.0
            nxt = cand
            for kk in range(k):
                if not kept[kk]:
                    continue
                kept[kk] = False
                if lw[kk] == top:
                    nxt = kk
                w = math.exp(lw[kk] - top)
                den += w
                if kk == cand:
                    for o in range(no):
                        res[o] += w * tc[o]
                    continue
                for o in range(no):
                    t[o] = offset[kk, o]
                for i in range(ni):
                    xi = x[i]
                    for o in range(no):
                        t[o] += xi * stack[kk, i, ni + o]
                for o in range(no):
                    res[o] += w * t[o]
            for o in range(no):
                out[r, o] = res[o] / den
            cand = nxt  # the next row most likely belongs to the same component
    return left


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel now and run it once on a one-component model."""
    if not load():
        return
    one = np.ones((1, 1))
    X = np.zeros((2, 1))
    predict_rows(
        X, BLOCK, -80.0, one, one, np.zeros((1, 1)), np.zeros(1), np.ones(1), np.ones((1, 1, 2)),
        np.zeros((1, 1)), np.empty((2, 1)), np.zeros(2, dtype=np.int8),
    )  # fmt: skip
