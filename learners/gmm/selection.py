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


def tpgmm_free_parameters(n_components: int, n_frames: int, n_features: int) -> int:
    """Free parameters of the joint TP-GMM, as its BIC counts them.

    The joint model is a mixture over the stacked frame vector [x^(1); …; x^(P)] (P·F) whose
    components have block-diagonal covariances: K−1 mixing weights, and per component and frame
    F means and F(F+1)/2 covariance entries, i.e. (K−1) + K·P·(F + F(F+1)/2). One demonstration
    sample is one observation (N = samples, not N·P).
    """
    k, p, f = int(n_components), int(n_frames), int(n_features)
    return (k - 1) + k * p * (f + f * (f + 1) // 2)


def tpgmm_bic(log_likelihood_per_sample: float, n_samples: int, n_parameters: int) -> float:
    """BIC = −2 log L + n_parameters · log N, with log L = N · (mean log-likelihood per sample)."""
    n = int(n_samples)
    return -2.0 * float(log_likelihood_per_sample) * n + int(n_parameters) * float(np.log(n))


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
    patience: int | None = None,
    k_cap: int | None = None,
) -> tuple[TPGMM, dict[int, float]]:
    """Fit one TP-GMM per K and keep the lowest BIC; returns (model, {K: BIC}).

    The search covers every K of `k_range` (the start range). With `patience`
    set it then continues past the range, K = max+1, max+2, …, until the BIC
    has not improved on its minimum for `patience` consecutive K (the minimum
    is bracketed) or K reaches `k_cap` (default 2·max(k_range) + patience).
    The model's ``fit_info`` records ``bic_curve``, ``bracketed`` (the
    minimum has `patience` higher K after it, or patience is None and the
    minimum is inside the range), ``k_at_cap`` (the chosen K is the largest
    K the search was allowed) and ``k_cap``.

    `warm_start`: start K from the K−1 fit with its widest component split in two
    (fewer EM iterations; a different local optimum than an independent fit).
    `search_step`: run the search on every `search_step`-th sample of each
    demonstration (BIC on that subset), then refit the chosen K on all samples
    starting from the subset's solution, for at most `refit_max_iter` EM
    iterations (default `max_iter`). Note that the subset's BIC is not the
    full data's: the likelihood term shrinks by the step, the penalty only
    by log(step), so a coarser step selects a smaller K. `progress(K, bic)` is
    called after each K.
    """
    ks = sorted({int(k) for k in k_range})
    if not ks or ks[0] < 1:
        raise GMMError(f"k_range: expected positive component counts, got {ks}")
    if patience is not None and int(patience) < 1:
        raise GMMError(f"patience: expected a positive number of K, got {patience}")
    if patience is not None:
        cap = int(k_cap) if k_cap is not None else 2 * ks[-1] + int(patience)
        if cap < ks[-1]:
            raise GMMError(f"k_cap: expected at least the range's largest K {ks[-1]}, got {cap}")
    else:
        cap = ks[-1] if k_cap is None else min(int(k_cap), ks[-1])
        ks = [k for k in ks if k <= cap]
    search = subsample(data, int(search_step))
    st = SecondMoments(search)
    rng = np.random.default_rng(random_state)
    best: TPGMM | None = None
    bics: dict[int, float] = {}
    prev: TPGMM | None = None
    n = search.data.shape[0]
    cap = min(cap, n)

    def candidates() -> Iterable[int]:
        yield from (k for k in ks if k <= cap)
        if patience is None:
            return
        k = ks[-1] + 1
        while k <= cap and best is not None and k - 1 - best.n_components < int(patience):
            yield k
            k += 1

    for k in candidates():
        if warm_start and prev is not None and prev.n_components == k - 1:
            init_k: Any = _split_component(prev)
        else:
            init_k = init
        res = run_em(search, k, tol, max_iter, reg_covar, init_k, rng, stats=st)
        model = TPGMM(res.priors, res.means, res.covariances)
        model.fit_info = res.info
        bic = tpgmm_bic(res.info["log_likelihood"], n, model.n_parameters)
        model.fit_info["bic"] = bic
        bics[k] = bic
        if best is None or bic < bics[best.n_components]:
            best = model
        prev = model
        if progress is not None:
            progress(k, bic)
    if best is None:
        raise GMMError(f"k_range: no K in {ks} fits {n} samples")
    chosen = best.n_components
    tried = max(bics)
    if patience is None:
        bracketed = chosen < tried or len(bics) == 1
    else:
        bracketed = tried - chosen >= int(patience)
    search_info = {
        "bic_curve": {int(k): float(v) for k, v in sorted(bics.items())},
        "bracketed": bool(bracketed),
        "k_at_cap": bool(chosen >= cap and len(bics) > 1),
        "k_cap": int(cap),
        "k_patience": None if patience is None else int(patience),
        "search_step": int(search_step),
        "search_samples": int(n),
    }
    if search is not data:
        start = (best.priors, best.means, best.covariances)
        refit_iter = max_iter if refit_max_iter is None else int(refit_max_iter)
        res = run_em(data, best.n_components, tol, refit_iter, reg_covar, start, rng)
        refit = TPGMM(res.priors, res.means, res.covariances)
        refit.fit_info = dict(res.info, bic_search=best.fit_info["bic"])
        best = refit
    best.fit_info.update(search_info)
    return best, bics
