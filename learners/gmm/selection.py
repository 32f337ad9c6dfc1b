"""Fitting a TP-GMM and choosing its number of components by BIC."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from learners.gmm.data import ShiftedData
from learners.gmm.em import SecondMoments, run_em
from learners.gmm.gaussians import GMMError
from learners.gmm.models import TPGMM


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
    res = run_em(data, n_components, tol, max_iter, reg_covar, init, random_state)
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
    st = SecondMoments(search)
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
        res = run_em(search, k, tol, max_iter, reg_covar, init_k, rng, stats=st)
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
        res = run_em(data, best.n_components, tol, refit_iter, reg_covar, start, rng)
        refit = TPGMM(res.priors, res.means, res.covariances)
        refit.fit_info = dict(res.info, bic_search=best.fit_info["bic"], search_step=int(search_step))
        best = refit
    return best, bics
