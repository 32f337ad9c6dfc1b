"""The fitted mixtures: GMM and the joint TP-GMM (parameters, log-likelihoods, BIC, conditioning)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from learners.gmm.data import ShiftedData, check_data
from learners.gmm.em import SecondMoments, e_step_logprob, run_em
from learners.gmm.gaussians import GMMError, gaussian_log_pdf, logsumexp_rows, product_of_gaussians
from learners.gmm.gmr import GMR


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
        X = check_data(X, "GMM.fit: X")
        data = ShiftedData(X, np.zeros((1, 1, X.shape[1])), np.array([X.shape[0]]), time=time)
        res = run_em(data, n_components, tol, max_iter, reg_covar, init, random_state)
        model = cls(res.priors, res.means[:, 0], res.covariances[:, 0])
        model.fit_info = res.info
        return model

    def log_prob_components(self, X: Any) -> np.ndarray:
        """log π_k + log N(x_i | μ_k, Σ_k) for X (N, F) -> (N, K)."""
        X = check_data(X, "GMM: X", self.n_features)
        return gaussian_log_pdf(X, self.means, self.covariances) + np.log(np.maximum(self.priors, 1e-300))

    def score_samples(self, X: Any) -> np.ndarray:
        """log p(x_i) for X (N, F) -> (N,)."""
        return logsumexp_rows(self.log_prob_components(X))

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
                f"TPGMM: expected covariances {self.means.shape + self.means.shape[-1:]}, got {self.covariances.shape}"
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
        stats = SecondMoments(data)
        logp = e_step_logprob(stats, self.priors, self.means, self.covariances)
        return float(logsumexp_rows(logp).mean())

    def bic(self, data: ShiftedData) -> float:
        """BIC of the frame data: −2 log L + n_parameters · log N."""
        n = data.data.shape[0]
        return -2.0 * self.score(data) * n + self.n_parameters * np.log(n)
