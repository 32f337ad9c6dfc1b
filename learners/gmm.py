"""Gaussian mixture numerics: EM (plain and task-parameterised), BIC, product of Gaussians, GMR.

Shapes: N samples, F features, K components, P task frames.

The EM works on quadratic forms as matrix products. With the second moments
``O_i = upper(x_i x_iᵀ)`` computed once per fit, the E-step's Mahalanobis
terms for every component are one (N, F(F+1)/2) × (F(F+1)/2, K) product and the
M-step's scatter matrices another, so an iteration costs a few BLAS calls and
no Python loop over samples or frames.

Task-parameterised data (Calinon 2016) with identity frames ``A = I`` is
stored as one array ``data (N, F)`` plus per-segment offsets ``(S, P, F)``:
frame p of sample i is ``data_i - offsets[seg(i), p]``. A component's product
over frames of Gaussians in the frame coordinates is then one Gaussian in
``data`` (precision ``Σ_p Λ_kp``), so the joint E-step costs what a plain GMM's
does, whatever P; the M-step's frame covariances follow from the plain
scatter plus per-segment corrections.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from learners.errors import LearnerError

LOG_2PI = float(np.log(2.0 * np.pi))
_TINY = 10.0 * np.finfo(np.float64).eps
_CHUNK = 256  # rows per block of the fused EM pass: its second moments stay in cache
_MAX_ABS = 1e100  # second moments of larger values overflow float64
_NEGLIGIBLE = -80.0  # GMR: log weights this far below a row's largest change no digit of the mean


class GMMError(LearnerError):
    """Mixture parameters or data with the wrong shape, or a covariance that is not positive definite."""


# --------------------------------------------------------------------------- helpers


def _cholesky(cov: np.ndarray, what: str) -> np.ndarray:
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError as exc:
        raise GMMError(f"{what}: covariance is not positive definite; raise reg_covar") from exc


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """log Σ_k exp(a[:, k]) for a (N, K), finite-safe."""
    m = a.max(axis=1)
    m[~np.isfinite(m)] = 0.0
    return np.log(np.exp(a - m[:, None]).sum(axis=1)) + m


def gaussian_log_pdf(X: np.ndarray, means: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """log N(x_i | μ_k, Σ_k) for X (N, F), means (K, F), covariances (K, F, F) -> (N, K).

    The reference form: Cholesky factor and a triangular solve per component.
    """
    X = np.asarray(X, dtype=np.float64)
    n_feat = X.shape[1]
    chol = _cholesky(covariances, "gaussian_log_pdf")
    out = np.empty((X.shape[0], means.shape[0]))
    for k in range(means.shape[0]):
        z = np.linalg.solve(chol[k], (X - means[k]).T)
        logdet = 2.0 * np.log(np.diag(chol[k])).sum()
        out[:, k] = -0.5 * (n_feat * LOG_2PI + logdet + np.einsum("fn,fn->n", z, z))
    return out


def product_of_gaussians(means: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Product of P Gaussians (normalised to a Gaussian): means (..., P, F), covariances (..., P, F, F).

    Returns (mean (..., F), covariance (..., F, F)) with Σ = (Σ_p Σ_p⁻¹)⁻¹ and
    μ = Σ Σ_p Σ_p⁻¹ μ_p.
    """
    means = np.asarray(means, dtype=np.float64)
    covariances = np.asarray(covariances, dtype=np.float64)
    if covariances.shape != means.shape + means.shape[-1:]:
        raise GMMError(
            f"product_of_gaussians: means {means.shape} and covariances {covariances.shape} disagree"
        )
    n_feat = means.shape[-1]
    eye = np.eye(n_feat)
    chol = _cholesky(covariances, "product_of_gaussians")
    chol_inv = np.linalg.solve(chol, np.broadcast_to(eye, chol.shape))
    precisions = np.swapaxes(chol_inv, -1, -2) @ chol_inv  # Σ_p⁻¹
    precision = precisions.sum(axis=-3)
    info = np.einsum("...pfg,...pg->...f", precisions, means)
    chol_prec = _cholesky(precision, "product_of_gaussians (summed precision)")
    cov = np.linalg.solve(chol_prec, np.broadcast_to(eye, chol_prec.shape))
    cov = np.swapaxes(cov, -1, -2) @ cov
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    mean = np.einsum("...fg,...g->...f", cov, info)
    return mean, cov


# --------------------------------------------------------------------------- models


class GMM:
    """A Gaussian mixture: priors (K,), means (K, F), covariances (K, F, F)."""

    def __init__(self, priors: Any, means: Any, covariances: Any) -> None:
        self.priors = np.asarray(priors, dtype=np.float64)
        self.means = np.asarray(means, dtype=np.float64)
        self.covariances = np.asarray(covariances, dtype=np.float64)
        k = self.priors.shape[0] if self.priors.ndim == 1 else -1
        if k < 1 or self.means.ndim != 2 or self.means.shape[0] != k:
            raise GMMError(f"GMM: expected priors (K,) and means (K, F), got {self.priors.shape}, {self.means.shape}")
        f = self.means.shape[1]
        if self.covariances.shape != (k, f, f):
            raise GMMError(f"GMM: expected covariances ({k}, {f}, {f}), got {self.covariances.shape}")
        for name, arr in (("priors", self.priors), ("means", self.means), ("covariances", self.covariances)):
            if not np.all(np.isfinite(arr)):
                raise GMMError(f"GMM: {name} contains NaN or infinite values")
        if np.any(self.priors < 0) or not np.isclose(self.priors.sum(), 1.0, atol=1e-6):
            raise GMMError(f"GMM: priors must be non-negative and sum to 1, sum is {self.priors.sum()}")
        self.fit_info: dict[str, Any] = {}

    @property
    def n_components(self) -> int:
        return self.priors.shape[0]

    @property
    def n_features(self) -> int:
        return self.means.shape[1]

    @property
    def n_parameters(self) -> int:
        """Free parameters: K−1 priors, K·F means, K·F(F+1)/2 covariances."""
        k, f = self.n_components, self.n_features
        return (k - 1) + k * f + k * f * (f + 1) // 2

    @classmethod
    def fit(
        cls,
        X: Any,
        n_components: int,
        tol: float = 1e-4,
        max_iter: int = 300,
        reg_covar: float = 1e-6,
        init: str = "kmeans++",
        random_state: int | np.random.Generator | None = None,
        time: Any = None,
    ) -> GMM:
        """EM fit of a K-component full-covariance mixture to X (N, F).

        Converges when the mean log-likelihood per sample changes by less than
        `tol`. `init`: "kmeans++" (k-means++ seeds, samples assigned to the
        nearest seed) or "time" (K equal bins of `time` (N,), default the sample
        order). `reg_covar` is added to every covariance's diagonal.
        """
        X = _check_data(X, "GMM.fit: X")
        data = ShiftedData(X, np.zeros((1, 1, X.shape[1])), np.array([X.shape[0]]), time=time)
        res = _em(data, n_components, tol, max_iter, reg_covar, init, random_state)
        model = cls(res.priors, res.means[:, 0], res.covariances[:, 0])
        model.fit_info = res.info
        return model

    def log_prob_components(self, X: Any) -> np.ndarray:
        """log π_k + log N(x_i | μ_k, Σ_k) for X (N, F) -> (N, K)."""
        X = _check_data(X, "GMM: X", self.n_features)
        return gaussian_log_pdf(X, self.means, self.covariances) + np.log(np.maximum(self.priors, 1e-300))

    def score_samples(self, X: Any) -> np.ndarray:
        """log p(x_i) for X (N, F) -> (N,)."""
        return _logsumexp_rows(self.log_prob_components(X))

    def score(self, X: Any) -> float:
        """Mean log-likelihood per sample of X (N, F)."""
        return float(self.score_samples(X).mean())

    def bic(self, X: Any) -> float:
        """Bayesian information criterion on X (N, F): −2 log L + n_parameters · log N."""
        X = np.asarray(X, dtype=np.float64)
        return -2.0 * self.score(X) * X.shape[0] + self.n_parameters * np.log(X.shape[0])

    def regress(self, X_in: Any, in_idx: Sequence[int], out_idx: Sequence[int]) -> np.ndarray:
        """GMR conditional mean E[x_out | x_in] for X_in (N, I) -> (N, O)."""
        return GMR(self, in_idx, out_idx).predict(X_in)

    def gmr(self, in_idx: Sequence[int], out_idx: Sequence[int]) -> GMR:
        """The precomputed regressor from features `in_idx` to `out_idx`."""
        return GMR(self, in_idx, out_idx)


class TPGMM:
    """A task-parameterised mixture: priors (K,), means (K, P, F), covariances (K, P, F, F).

    Component k holds one Gaussian per frame p, in that frame's coordinates.
    """

    def __init__(self, priors: Any, means: Any, covariances: Any) -> None:
        self.priors = np.asarray(priors, dtype=np.float64)
        self.means = np.asarray(means, dtype=np.float64)
        self.covariances = np.asarray(covariances, dtype=np.float64)
        if self.priors.ndim != 1 or self.means.ndim != 3 or self.means.shape[0] != self.priors.shape[0]:
            raise GMMError(
                f"TPGMM: expected priors (K,) and means (K, P, F), got {self.priors.shape}, {self.means.shape}"
            )
        if self.covariances.shape != self.means.shape + self.means.shape[-1:]:
            raise GMMError(
                f"TPGMM: expected covariances {self.means.shape + self.means.shape[-1:]}, "
                f"got {self.covariances.shape}"
            )
        self.fit_info: dict[str, Any] = {}

    @property
    def n_components(self) -> int:
        return self.means.shape[0]

    @property
    def n_frames(self) -> int:
        return self.means.shape[1]

    @property
    def n_features(self) -> int:
        return self.means.shape[2]

    @property
    def n_parameters(self) -> int:
        """Free parameters: K−1 priors and, per component and frame, F means and F(F+1)/2 covariances."""
        k, p, f = self.n_components, self.n_frames, self.n_features
        return (k - 1) + k * p * (f + f * (f + 1) // 2)

    def condition(self, offsets: Any) -> GMM:
        """The GMM in global coordinates for new frames b (P, F) (A = I).

        μ̂_k^(p) = μ_k^(p) + b^(p), Σ̂_k^(p) = Σ_k^(p), then the product over frames.
        """
        b = np.asarray(offsets, dtype=np.float64)
        if b.shape != (self.n_frames, self.n_features):
            raise GMMError(f"TPGMM.condition: expected offsets ({self.n_frames}, {self.n_features}), got {b.shape}")
        mean, cov = product_of_gaussians(self.means + b[None], self.covariances)
        return GMM(self.priors, mean, cov)

    def score(self, data: ShiftedData) -> float:
        """Mean log-likelihood per sample of the frame data (each frame's Gaussians multiplied)."""
        stats = _Stats(data)
        logp = _e_step_logprob(stats, self.priors, self.means, self.covariances)
        return float(_logsumexp_rows(logp).mean())

    def bic(self, data: ShiftedData) -> float:
        """BIC of the frame data: −2 log L + n_parameters · log N."""
        n = data.data.shape[0]
        return -2.0 * self.score(data) * n + self.n_parameters * np.log(n)


# --------------------------------------------------------------------------- data


@dataclass
class ShiftedData:
    """Frame data with identity frames: frame p of sample i is data_i − offsets[seg(i), p].

    data: (N, F); offsets: (S, P, F); lengths: (S,) samples per segment (in order,
    summing to N); time: optional (N,) phase for the time-based initialisation
    (default: each segment's own sample order scaled to [0, 1]).
    """

    data: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray
    time: Any = None
    starts: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.data = np.ascontiguousarray(_check_data(self.data, "ShiftedData: data"))
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        self.lengths = np.asarray(self.lengths, dtype=np.int64).reshape(-1)
        n, f = self.data.shape
        if self.offsets.ndim != 3 or self.offsets.shape[2] != f or self.offsets.shape[0] != self.lengths.shape[0]:
            raise GMMError(
                f"ShiftedData: expected offsets (S, P, {f}) with S = len(lengths), got {self.offsets.shape}"
            )
        if self.lengths.sum() != n or np.any(self.lengths < 1):
            raise GMMError(f"ShiftedData: segment lengths must be positive and sum to {n}")
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        _check_data(self.offsets.reshape(-1, f), "ShiftedData: offsets")
        if self.time is None:
            self.time = np.concatenate([np.linspace(0.0, 1.0, m) for m in self.lengths])
        else:
            self.time = np.asarray(self.time, dtype=np.float64).reshape(-1)
            if self.time.shape != (n,):
                raise GMMError(f"ShiftedData: expected time ({n},), got {self.time.shape}")

    @classmethod
    def from_frames(cls, X_frames: Any, time: Any = None) -> ShiftedData:
        """From explicit frame data X_frames (P, N, F): frame 0 is the base, runs of equal shifts are segments."""
        X = np.asarray(X_frames, dtype=np.float64)
        if X.ndim != 3 or X.shape[1] < 1:
            raise GMMError(f"fit_tpgmm: expected X_frames (P, N, F), got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise GMMError("fit_tpgmm: X_frames contains NaN or infinite values")
        base = X[0]
        shifts = (base[None] - X).transpose(1, 0, 2)  # (N, P, F): X^(p) = base − shift
        change = np.any(np.abs(np.diff(shifts, axis=0)) > 1e-12 * (1.0 + np.abs(shifts[1:])), axis=(1, 2))
        starts = np.concatenate([[0], np.nonzero(change)[0] + 1])
        lengths = np.diff(np.concatenate([starts, [base.shape[0]]]))
        return cls(base, shifts[starts], lengths, time=time)

    @property
    def n_frames(self) -> int:
        return self.offsets.shape[1]

    def frames(self) -> np.ndarray:
        """The explicit frame data (P, N, F)."""
        seg = np.repeat(np.arange(self.lengths.size), self.lengths)
        return self.data[None] - self.offsets[seg].transpose(1, 0, 2)


def _check_data(X: Any, what: str, n_features: int | None = None) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] < 1 or (n_features is not None and X.shape[1] != n_features):
        want = "F" if n_features is None else str(n_features)
        raise GMMError(f"{what}: expected shape (N, {want}), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise GMMError(f"{what}: contains NaN or infinite values")
    if X.size and np.abs(X).max() > _MAX_ABS:
        raise GMMError(f"{what}: values beyond ±{_MAX_ABS:g} (their squares overflow)")
    return X


# --------------------------------------------------------------------------- EM core


class _Stats:
    """Per-fit precomputations: centred data, its second moments, segment offsets in centred coordinates."""

    def __init__(self, d: ShiftedData) -> None:
        self.src = d
        self.center = d.data.mean(axis=0)
        self.x = d.data - self.center  # (N, F)
        n, f = self.x.shape
        self.n, self.f = n, f
        self.iu = np.triu_indices(f)
        self._outer: np.ndarray | None = None
        self.offsets = d.offsets - self.center  # frame p: x − offsets'
        self.starts, self.lengths = d.starts, d.lengths
        self.n_seg = d.lengths.size
        # weights turning a symmetric matrix's upper triangle into xᵀ M x contributions
        self.tri_w = np.where(self.iu[0] == self.iu[1], 1.0, 2.0)
        self.seg_index = None if self.n_seg <= 64 else np.repeat(np.arange(self.n_seg), self.lengths)
        # chunks of rows for the fused EM pass, each with the segment pieces it holds
        ends = self.starts + self.lengths
        self.chunks: list[tuple[int, int, list[tuple[int, int, int]]]] = []
        for a in range(0, n, _CHUNK):
            b = min(a + _CHUNK, n)
            first = int(np.searchsorted(ends, a, side="right"))
            pieces = []
            s = first
            while s < self.n_seg and self.starts[s] < b:
                pieces.append((s, max(int(self.starts[s]), a) - a, min(int(ends[s]), b) - a))
                s += 1
            self.chunks.append((a, b, pieces))
        self.fused = sum(len(c[2]) for c in self.chunks) <= 4 * len(self.chunks)

    @property
    def outer(self) -> np.ndarray:
        """Second moments upper(x_i x_iᵀ) (N, F(F+1)/2), computed once per fit on first use."""
        if self._outer is None:
            xt = np.ascontiguousarray(self.x.T)  # row gathers of the transpose are contiguous copies
            self._outer = np.ascontiguousarray((xt[self.iu[0]] * xt[self.iu[1]]).T)
        return self._outer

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
    chol = _cholesky(covs, "EM")
    eye = np.broadcast_to(np.eye(covs.shape[-1]), covs.shape)
    inv = np.linalg.solve(chol, eye)
    prec = np.swapaxes(inv, -1, -2) @ inv
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=-1)
    return prec, logdet


def _e_step_logprob(st: _Stats, priors: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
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


def _suff_stats(st: _Stats, h: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sufficient statistics of responsibilities h (N, K): Σh, Σhx, Σh upper(xxᵀ), per-segment Σh, Σhx."""
    if not st.fused:
        return (h.sum(axis=0), h.T @ st.x, h.T @ st.outer, st.segment_sums(h), st.segment_moments(h))
    acc = _Accumulator(st, h.shape[1])
    outer = st.outer
    for a, b, pieces in st.chunks:
        acc.add(h[a:b], st.x[a:b], outer[a:b], pieces)
    return acc.result()


class _Accumulator:
    def __init__(self, st: _Stats, k: int) -> None:
        self.nk = np.zeros(k)
        self.sx = np.zeros((k, st.f))
        self.so = np.zeros((k, st.iu[0].size))
        self.nks = np.zeros((st.n_seg, k))
        self.g = np.zeros((st.n_seg, k, st.f))

    def add(self, h: np.ndarray, x: np.ndarray, o: np.ndarray, pieces: list[tuple[int, int, int]]) -> None:
        hs = h.sum(axis=0)
        self.nk += hs
        hx = h.T @ x
        self.sx += hx
        self.so += h.T @ o
        if len(pieces) == 1:
            s = pieces[0][0]
            self.nks[s] += hs
            self.g[s] += hx
        else:
            for s, r0, r1 in pieces:
                self.nks[s] += h[r0:r1].sum(axis=0)
                self.g[s] += h[r0:r1].T @ x[r0:r1]

    def result(self) -> tuple[np.ndarray, ...]:
        return self.nk, self.sx, self.so, self.nks, self.g


def _m_step(st: _Stats, h: np.ndarray, reg_covar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Priors (K,), frame means (K, P, F), frame covariances (K, P, F, F) from responsibilities h (N, K)."""
    return _m_step_from(st, _suff_stats(st, h), reg_covar)


def _m_step_from(
    st: _Stats, stats: tuple[np.ndarray, ...], reg_covar: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The M-step from sufficient statistics (see _suff_stats)."""
    nk_raw, sx, so, nks, g = stats
    nk = nk_raw + _TINY  # (K,)
    m = sx / nk[:, None]  # (K, F) centred global means
    second = st.unpack(so / nk[:, None])  # (K, F, F)
    scatter = second - m[:, :, None] * m[:, None, :]
    w = (nks / nk[None]).T  # (K, S)
    bbar = np.einsum("ks,spf->kpf", w, st.offsets)  # (K, P, F)
    means = m[:, None, :] - bbar  # frame p coordinates: x − b
    if st.n_seg > 1:  # one segment: every frame is the same shift, no correction
        dev = g.transpose(1, 0, 2) - nks.T[:, :, None] * m[:, None, :]  # D_ks (K, S, F)
        c = st.offsets[None] - bbar[:, None]  # (K, S, P, F)
        cross = np.einsum("ksf,kspg->kpfg", dev, c) / nk[:, None, None, None]
        spread = np.einsum("kspf,kspg->kpfg", w[:, :, None, None] * c, c)
        covs = scatter[:, None] - cross - np.swapaxes(cross, -1, -2) + spread
    else:
        covs = np.repeat(scatter[:, None], st.offsets.shape[1], axis=1)
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    idx = np.arange(st.f)
    covs[..., idx, idx] += reg_covar
    priors = nk / nk.sum()
    # frame coordinates need no un-centring: x_raw − b_raw = (x_raw − c) − (b_raw − c)
    return priors, means, covs


def _em_pass(
    st: _Stats, priors: np.ndarray, means: np.ndarray, covs: np.ndarray
) -> tuple[float, tuple[np.ndarray, ...]]:
    """One fused E-step and M-statistics pass over cache-sized blocks: (mean log-likelihood, statistics)."""
    k, p, f = means.shape
    prec, logdet = _precisions(covs)
    const = np.log(np.maximum(priors, 1e-300)) - 0.5 * (p * f * LOG_2PI + logdet.sum(axis=1))
    lam = prec.sum(axis=1)
    a = means[:, None, :, :] + st.offsets[None]
    la = np.einsum("kpfg,kspg->kspf", prec, a)
    eta2 = -2.0 * la.sum(axis=2).transpose(1, 2, 0)  # (S, F, K)
    kappa = np.einsum("kspf,kspf->sk", a, la) - 2.0 * const[None]  # (S, K), folds the constants in
    lamw = np.ascontiguousarray(lam[:, st.iu[0], st.iu[1]] * st.tri_w)  # (K, T)
    acc = _Accumulator(st, k)
    total = 0.0
    outer = st.outer  # read once per pass; each block is reused from cache by the M statistics
    for a0, b0, pieces in st.chunks:
        x = st.x[a0:b0]
        o = outer[a0:b0]
        q = (lamw @ o.T).T  # (n, K); BLAS is faster with this operand order for K ≪ T
        for s, r0, r1 in pieces:
            q[r0:r1] += x[r0:r1] @ eta2[s]
            q[r0:r1] += kappa[s]
        q *= -0.5  # now log π_k + log Π_p N(...)
        m = q.max(axis=1, keepdims=True)
        q -= m
        np.exp(q, out=q)
        norm = q.sum(axis=1, keepdims=True)
        total += float(np.log(norm).sum() + m.sum())
        q /= norm
        # responsibilities below 1e-300 would be subnormal numbers, which slow BLAS down tenfold
        q[q < 1e-300] = 0.0
        acc.add(q, x, o, pieces)
    return total / st.n, acc.result()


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


def _initial_responsibilities(st: _Stats, k: int, init: str, rng: np.random.Generator) -> np.ndarray:
    n = st.n
    if init == "time":
        phase = np.asarray(st.src.time, dtype=np.float64)
        span = phase.max() - phase.min()
        labels = np.zeros(n, dtype=np.int64) if span <= 0 else np.minimum(
            ((phase - phase.min()) / span * k).astype(np.int64), k - 1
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
class _EMResult:
    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    info: dict[str, Any]


def _em(
    data: ShiftedData,
    n_components: int,
    tol: float,
    max_iter: int,
    reg_covar: float,
    init: str | tuple[np.ndarray, np.ndarray, np.ndarray],
    random_state: int | np.random.Generator | None,
    stats: _Stats | None = None,
) -> _EMResult:
    k = int(n_components)
    if k < 1:
        raise GMMError(f"n_components: expected ≥ 1, got {n_components}")
    if data.data.shape[0] < k:
        raise GMMError(f"n_components: {k} components need at least {k} samples, got {data.data.shape[0]}")
    if not (tol > 0 and max_iter >= 1 and reg_covar >= 0):
        raise GMMError(f"EM: expected tol > 0, max_iter ≥ 1, reg_covar ≥ 0, got {tol}, {max_iter}, {reg_covar}")
    st = stats if stats is not None else _Stats(data)
    rng = np.random.default_rng(random_state)
    if isinstance(init, tuple):
        priors, means, covs = (np.asarray(a, dtype=np.float64) for a in init)
    else:
        h = _initial_responsibilities(st, k, init, rng)
        priors, means, covs = _m_step(st, h, reg_covar)
    prev = -np.inf
    converged = False
    history = []
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (used after the loop)
        if st.fused:
            ll, stats = _em_pass(st, priors, means, covs)
        else:
            logp = _e_step_logprob(st, priors, means, covs)
            norm = _logsumexp_rows(logp)
            ll = float(norm.mean())
            logp -= norm[:, None]
            # responsibilities below e^-700 would be subnormal numbers, which slow BLAS down tenfold
            np.maximum(logp, -700.0, out=logp)
            np.exp(logp, out=logp)
            stats = _suff_stats(st, logp)
        history.append(ll)
        priors, means, covs = _m_step_from(st, stats, reg_covar)
        if abs(ll - prev) < tol:
            converged = True
            break
        prev = ll
    # the reported likelihood is the one of the returned parameters
    if st.fused:
        final = _em_pass(st, priors, means, covs)[0]
    else:
        final = float(_logsumexp_rows(_e_step_logprob(st, priors, means, covs)).mean())
    info = {"n_iter": n_iter, "converged": converged, "log_likelihood": final, "history": history}
    return _EMResult(priors, means, covs, info)


def fit_tpgmm(
    X_frames: Any,
    n_components: int,
    tol: float = 1e-4,
    max_iter: int = 300,
    reg_covar: float = 1e-6,
    init: str = "kmeans++",
    random_state: int | np.random.Generator | None = None,
    time: Any = None,
) -> TPGMM:
    """One EM over all P frames jointly. X_frames: (P, N, F) frame data, or a ShiftedData.

    The responsibility of component k for sample i is ∝ π_k Π_p N(x_i^(p) | μ_k^(p), Σ_k^(p)).
    """
    data = X_frames if isinstance(X_frames, ShiftedData) else ShiftedData.from_frames(X_frames, time=time)
    res = _em(data, n_components, tol, max_iter, reg_covar, init, random_state)
    model = TPGMM(res.priors, res.means, res.covariances)
    model.fit_info = res.info
    return model


def _split_component(model: TPGMM) -> tuple[np.ndarray, ...]:
    """K+1 starting parameters: the component with the largest weighted spread split along its main axis."""
    priors, means, covs = model.priors, model.means, model.covariances
    spread = priors * np.trace(covs, axis1=-2, axis2=-1).sum(axis=1)
    j = int(np.argmax(spread))
    vals, vecs = np.linalg.eigh(covs[j])  # per frame
    shift = vecs[..., -1] * np.sqrt(np.maximum(vals[..., -1], 0.0))[..., None] * 0.5  # (P, F)
    new_means = np.concatenate([means, means[j : j + 1] + shift[None]], axis=0)
    new_means[j] -= shift
    new_covs = np.concatenate([covs, covs[j : j + 1]], axis=0)
    new_priors = np.concatenate([priors, priors[j : j + 1] / 2.0])
    new_priors[j] /= 2.0
    return new_priors, new_means, new_covs


def subsample(data: ShiftedData, step: int) -> ShiftedData:
    """Every `step`-th sample of each segment (its first sample included)."""
    if step <= 1:
        return data
    keep = np.concatenate([np.arange(a, a + m, step) for a, m in zip(data.starts, data.lengths, strict=True)])
    lengths = np.array([len(range(0, m, step)) for m in data.lengths])
    return ShiftedData(data.data[keep], data.offsets, lengths, time=np.asarray(data.time)[keep])


def select_tpgmm(
    data: ShiftedData,
    k_range: Iterable[int] = range(1, 13),
    tol: float = 1e-4,
    max_iter: int = 300,
    reg_covar: float = 1e-6,
    init: str = "kmeans++",
    random_state: int | np.random.Generator | None = None,
    warm_start: bool = False,
    search_step: int = 1,
    progress: Callable[[int, float], None] | None = None,
    refit_max_iter: int | None = None,
) -> tuple[TPGMM, dict[int, float]]:
    """Fit one TP-GMM per K in `k_range` and keep the lowest BIC; returns (model, {K: BIC}).

    `warm_start`: start K from the K−1 fit with its widest component split in two
    (fewer EM iterations; a different local optimum than an independent fit).
    `search_step`: run the search on every `search_step`-th sample of each
    demonstration (BIC on that subset), then refit the chosen K on all samples
    starting from the subset's solution, for at most `refit_max_iter` EM
    iterations (default `max_iter`). `progress(K, bic)` is called after each K.
    """
    ks = sorted({int(k) for k in k_range})
    if not ks or ks[0] < 1:
        raise GMMError(f"k_range: expected positive component counts, got {ks}")
    search = subsample(data, int(search_step))
    st = _Stats(search)
    rng = np.random.default_rng(random_state)
    best: TPGMM | None = None
    bics: dict[int, float] = {}
    prev: TPGMM | None = None
    n = search.data.shape[0]
    for k in ks:
        if k > n:
            break
        if warm_start and prev is not None and prev.n_components == k - 1:
            init_k: Any = _split_component(prev)
        else:
            init_k = init
        res = _em(search, k, tol, max_iter, reg_covar, init_k, rng, stats=st)
        model = TPGMM(res.priors, res.means, res.covariances)
        model.fit_info = res.info
        bic = -2.0 * res.info["log_likelihood"] * n + model.n_parameters * np.log(n)
        model.fit_info["bic"] = bic
        bics[k] = bic
        if best is None or bic < bics[best.n_components]:
            best = model
        prev = model
        if progress is not None:
            progress(k, bic)
    if best is None:
        raise GMMError(f"k_range: no K in {ks} fits {n} samples")
    if search is not data:
        start = (best.priors, best.means, best.covariances)
        refit_iter = max_iter if refit_max_iter is None else int(refit_max_iter)
        res = _em(data, best.n_components, tol, refit_iter, reg_covar, start, rng)
        refit = TPGMM(res.priors, res.means, res.covariances)
        refit.fit_info = dict(res.info, bic_search=best.fit_info["bic"], search_step=int(search_step))
        best = refit
    return best, bics


# --------------------------------------------------------------------------- GMR


class GMR:
    """Gaussian mixture regression E[x_out | x_in], precomputed for repeated prediction.

    Per component: W_k with W_k W_kᵀ = Σ_II,k⁻¹ (from the input block's Cholesky
    factor), the regression matrix A_k = Σ_OI,k Σ_II,k⁻¹, the offset
    c_k = μ_O,k − A_k μ_I,k and the log-normaliser log π_k − ½ log|Σ_II,k|, so a
    sample costs one (K·I + K·O) × I matrix–vector product plus O(K) work.
    """

    def __init__(self, gmm: GMM, in_idx: Sequence[int], out_idx: Sequence[int]) -> None:
        in_idx = np.asarray(in_idx, dtype=np.int64)
        out_idx = np.asarray(out_idx, dtype=np.int64)
        f = gmm.n_features
        for name, idx in (("in_idx", in_idx), ("out_idx", out_idx)):
            if idx.ndim != 1 or idx.size == 0 or np.any(idx < 0) or np.any(idx >= f):
                raise GMMError(f"GMR: {name}: expected feature indices in [0, {f}), got {idx.tolist()}")
        if np.intersect1d(in_idx, out_idx).size:
            raise GMMError("GMR: in_idx and out_idx overlap")
        k, ni, no = gmm.n_components, in_idx.size, out_idx.size
        self.n_components, self.n_in, self.n_out = k, ni, no
        mu_i = gmm.means[:, in_idx]
        mu_o = gmm.means[:, out_idx]
        s_ii = gmm.covariances[:, in_idx[:, None], in_idx[None, :]]
        s_oi = gmm.covariances[:, out_idx[:, None], in_idx[None, :]]
        chol = _cholesky(s_ii, "GMR input block")
        eye = np.broadcast_to(np.eye(ni), chol.shape)
        chol_inv = np.linalg.solve(chol, eye)  # L⁻¹
        self.whiten = np.swapaxes(chol_inv, -1, -2)  # W_k = L⁻ᵀ: ||(x − μ) W_k||² = Mahalanobis
        # A_k = Σ_OI Σ_II⁻¹ = (L⁻¹ L⁻ᵀ Σ_IO)ᵀ
        self.regression = np.swapaxes(np.linalg.solve(s_ii, np.swapaxes(s_oi, -1, -2)), -1, -2)  # (K, O, I)
        self.offset = mu_o - np.einsum("koi,ki->ko", self.regression, mu_i)  # (K, O)
        self.log_norm = np.log(np.maximum(gmm.priors, 1e-300)) - np.log(
            np.diagonal(chol, axis1=-2, axis2=-1)
        ).sum(axis=1)
        self.whitened_mean = np.einsum("ki,kij->kj", mu_i, self.whiten)  # (K, I)
        # inputs are augmented with a trailing 1 so one product also subtracts the whitened means
        # and adds the offsets: x_a = [x, 1] (I+1,)
        w_aug = np.concatenate([self.whiten, -self.whitened_mean[:, None, :]], axis=1)  # (K, I+1, I)
        a_aug = np.concatenate([np.swapaxes(self.regression, -1, -2), self.offset[:, None, :]], axis=1)  # (K, I+1, O)
        # batch path: (n, I+1) @ (I+1, K·I) gives z − Wμ for every component; regression per active component
        self._wflat = np.ascontiguousarray(w_aug.transpose(1, 0, 2).reshape(ni + 1, k * ni))
        self._wflat_half = self._wflat * np.sqrt(0.5)  # its squared norms are −log N up to constants
        self._ablocks = np.ascontiguousarray(a_aug.transpose(1, 0, 2))  # (I+1, K, O)
        self._aflat = self._ablocks.reshape(ni + 1, k * no)
        # single-sample path: one (K·I + K·O, I+1) matrix-vector product
        self._stack = np.ascontiguousarray(
            np.concatenate([self._wflat.T, self._aflat.T])
        )
        self._xa = np.ones(ni + 1)
        self._x = self._xa[:ni]
        self._y = np.empty(k * (ni + no))
        self._z = self._y[: k * ni].reshape(k, ni)
        self._t = self._y[k * ni :].reshape(k, no)
        self._q = np.empty(k)
        self._mean_w = self.whitened_mean.copy()
        self._chunk = 512  # rows per block (256–1024 measure alike; fewer blocks, fewer numpy calls)

    def predict(self, X_in: Any) -> np.ndarray:
        """Conditional means for X_in (N, I) -> (N, O).

        Per block of rows: the whitened differences for all K components in one
        product, the log-sum-exp responsibilities, then the regression only for the
        components whose weight reaches e⁻⁸⁰ of the largest for some row of the
        block (the others change no digit of a float64 result).
        """
        X = np.asarray(X_in, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_in:
            raise GMMError(f"GMR.predict: expected X_in (N, {self.n_in}), got {X.shape}")
        n, k, ni, no = X.shape[0], self.n_components, self.n_in, self.n_out
        out = np.empty((n, no))
        chunk = self._chunk
        xa = np.ones((min(n, chunk), ni + 1))
        for a in range(0, n, chunk):
            x = X[a : a + chunk]
            m = x.shape[0]
            xb = xa[:m]
            xb[:, :ni] = x
            z = (xb @ self._wflat_half).reshape(m, k, ni)
            logw = np.einsum("nki,nki->nk", z, z)  # half the squared Mahalanobis distances
            np.subtract(self.log_norm, logw, out=logw)
            top = logw.max(axis=1, keepdims=True)
            far = ~np.isfinite(top[:, 0])
            if np.any(far):
                logw[far] = self._far_log_weights(x[far])
                top[far, 0] = logw[far].max(axis=1)
            logw -= top
            active = np.flatnonzero(logw.max(axis=0) > _NEGLIGIBLE)
            if active.size == 1:  # one component carries the whole block: its regression is the mean
                np.dot(xb, self._ablocks[:, active[0]], out=out[a : a + m])
                continue
            if active.size < k:
                logw = logw[:, active]
                amat = self._ablocks[:, active].reshape(ni + 1, active.size * no)
            else:
                amat = self._aflat
            np.exp(logw, out=logw)
            t = (xb @ amat).reshape(m, -1, no)
            res = np.einsum("nk,nko->no", logw, t)
            res /= logw.sum(axis=1, keepdims=True)
            out[a : a + m] = res
        return out

    def _far_log_weights(self, x: np.ndarray) -> np.ndarray:
        """Log weights (n, K) for inputs x (n, I) so far out that squared distances overflow (rare)."""
        xa = np.hstack([x, np.ones((x.shape[0], 1))])
        z = (xa @ self._wflat).reshape(-1, self.n_components, self.n_in)
        scale = np.abs(z).max(axis=(1, 2), keepdims=True)
        # the ratio of Mahalanobis distances decides; compare them in units of the largest
        return -((z / scale) ** 2).sum(axis=2) * 1e300

    def predict_one(self, x: np.ndarray) -> np.ndarray:
        """Conditional mean for one input x (I,) -> (O,). Reuses internal buffers; returns a new array."""
        self._x[:] = x
        return self._predict_loaded()

    def _predict_loaded(self) -> np.ndarray:
        """predict_one for the input already in self._x; NaN out for a NaN/inf input."""
        y = self._y
        np.dot(self._stack, self._xa, out=y)
        q = self._q
        np.einsum("ki,ki->k", self._z, self._z, out=q)
        q *= -0.5
        q += self.log_norm
        top = q.max()
        if not math.isfinite(top):
            if not np.isfinite(self._x).all():
                return np.full(self.n_out, np.nan)
            q[:] = self._far_log_weights(self._x[None])[0]
            top = q.max()
        q -= top
        np.exp(q, out=q)
        out = np.dot(q, self._t)
        out /= q.sum()
        return out


__all__ = [
    "GMM",
    "GMMError",
    "GMR",
    "TPGMM",
    "ShiftedData",
    "fit_tpgmm",
    "gaussian_log_pdf",
    "product_of_gaussians",
    "select_tpgmm",
    "subsample",
]
