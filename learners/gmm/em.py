"""The EM core, plain and task-parameterised: second moments, fused E/M passes, k-means++ seeding.

Works on arrays and returns the fitted parameters; the model classes (learners.gmm.models) use it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from learners.gmm import em_kernels
from learners.gmm.data import ShiftedData
from learners.gmm.gaussians import CHUNK_ROWS, LOG_2PI, TINY, GMMError, cholesky, logsumexp_rows

# the compiled kernels (numba, the optional "fast" extra) when installed; set False to force the numpy path
use_kernels = em_kernels.AVAILABLE
SUB_ROWS = 16  # rows per sub-block of the compiled pass's bounds
BOUND_MARGIN = 30.0  # log-density units added to the bounds against rounding (and 1e-6 of their size)


class SecondMoments:
    """Per-fit precomputations: centred data, its second moments, segment offsets in centred coordinates."""

    def __init__(self, d: ShiftedData) -> None:
        self.src = d
        self.center = d.data.mean(axis=0)
        self.x = d.data - self.center  # (N, F)
        n, f = self.x.shape
        self.n, self.f = n, f
        self.iu = np.triu_indices(f)
        self.t = self.iu[0].size
        self._aug: np.ndarray | None = None
        self._sub: tuple[np.ndarray, ...] | None = None
        self.offsets = d.offsets - self.center  # frame p: x − offsets'
        self.starts, self.lengths = d.starts, d.lengths
        self.n_seg = d.lengths.size
        # weights turning a symmetric matrix's upper triangle into xᵀ M x contributions
        self.tri_w = np.where(self.iu[0] == self.iu[1], 1.0, 2.0)
        self.seg_index = None if self.n_seg <= 64 else np.repeat(np.arange(self.n_seg), self.lengths)
        # chunks of rows for the fused EM pass, each with the segment pieces it holds
        ends = self.starts + self.lengths
        self.chunks: list[tuple[int, int, list[tuple[int, int, int]]]] = []
        for a in range(0, n, CHUNK_ROWS):
            b = min(a + CHUNK_ROWS, n)
            first = int(np.searchsorted(ends, a, side="right"))
            pieces = []
            s = first
            while s < self.n_seg and self.starts[s] < b:
                pieces.append((s, max(int(self.starts[s]), a) - a, min(int(ends[s]), b) - a))
                s += 1
            self.chunks.append((a, b, pieces))
        self.fused = sum(len(c[2]) for c in self.chunks) <= 4 * len(self.chunks)

    @property
    def aug(self) -> np.ndarray:
        """[upper(x_i x_iᵀ), x_i, 1] (N, T + F + 1) with T = F(F+1)/2, computed once per fit on first use.

        One product with it gives a block's quadratic, linear and constant terms (E-step) and its
        second and first moments (M statistics) at once."""
        if self._aug is None:
            n, f, t = self.n, self.f, self.t
            xt = np.ascontiguousarray(self.x.T)  # row gathers of the transpose are contiguous copies
            aug_t = np.empty((t + f + 1, n))
            np.multiply(xt[self.iu[0]], xt[self.iu[1]], out=aug_t[:t])
            aug_t[t : t + f] = xt
            aug_t[t + f] = 1.0
            self._aug = np.ascontiguousarray(aug_t.T)
        return self._aug

    @property
    def subblocks(self) -> tuple[np.ndarray, ...]:
        """Runs of SUB_ROWS consecutive rows of one segment, for the bounds of the compiled pass: first rows
        (nb + 1,), segments (nb,), centres as aug rows (nb, T + F + 1), scatter upper(Σ (x − x̄)(x − x̄)ᵀ) (nb, T)."""
        if self._sub is None:
            lo = np.concatenate(
                [np.arange(a, a + m, SUB_ROWS) for a, m in zip(self.starts, self.lengths, strict=True)] + [[self.n]]
            ).astype(np.int64)
            seg = np.repeat(np.arange(self.n_seg), [len(range(0, m, SUB_ROWS)) for m in self.lengths]).astype(np.int64)
            counts = np.diff(lo).astype(np.float64)
            centre = np.add.reduceat(self.x, lo[:-1], axis=0) / counts[:, None]
            dev = self.x - np.repeat(centre, np.diff(lo), axis=0)
            scatter = np.add.reduceat(dev[:, self.iu[0]] * dev[:, self.iu[1]], lo[:-1], axis=0)
            caug = np.concatenate(
                [centre[:, self.iu[0]] * centre[:, self.iu[1]], centre, np.ones((lo.size - 1, 1))], axis=1
            )
            self._sub = (lo, seg, np.ascontiguousarray(caug), np.ascontiguousarray(scatter))
        return self._sub

    @property
    def outer(self) -> np.ndarray:
        """Second moments upper(x_i x_iᵀ) (N, F(F+1)/2): a view of `aug`."""
        return self.aug[:, : self.t]

    def unpack(self, flat: np.ndarray) -> np.ndarray:
        """(..., F(F+1)/2) upper triangles -> (..., F, F) symmetric."""
        out = np.zeros(flat.shape[:-1] + (self.f, self.f))
        out[..., self.iu[0], self.iu[1]] = flat
        out[..., self.iu[1], self.iu[0]] = flat
        return out

    def segment_sums(self, h: np.ndarray) -> np.ndarray:
        """Σ_{i∈s} h_i for h (N, ...) -> (S, ...)."""
        return np.add.reduceat(h, self.starts, axis=0)

    def segment_moments(self, h: np.ndarray) -> np.ndarray:
        """G_sk = Σ_{i∈s} h_ik x_i -> (S, K, F)."""
        if self.seg_index is None:
            pairs = zip(self.starts, self.lengths, strict=True)
            return np.stack([h[a : a + m].T @ self.x[a : a + m] for a, m in pairs])
        return np.add.reduceat(h[:, :, None] * self.x[:, None, :], self.starts, axis=0)


def _precisions(covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Precisions and log-determinants of covariances (..., F, F)."""
    if use_kernels and em_kernels.load():
        f = covs.shape[-1]
        flat = np.ascontiguousarray(covs.reshape(-1, f, f))
        prec = np.empty_like(flat)
        logdet = np.empty(flat.shape[0])
        if em_kernels.precisions(flat, prec, logdet) >= 0 or not np.all(np.isfinite(logdet)):
            raise GMMError("EM: covariance is not positive definite; raise reg_covar")
        return prec.reshape(covs.shape), logdet.reshape(covs.shape[:-2])
    chol = cholesky(covs, "EM")
    eye = np.broadcast_to(np.eye(covs.shape[-1]), covs.shape)
    inv = np.linalg.solve(chol, eye)
    prec = np.swapaxes(inv, -1, -2) @ inv
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=-1)
    return prec, logdet


def e_step_logprob(st: SecondMoments, priors: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """log π_k + Σ_p log N(x_i − b_sp | μ_kp, Σ_kp) -> (N, K). means (K, P, F), covs (K, P, F, F).

    Σ_p (x − a_kp)ᵀ Λ_kp (x − a_kp) = xᵀ Λ_k x − 2 xᵀ η_ks + κ_ks with a_ksp = μ_kp + b_sp,
    Λ_k = Σ_p Λ_kp, η_ks = Σ_p Λ_kp a_ksp, κ_ks = Σ_p a_ksp ᵀ Λ_kp a_ksp.
    """
    k, p, f = means.shape
    prec, logdet = _precisions(covs)  # (K, P, F, F), (K, P)
    const = np.log(np.maximum(priors, 1e-300)) - 0.5 * (p * f * LOG_2PI + logdet.sum(axis=1))  # (K,)
    lam = prec.sum(axis=1)  # (K, F, F)
    a = means[:, None, :, :] + st.offsets[None]  # (K, S, P, F)
    la = np.einsum("kpfg,kspg->kspf", prec, a)  # Λ_kp a_ksp
    eta = la.sum(axis=2)  # (K, S, F)
    kappa = np.einsum("kspf,kspf->ks", a, la)  # (K, S)
    quad = st.outer @ (lam[:, st.iu[0], st.iu[1]] * st.tri_w).T  # (N, K)
    if st.seg_index is None:
        lin = np.empty_like(quad)
        for s, (a0, m) in enumerate(zip(st.starts, st.lengths, strict=True)):
            lin[a0 : a0 + m] = st.x[a0 : a0 + m] @ (-2.0 * eta[:, s].T)
            lin[a0 : a0 + m] += kappa[:, s]
    else:
        lin = -2.0 * np.einsum("nf,knf->nk", st.x, eta[:, st.seg_index]) + kappa[:, st.seg_index].T
    quad += lin
    quad *= -0.5
    quad += const
    return quad


def _suff_stats(st: SecondMoments, h: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sufficient statistics of responsibilities h (N, K): Σh, Σhx, Σh upper(xxᵀ), per-segment Σh, Σhx."""
    if not st.fused:
        return (h.sum(axis=0), h.T @ st.x, h.T @ st.outer, st.segment_sums(h), st.segment_moments(h))
    acc = _Accumulator(st, h.shape[1])
    aug = st.aug
    for a, b, pieces in st.chunks:
        ht = h[a:b].T
        acc.add(ht, ht.sum(axis=1), aug[a:b], pieces)
    return acc.result()


class _Accumulator:
    def __init__(self, st: SecondMoments, k: int) -> None:
        self.t, self.f = st.t, st.f
        self.nk = np.zeros(k)
        self.sx = np.zeros((k, st.f))
        self.so = np.zeros((k, st.t))
        self.nks = np.zeros((st.n_seg, k))
        self.g = np.zeros((st.n_seg, k, st.f))

    def add(self, h: np.ndarray, hs: np.ndarray, aug: np.ndarray, pieces: list[tuple[int, int, int]]) -> None:
        """A block's responsibilities h (K, n) with row sums hs (K,), its rows of SecondMoments.aug."""
        t, tf = self.t, self.t + self.f
        self.nk += hs
        if len(pieces) == 1:
            # a block of consecutive samples lies near few components (2-4 of 10 on trajectories): the others'
            # responsibilities are exactly 0 here (flushed below 1e-300), so their products are skipped
            active = np.flatnonzero(hs > 0.0)
            s = pieces[0][0]
            self.nks[s] += hs
            if active.size == hs.size:
                r = h @ aug[:, :tf]  # (K, T + F): Σ h upper(xxᵀ), Σ h x
                self.so += r[:, :t]
                self.sx += r[:, t:]
                self.g[s] += r[:, t:]
            elif active.size:
                r = h[active] @ aug[:, :tf]
                self.so[active] += r[:, :t]
                self.sx[active] += r[:, t:]
                self.g[s, active] += r[:, t:]
            return
        for s, r0, r1 in pieces:
            hp = h[:, r0:r1]
            hps = hp.sum(axis=1)
            active = np.flatnonzero(hps > 0.0)
            self.nks[s] += hps
            if active.size:
                r = hp[active] @ aug[r0:r1, :tf]
                self.so[active] += r[:, :t]
                self.sx[active] += r[:, t:]
                self.g[s, active] += r[:, t:]

    def result(self) -> tuple[np.ndarray, ...]:
        return self.nk, self.sx, self.so, self.nks, self.g


def m_step(st: SecondMoments, h: np.ndarray, reg_covar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Priors (K,), frame means (K, P, F), frame covariances (K, P, F, F) from responsibilities h (N, K)."""
    return m_step_from(st, _suff_stats(st, h), reg_covar)


def m_step_from(
    st: SecondMoments, stats: tuple[np.ndarray, ...], reg_covar: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The M-step from sufficient statistics (see _suff_stats)."""
    nk_raw, sx, so, nks, g = stats
    nk = nk_raw + TINY  # (K,)
    m = sx / nk[:, None]  # (K, F) centred global means
    second = st.unpack(so / nk[:, None])  # (K, F, F)
    scatter = second - m[:, :, None] * m[:, None, :]
    w = (nks / nk[None]).T  # (K, S)
    k, p, f = w.shape[0], st.offsets.shape[1], st.f
    bbar = (w @ st.offsets.reshape(st.n_seg, p * f)).reshape(k, p, f)  # (K, P, F)
    means = m[:, None, :] - bbar  # frame p coordinates: x − b
    if st.n_seg > 1:  # one segment: every frame is the same shift, no correction
        dev = g.transpose(1, 0, 2) - nks.T[:, :, None] * m[:, None, :]  # D_ks (K, S, F)
        c = st.offsets[None] - bbar[:, None]  # (K, S, P, F)
        # cross_kp = Σ_s D_ks c_kspᵀ / n_k, spread_kp = Σ_s w_ks c_ksp c_kspᵀ: batched matrix products
        ct = c.transpose(0, 2, 1, 3)  # (K, P, S, F)
        cross = (np.swapaxes(dev, -1, -2)[:, None] @ ct) / nk[:, None, None, None]
        spread = np.swapaxes(w[:, None, :, None] * ct, -1, -2) @ ct
        covs = scatter[:, None] - cross - np.swapaxes(cross, -1, -2) + spread
    else:
        covs = np.repeat(scatter[:, None], st.offsets.shape[1], axis=1)
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    idx = np.arange(st.f)
    covs[..., idx, idx] += reg_covar
    priors = nk / nk.sum()
    # frame coordinates need no un-centring: x_raw − b_raw = (x_raw − c) − (b_raw − c)
    return priors, means, covs


def _pass_weights(
    st: SecondMoments, priors: np.ndarray, means: np.ndarray, covs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per segment s the (K, T + F + 1) weights W_s with aug_i · W_sk = −2 log(π_k Π_p N(x_i − b_sp | μ_kp, Σ_kp)).

    Σ_p (x − a_kp)ᵀ Λ_kp (x − a_kp) = xᵀ Λ_k x − 2 xᵀ η_ks + κ_ks with a_ksp = μ_kp + b_sp,
    Λ_k = Σ_p Λ_kp, η_ks = Σ_p Λ_kp a_ksp, κ_ks = Σ_p a_ksp ᵀ Λ_kp a_ksp (the log constants folded in).
    """
    k, p, f = means.shape
    t = st.t
    prec, logdet = _precisions(covs)  # (K, P, F, F), (K, P)
    const = np.log(np.maximum(priors, 1e-300)) - 0.5 * (p * f * LOG_2PI + logdet.sum(axis=1))  # (K,)
    lam = prec.sum(axis=1)  # (K, F, F)
    a = means[:, :, None, :] + st.offsets.transpose(1, 0, 2)[None]  # (K, P, S, F)
    la = a @ prec  # (K, P, S, F): Λ_kp a_ksp (Λ symmetric)
    w = np.empty((st.n_seg, k, t + f + 1))
    w[:, :, :t] = (lam[:, st.iu[0], st.iu[1]] * st.tri_w)[None]
    w[:, :, t : t + f] = -2.0 * la.sum(axis=1).transpose(1, 0, 2)
    w[:, :, t + f] = np.einsum("kpsf,kpsf->sk", a, la) - 2.0 * const[None]
    return w, lam


def _block_responsibilities(q: np.ndarray, hs: np.ndarray) -> float:
    """q (K, n): a block's −2 log-densities, in place to its responsibilities (columns sum to 1, entries
    below FLUSH set to 0); hs (K,) gets their row sums added; returns the block's log-likelihood."""
    q *= -0.5  # now log π_k + log Π_p N(...)
    m = q.max(axis=0)
    q -= m
    np.maximum(q, em_kernels.CLIP, out=q)  # such entries are flushed below; the clip spares subnormal exp
    np.exp(q, out=q)
    norm = q.sum(axis=0)
    total = float(np.log(norm).sum() + m.sum())
    q /= norm
    # responsibilities below 1e-300 would be subnormal numbers, which slow BLAS down tenfold
    q[q < em_kernels.FLUSH] = 0.0
    hs += q.sum(axis=1)
    return total


def em_pass(
    st: SecondMoments, priors: np.ndarray, means: np.ndarray, covs: np.ndarray
) -> tuple[float, tuple[np.ndarray, ...]]:
    """One fused E-step and M-statistics pass over cache-sized blocks: (mean log-likelihood, statistics).

    Per block one product W_s · augᵀ (K, n) gives every −2 log-density (quadratic, linear and constant
    terms), the softmax turns it into responsibilities in place, and one product h · aug (active
    components only) gives the block's M statistics, the block read from cache."""
    k = means.shape[0]
    w, lam = _pass_weights(st, priors, means, covs)
    if use_kernels and em_kernels.load():
        return _sparse_pass(st, w, lam)
    acc = _Accumulator(st, k)
    total = 0.0
    aug = st.aug
    for a0, b0, pieces in st.chunks:
        o = aug[a0:b0]
        if len(pieces) == 1:
            q = w[pieces[0][0]] @ o.T  # (K, n): BLAS is fast with this operand order for K ≪ T
        else:
            q = np.empty((k, b0 - a0))
            for s, r0, r1 in pieces:
                q[:, r0:r1] = w[s] @ o[r0:r1].T
        hs = np.zeros(k)
        total += _block_responsibilities(q, hs)
        acc.add(q, hs, o, pieces)
    return total / st.n, acc.result()


def _sparse_bounds(st: SecondMoments, w: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sub-block b of SecondMoments.subblocks: an upper bound (nb, K) of log π_k Π_p N(x_i − b_sp | …) over
    its rows (with a margin for rounding), and the component with the largest log-density at its centre (nb,).

    With q_k(x) = aug(x) · w_sk = (x − c)ᵀ Λ_k (x − c) + q*_ks (c = Λ_k⁻¹ η_ks, q*_ks its minimum), the
    triangle inequality in the Λ_k norm bounds ‖x_i − c‖ below by D − R over the sub-block, with D the
    centre's distance and R² = tr(Λ_k Σ_i (x_i − x̄)(x_i − x̄)ᵀ) ≥ every row's squared distance to the centre.
    """
    lo, seg, caug, scatter = st.subblocks
    k, t, f = w.shape[1], st.t, st.f
    qc = np.empty((seg.size, k))
    for s in range(st.n_seg):
        rows = slice(int(np.searchsorted(seg, s)), int(np.searchsorted(seg, s, side="right")))
        qc[rows] = caug[rows] @ w[s].T
    r2 = scatter @ w[0, :, :t].T  # (nb, K): lam's upper triangle with the off-diagonal weights, as w's
    et = -0.5 * w[:, :, t : t + f].transpose(1, 0, 2)  # η (K, S, F)
    qmin = w[:, :, t + f] - ((et @ _precisions(lam)[0]) * et).sum(axis=2).T  # (S, K): κ − ηᵀ Λ⁻¹ η
    qm = qmin[seg]
    d = np.sqrt(np.maximum(qc - qm, 0.0))
    r = np.sqrt(np.maximum(r2, 0.0))
    upper = -0.5 * (np.maximum(d - r, 0.0) ** 2 + qm)
    upper += BOUND_MARGIN + 1e-6 * (np.abs(qc) + np.abs(qm) + r2)
    upper[~np.isfinite(upper)] = np.inf  # no bound: computed exactly
    return upper, np.argmin(qc, axis=1).astype(np.int64)


def _sparse_pass(st: SecondMoments, w: np.ndarray, lam: np.ndarray) -> tuple[float, tuple[np.ndarray, ...]]:
    """em_pass through em_kernels.sparse_pass: per sub-block of SUB_ROWS rows, a component's log-density is
    computed only where _sparse_bounds says it can reach exp(CLIP) of the row's largest (else it is flushed)."""
    lo, seg = st.subblocks[:2]
    k, t, f = w.shape[1], st.t, st.f
    upper, anchor = _sparse_bounds(st, w, lam)
    so = np.zeros((k, t + f))
    nks = np.zeros((st.n_seg, k))
    g = np.zeros((st.n_seg, k, f))
    total = em_kernels.sparse_pass(st.aug, w, lo, seg, upper, anchor, so, nks, g)
    return total / st.n, (nks.sum(axis=0), so[:, t:], np.ascontiguousarray(so[:, :t]), nks, g)


def _kmeanspp_seeds(X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of k k-means++ seeds (greedy, 2 + log k candidates per seed)."""
    n = X.shape[0]
    sq = np.einsum("nf,nf->n", X, X)
    trials = 2 + int(np.log(k))
    seeds = [int(rng.integers(n))]
    d2 = np.maximum(sq - 2.0 * X @ X[seeds[0]] + sq[seeds[0]], 0.0)
    for _ in range(1, k):
        total = d2.sum()
        if total <= 0:
            cand = rng.integers(n, size=trials)
        else:
            cand = np.searchsorted(np.cumsum(d2), rng.random(trials) * total)
            cand = np.minimum(cand, n - 1)
        dc = np.maximum(sq[None] - 2.0 * X[cand] @ X.T + sq[cand][:, None], 0.0)
        dc = np.minimum(dc, d2[None])
        best = int(np.argmin(dc.sum(axis=1)))
        seeds.append(int(cand[best]))
        d2 = dc[best]
    return np.asarray(seeds)


def _initial_responsibilities(st: SecondMoments, k: int, init: str, rng: np.random.Generator) -> np.ndarray:
    n = st.n
    if init == "time":
        phase = np.asarray(st.src.time, dtype=np.float64)
        span = phase.max() - phase.min()
        labels = (
            np.zeros(n, dtype=np.int64)
            if span <= 0
            else np.minimum(((phase - phase.min()) / span * k).astype(np.int64), k - 1)
        )
    elif init == "kmeans++":
        # distances in the stacked frame space: Σ_p ||x_i − b_sp − (x_j − b_tp)||²
        if st.n_seg == 1:
            Z = st.x
        else:
            seg = np.repeat(np.arange(st.n_seg), st.lengths)
            Z = np.concatenate([st.x - st.offsets[seg, p] for p in range(st.offsets.shape[1])], axis=1)
        seeds = _kmeanspp_seeds(Z, k, rng)
        sq = np.einsum("nf,nf->n", Z, Z)
        d = sq[:, None] - 2.0 * Z @ Z[seeds].T + sq[seeds][None]
        labels = np.argmin(d, axis=1)
    else:
        raise GMMError(f"init: expected 'kmeans++' or 'time', got {init!r}")
    h = np.zeros((n, k))
    h[np.arange(n), labels] = 1.0
    return h


@dataclass
class EMResult:
    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    info: dict[str, Any]


def run_em(
    data: ShiftedData,
    n_components: int,
    tol: float,
    max_iter: int,
    reg_covar: float,
    init: str | tuple[np.ndarray, np.ndarray, np.ndarray],
    random_state: int | np.random.Generator | None,
    stats: SecondMoments | None = None,
) -> EMResult:
    k = int(n_components)
    if k < 1:
        raise GMMError(f"n_components: expected ≥ 1, got {n_components}")
    if data.data.shape[0] < k:
        raise GMMError(f"n_components: {k} components need at least {k} samples, got {data.data.shape[0]}")
    if not (tol > 0 and max_iter >= 1 and reg_covar >= 0):
        raise GMMError(f"EM: expected tol > 0, max_iter ≥ 1, reg_covar ≥ 0, got {tol}, {max_iter}, {reg_covar}")
    st = stats if stats is not None else SecondMoments(data)
    rng = np.random.default_rng(random_state)
    if isinstance(init, tuple):
        priors, means, covs = (np.asarray(a, dtype=np.float64) for a in init)
    else:
        h = _initial_responsibilities(st, k, init, rng)
        priors, means, covs = m_step(st, h, reg_covar)
    prev = -np.inf
    converged = False
    history = []
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (used after the loop)
        if st.fused:
            ll, suff = em_pass(st, priors, means, covs)
        else:
            logp = e_step_logprob(st, priors, means, covs)
            norm = logsumexp_rows(logp)
            ll = float(norm.mean())
            logp -= norm[:, None]
            # responsibilities below e^-700 would be subnormal numbers, which slow BLAS down tenfold
            np.maximum(logp, -700.0, out=logp)
            np.exp(logp, out=logp)
            suff = _suff_stats(st, logp)
        history.append(ll)
        priors, means, covs = m_step_from(st, suff, reg_covar)
        if abs(ll - prev) < tol:
            converged = True
            break
        prev = ll
    # the reported likelihood is the one of the returned parameters
    if st.fused:
        final = em_pass(st, priors, means, covs)[0]
    else:
        final = float(logsumexp_rows(e_step_logprob(st, priors, means, covs)).mean())
    info = {"n_iter": n_iter, "converged": converged, "log_likelihood": final, "history": history}
    return EMResult(priors, means, covs, info)
