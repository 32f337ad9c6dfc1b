"""Gaussian mixture regression: the conditional mean of outputs given inputs, in blocks."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from learners.gmm import gmr_kernels
from learners.gmm.gaussians import NEGLIGIBLE_LOG_WEIGHT, GMMError, cholesky

# the batch prediction through the compiled kernel (learners.gmm.gmr_kernels) when numba is there; tests and
# bench/learners.py switch it off to compare with the numpy path
use_kernels = gmr_kernels.AVAILABLE


class Mixture(Protocol):
    """What GMR needs of a fitted mixture (learners.gmm.models.GMM has it)."""

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    @property
    def n_components(self) -> int: ...

    @property
    def n_features(self) -> int: ...


class GMR:
    """Gaussian mixture regression E[x_out | x_in], precomputed for repeated prediction.

    Per component: W_k with W_k W_kᵀ = Σ_II,k⁻¹ (from the input block's Cholesky
    factor), the regression matrix A_k = Σ_OI,k Σ_II,k⁻¹, the offset
    c_k = μ_O,k − A_k μ_I,k and the log-normaliser log π_k − ½ log|Σ_II,k|, so a
    sample costs one (K·I + K·O) × I matrix–vector product plus O(K) work.
    """

    def __init__(self, gmm: Mixture, in_idx: Sequence[int] | np.ndarray, out_idx: Sequence[int] | np.ndarray) -> None:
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
        chol = cholesky(s_ii, "GMR input block")
        eye = np.broadcast_to(np.eye(ni), chol.shape)
        chol_inv = np.linalg.solve(chol, eye)  # L⁻¹
        self.whiten = np.swapaxes(chol_inv, -1, -2)  # W_k = L⁻ᵀ: ||(x − μ) W_k||² = Mahalanobis
        # A_k = Σ_OI Σ_II⁻¹ = (L⁻¹ L⁻ᵀ Σ_IO)ᵀ
        self.regression = np.swapaxes(np.linalg.solve(s_ii, np.swapaxes(s_oi, -1, -2)), -1, -2)  # (K, O, I)
        self.offset = mu_o - np.einsum("koi,ki->ko", self.regression, mu_i)  # (K, O)
        self.log_norm = np.log(np.maximum(gmm.priors, 1e-300)) - np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(
            axis=1
        )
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
        self._stack = np.ascontiguousarray(np.concatenate([self._wflat.T, self._aflat.T]))
        self._xa = np.ones(ni + 1)
        self._x = self._xa[:ni]
        self._y = np.empty(k * (ni + no))
        self._z = self._y[: k * ni].reshape(k, ni)
        self._t = self._y[k * ni :].reshape(k, no)
        self._q = np.empty(k)
        self._mean_w = self.whitened_mean.copy()
        self._chunk = 512  # rows per block (256–1024 measure alike; fewer blocks, fewer numpy calls)
        self._kernel_operands: tuple[np.ndarray, ...] | None = None  # built on the first compiled predict

    def predict(self, X_in: Any) -> np.ndarray:
        """Conditional means for X_in (N, I) -> (N, O).

        With numba (learners.gmm.gmr_kernels): per row, only the components that a
        bound does not rule out (weight below e⁻⁸⁰ of the row's largest: they change
        no digit of a float64 result). Otherwise, and for rows the kernel leaves
        (far from every component), the numpy path. A row with NaN or inf in it
        gives NaN.
        """
        X = np.asarray(X_in, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_in:
            raise GMMError(f"GMR.predict: expected X_in (N, {self.n_in}), got {X.shape}")
        if use_kernels and X.shape[0] and gmr_kernels.load():
            return self._predict_compiled(X)
        return self._predict_numpy(X)

    def _predict_compiled(self, X: np.ndarray) -> np.ndarray:
        """predict through gmr_kernels.predict_rows; the rows it leaves through the numpy path."""
        if self._kernel_operands is None:
            self._kernel_operands = gmr_kernels.operands(self.whiten, self.whitened_mean, self.regression)
        rows, cols, wmean_t, spectral, stack = self._kernel_operands
        X = np.ascontiguousarray(X)
        out = np.empty((X.shape[0], self.n_out))
        status = np.zeros(X.shape[0], dtype=np.int8)
        left = gmr_kernels.predict_rows(
            X, gmr_kernels.BLOCK, NEGLIGIBLE_LOG_WEIGHT, rows, cols, wmean_t, self.log_norm, spectral, stack,
            self.offset, out, status,
        )  # fmt: skip
        if left:
            idx = np.flatnonzero(status)
            out[idx] = self._predict_numpy(X[idx])
        return out

    def _predict_numpy(self, X: np.ndarray) -> np.ndarray:
        """predict without compiled code (the reference of the kernel's tests).

        Per block of rows: the whitened differences for all K components in one
        product, the log-sum-exp responsibilities, then the regression only for the
        components whose weight reaches e⁻⁸⁰ of the largest for some row of the
        block (the others change no digit of a float64 result).
        """
        n, k, ni, no = X.shape[0], self.n_components, self.n_in, self.n_out
        bad = ~np.isfinite(X).all(axis=1)
        if np.any(bad):  # NaN or inf rows give NaN, without spoiling the other rows of their block
            out = np.full((n, no), np.nan)
            out[~bad] = self._predict_numpy(X[~bad])
            return out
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
            active = np.flatnonzero(logw.max(axis=0) > NEGLIGIBLE_LOG_WEIGHT)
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
