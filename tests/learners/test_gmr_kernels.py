"""learners.gmm.gmr_kernels: the compiled batch GMR gives the numpy path's conditional means, on any rows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from learners.gmm import GMM, ShiftedData, fit_tpgmm
from learners.gmm import gmr as GM
from learners.gmm import gmr_kernels as GK
from learners.gmm.gaussians import NEGLIGIBLE_LOG_WEIGHT

pytestmark = pytest.mark.skipif(not GK.AVAILABLE, reason="numba (the 'fast' extra) is not installed")

IN, OUT = np.arange(6), np.arange(6, 9)


def _trajectory_model() -> tuple[GMM, np.ndarray]:
    """A GMM fitted on smooth low-noise trajectories (as the demonstrations: thin components along a path)."""
    rng = np.random.default_rng(21)
    t = np.linspace(0.0, 1.0, 600)[:, None]
    trials = [np.sin(np.pi * t * np.arange(1, 10) + 0.3 * j) + 1e-3 * rng.normal(size=(600, 9)) for j in range(4)]
    X = np.concatenate(trials)
    d = ShiftedData(X, np.zeros((4, 1, 9)), np.full(4, 600))
    m = fit_tpgmm(d, 10, init="time", max_iter=60, random_state=0)
    gmm = GMM(m.priors, m.means[:, 0], m.covariances[:, 0])
    return gmm, X[:, IN]


def _both(monkeypatch: pytest.MonkeyPatch, reg: GM.GMR, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    monkeypatch.setattr(GM, "use_kernels", True)
    fast = reg.predict(X)
    monkeypatch.setattr(GM, "use_kernels", False)
    return fast, reg.predict(X)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.allclose(a, b, rtol=1e-10, atol=1e-10 * np.nanmax(np.abs(b)), equal_nan=True))


def test_compiled_gmr_equals_the_numpy_path_on_trajectories_in_any_order(monkeypatch):
    gmm, X = _trajectory_model()
    reg = gmm.gmr(IN, OUT)
    rng = np.random.default_rng(3)
    unseen = X[:600] + 0.05 * np.sin(np.linspace(0, 3, 600))[:, None]  # a shifted variation of one trial
    for rows in (X, X[rng.permutation(X.shape[0])], unseen, X[:1], X[:37]):
        fast, plain = _both(monkeypatch, reg, rows)
        assert _close(fast, plain)
    # rows between components: several carry weight, the mixture is not one component's regression
    mid = 0.5 * (gmm.means[:-1, IN] + gmm.means[1:, IN])
    fast, plain = _both(monkeypatch, reg, mid)
    assert _close(fast, plain)


def test_the_bound_the_kernel_skips_by_never_exceeds_the_distance_and_skips_most():
    gmm, X = _trajectory_model()
    reg = gmm.gmr(IN, OUT)
    rows, cols, wmean_t, spectral, stack = GK.operands(reg.whiten, reg.whitened_mean, reg.regression)
    z = np.einsum("ni,kij->nkj", X, reg.whiten) - reg.whitened_mean[None]
    d = np.sqrt((z**2).sum(axis=2))  # exact Mahalanobis distances (n, K)
    logw = reg.log_norm - 0.5 * d**2
    skipped = 0
    for a in range(0, X.shape[0], GK.BLOCK):
        block = X[a : a + GK.BLOCK]
        centre = block.mean(axis=0)
        zc = np.einsum("i,kij->kj", centre, reg.whiten) - reg.whitened_mean
        lb = np.sqrt((zc**2).sum(axis=1)) * (1 - 1e-9) - spectral * np.linalg.norm(block - centre, axis=1)[:, None]
        assert np.all(lb <= d[a : a + GK.BLOCK] * (1 + 1e-12))
        top = logw[a : a + GK.BLOCK].max(axis=1, keepdims=True)
        skipped += int(np.sum((lb > 0) & (lb**2 > 2.0 * (reg.log_norm - top) - 2.0 * NEGLIGIBLE_LOG_WEIGHT)))
    assert skipped > 0.5 * d.size  # the test exercises the skipping (59 % of the pairs here)


def test_rows_the_kernel_leaves_far_or_not_finite(monkeypatch):
    gmm, X = _trajectory_model()
    reg = gmm.gmr(IN, OUT)
    bad = X[:100].copy()
    bad[5, 2] = np.nan
    bad[6, 0] = np.inf
    bad[40] *= 1e200  # squared distances overflow: the numpy path's scaled weights
    bad[41] = 1e300
    fast, plain = _both(monkeypatch, reg, bad)
    assert _close(fast, plain)
    assert np.isnan(fast[[5, 6]]).all() and np.isfinite(np.delete(fast, [5, 6], axis=0)).all()
    # a NaN row does not spoil its block's other rows (it did on the numpy path: the block's weights)
    good = np.delete(np.arange(100), [5, 6])
    assert _close(fast[good], _both(monkeypatch, reg, bad[good])[1])
    fast, plain = _both(monkeypatch, reg, np.full((30, 6), np.nan))
    assert np.isnan(fast).all() and np.isnan(plain).all()


@settings(max_examples=60, deadline=None)
@given(
    x=hnp.arrays(np.float64, (40, 2), elements=st.floats(-1e6, 1e6)),
    k=st.integers(1, 4),
    seed=st.integers(0, 3),
)
def test_compiled_gmr_equals_the_numpy_path_on_any_finite_input(x, k, seed):
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(k, 3)) * 3.0
    covs = np.stack([(lambda a: a @ a.T / 3 + 0.05 * np.eye(3))(rng.normal(size=(3, 3))) for _ in range(k)])
    reg = GMM(np.full(k, 1.0 / k), means, covs).gmr([0, 1], [2])
    with pytest.MonkeyPatch.context() as mp:
        fast, plain = _both(mp, reg, x)
    assert np.all(np.isfinite(fast))
    assert np.allclose(fast, plain, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(plain).max()))
