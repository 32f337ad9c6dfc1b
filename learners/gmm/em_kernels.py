"""Compiled kernels of the EM pass (numba, optional): the sparse fused E/M pass and the batched precisions.

`AVAILABLE` says whether numba is installed (and RHHI_NO_NUMBA is not 1); without it learners.gmm.em keeps
its numpy path, which computes the same numbers up to floating-point rounding (tests compare both). Compiled
on first use and cached on disk next to this file (numba's cache). What they replace, per EM iteration:
- `sparse_pass`: the dense products of every sample with every component (E-step) and of the
  responsibilities with the second moments (M statistics) by a pass over sub-blocks of consecutive rows
  that computes only the log-densities a bound lets reach exp(CLIP) of the row's largest — those the
  numpy path would flush to zero are skipped — and accumulates the statistics of the non-zero ones;
- `precisions`: a batched LU solve against the identity per frame covariance (numpy has no batched
  triangular inverse) by a Cholesky factor and its triangular inverse in one loop.
"""

from __future__ import annotations

import importlib.util
import math
import os
from typing import Any

import numpy as np

# numba is the optional "fast" extra, imported on first use; RHHI_NO_NUMBA=1 forces the numpy path
AVAILABLE = os.environ.get("RHHI_NO_NUMBA") != "1" and importlib.util.find_spec("numba") is not None
FLUSH = 1e-300  # responsibilities below this are set to 0 (subnormal numbers slow BLAS down tenfold)
CLIP = -700.0  # exp(CLIP) / norm < FLUSH for every norm ≥ 1: such entries need no exponential
sparse_pass: Any = None  # the compiled kernels once load() ran
precisions: Any = None


def load() -> bool:
    """Compile (or load from numba's on-disk cache) the kernels; True when they are there."""
    global precisions, sparse_pass
    if sparse_pass is None and AVAILABLE:
        import numba

        precisions = numba.njit(cache=True, nogil=True, fastmath={"contract", "reassoc"})(_precisions_kernel)
        sparse_pass = numba.njit(cache=True, nogil=True, fastmath={"contract", "reassoc"})(_sparse_pass_kernel)
    return sparse_pass is not None


def _precisions_kernel(covs: np.ndarray, prec: np.ndarray, logdet: np.ndarray) -> int:
    """For covs (M, F, F): prec[m] = covs[m]⁻¹ and logdet[m] = log det covs[m] through the Cholesky factor
    L (covs = L Lᵀ, prec = L⁻ᵀ L⁻¹). Returns −1, or the index of the first matrix that is not positive
    definite."""
    nm, f, _ = covs.shape
    lo = np.empty((f, f))
    it = np.zeros((f, f))
    for m in range(nm):
        c = covs[m]
        ld = 0.0
        for j in range(f):
            s = c[j, j]
            for t in range(j):
                s -= lo[j, t] * lo[j, t]
            if not s > 0.0:
                return m
            d = math.sqrt(s)
            lo[j, j] = d
            ld += math.log(d)
            for i in range(j + 1, f):
                s = c[i, j]
                for t in range(j):
                    s -= lo[i, t] * lo[j, t]
                lo[i, j] = s / d
        logdet[m] = 2.0 * ld
        # it = L⁻ᵀ (upper triangular; row j of it is column j of L⁻¹), by forward substitution
        for j in range(f):
            it[j, j] = 1.0 / lo[j, j]
            for i in range(j + 1, f):
                s = 0.0
                for t in range(j, i):
                    s -= lo[i, t] * it[j, t]
                it[j, i] = s / lo[i, i]
        # prec = L⁻ᵀ L⁻¹, symmetric: prec[a, b] = Σ_{t ≥ max(a, b)} L⁻¹[t, a] L⁻¹[t, b]
        p = prec[m]
        for a in range(f):
            for b in range(a + 1):
                s = 0.0
                for t in range(a, f):
                    s += it[a, t] * it[b, t]
                p[a, b] = s
                p[b, a] = s
    return -1


def _sparse_pass_kernel(
    aug: np.ndarray,
    w: np.ndarray,
    sb_lo: np.ndarray,
    sb_seg: np.ndarray,
    upper: np.ndarray,
    anchor: np.ndarray,
    so: np.ndarray,
    nks: np.ndarray,
    g: np.ndarray,
) -> float:
    """The fused E-step and M statistics over sub-blocks, computing only the log-densities that can matter.

    aug (N, T'): SecondMoments.aug; w (S, K, T'): the pass weights (−2 log-density = aug_i · w_sk);
    sub-block b holds rows sb_lo[b] .. sb_lo[b + 1] − 1 of segment sb_seg[b]; upper (nb, K): an upper
    bound of log π_k N(x_i) over the sub-block's rows (with a margin for rounding); anchor (nb,): the
    component with the largest log-density at the sub-block's centre.
    Per row, the anchor's exact log-density L_i bounds the row's largest from below; component k is
    computed only when upper[b, k] ≥ min_i L_i + CLIP, every other one has a responsibility below
    exp(CLIP) and would be flushed to 0 (its term in the row's normaliser changes no digit). Adds
    Σ h_ik [upper(x_i x_iᵀ), x_i] to so (K, T + F), Σ_{i∈s} h_ik to nks (S, K) and Σ_{i∈s} h_ik x_i to
    g (S, K, F); returns the
    log-likelihood Σ_i log Σ_k exp(−q_ik / 2).
    """
    nb = sb_seg.shape[0]
    k_all = w.shape[1]
    tp = w.shape[2]
    tf = so.shape[1]
    f = g.shape[2]
    t0 = tf - f
    total = 0.0
    cand = np.empty(k_all, dtype=np.int64)
    rows = sb_lo[nb] - sb_lo[0]
    qa = np.empty(rows if rows < 4096 else 4096)
    qv = np.empty(k_all)
    for b in range(nb):
        lo = sb_lo[b]
        hi = sb_lo[b + 1]
        s = sb_seg[b]
        ka = anchor[b]
        wa = w[s, ka]
        # the anchor's exact log-density on every row: the lower bound of each row's largest
        low = np.inf
        for i in range(lo, hi):
            acc = 0.0
            xi = aug[i]
            for t in range(tp):
                acc += wa[t] * xi[t]
            v = -0.5 * acc
            qa[i - lo] = v
            if v < low:
                low = v
        nc = 0
        for k in range(k_all):
            if k == ka or upper[b, k] >= low + CLIP:
                cand[nc] = k
                nc += 1
        for i in range(lo, hi):
            xi = aug[i]
            m = -np.inf
            for c in range(nc):
                k = cand[c]
                if k == ka:
                    v = qa[i - lo]
                else:
                    wk = w[s, k]
                    acc = 0.0
                    for t in range(tp):
                        acc += wk[t] * xi[t]
                    v = -0.5 * acc
                qv[c] = v
                if v > m:
                    m = v
            z = 0.0
            for c in range(nc):
                d = qv[c] - m
                if d < CLIP:
                    qv[c] = 0.0
                else:
                    e = math.exp(d)
                    qv[c] = e
                    z += e
            total += math.log(z) + m
            for c in range(nc):
                h = qv[c] / z
                if h < FLUSH:
                    continue
                k = cand[c]
                nks[s, k] += h
                sk = so[k]
                for t in range(tf):
                    sk[t] += h * xi[t]
                gk = g[s, k]
                for t in range(f):
                    gk[t] += h * xi[t0 + t]
    return total
