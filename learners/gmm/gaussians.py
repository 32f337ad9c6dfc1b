"""Gaussian building blocks of the mixture numerics: log densities, the product of Gaussians, the errors."""

from __future__ import annotations

import numpy as np

from learners.errors import LearnerError

LOG_2PI = float(np.log(2.0 * np.pi))
TINY = 10.0 * np.finfo(np.float64).eps
CHUNK_ROWS = 256  # rows per block of the fused EM pass: its second moments stay in cache
MAX_ABS = 1e100  # second moments of larger values overflow float64
NEGLIGIBLE_LOG_WEIGHT = -80.0  # GMR: log weights this far below a row's largest change no digit of the mean


class GMMError(LearnerError):
    """Mixture parameters or data with the wrong shape, or a covariance that is not positive definite."""


def cholesky(cov: np.ndarray, what: str) -> np.ndarray:
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError as exc:
        raise GMMError(f"{what}: covariance is not positive definite; raise reg_covar") from exc


def logsumexp_rows(a: np.ndarray) -> np.ndarray:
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
    chol = cholesky(covariances, "gaussian_log_pdf")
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
        raise GMMError(f"product_of_gaussians: means {means.shape} and covariances {covariances.shape} disagree")
    n_feat = means.shape[-1]
    eye = np.eye(n_feat)
    chol = cholesky(covariances, "product_of_gaussians")
    chol_inv = np.linalg.solve(chol, np.broadcast_to(eye, chol.shape))
    precisions = np.swapaxes(chol_inv, -1, -2) @ chol_inv  # Σ_p⁻¹
    precision = precisions.sum(axis=-3)
    info = np.einsum("...pfg,...pg->...f", precisions, means)
    chol_prec = cholesky(precision, "product_of_gaussians (summed precision)")
    cov = np.linalg.solve(chol_prec, np.broadcast_to(eye, chol_prec.shape))
    cov = np.swapaxes(cov, -1, -2) @ cov
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    mean = np.einsum("...fg,...g->...f", cov, info)
    return mean, cov
