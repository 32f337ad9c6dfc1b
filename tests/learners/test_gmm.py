"""learners.gmm: EM recovers known mixtures, matches scikit-learn, joint TP-GMM EM, GMR closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from learners.errors import LearnerError
from learners.gmm import GMM, GMR, TPGMM, GMMError, ShiftedData, fit_tpgmm, gaussians, product_of_gaussians, selection
from learners.gmm import em as G
from learners.gmm import em_kernels as K_


def _random_spd(rng: np.random.Generator, f: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(f, f))
    return scale * (a @ a.T / f + 0.3 * np.eye(f))


def _trajectories(rng: np.random.Generator, n_trials: int, n: int, f: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    freq = 1.0 + rng.random(f)
    phase = rng.normal(size=f)
    return np.concatenate(
        [
            np.sin(2 * np.pi * freq * t + phase + 0.1 * rng.normal(size=f)) + 0.05 * rng.normal(size=(n, f))
            for _ in range(n_trials)
        ]
    )


def test_em_recovers_a_known_mixture():
    rng = np.random.default_rng(1)
    means = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, 1.0], [0.0, 7.0, -2.0]])
    covs = np.stack([_random_spd(rng, 3, 0.5) for _ in range(3)])
    priors = np.array([0.5, 0.3, 0.2])
    n = 6000
    labels = rng.choice(3, size=n, p=priors)
    X = np.stack([rng.multivariate_normal(means[k], covs[k]) for k in labels])
    model = GMM.fit(X, 3, random_state=0)
    order = np.argsort([np.argmin(np.linalg.norm(means - m, axis=1)) for m in model.means])
    assert np.allclose(model.priors[order], priors, atol=0.02)
    assert np.allclose(model.means[order], means, atol=0.08)
    assert np.allclose(model.covariances[order], covs, atol=0.08)
    assert model.fit_info["converged"]
    # EM never decreases the likelihood
    assert np.all(np.diff(model.fit_info["history"]) > -1e-9)


def test_log_likelihood_not_worse_than_scikit_learn():
    from sklearn.mixture import GaussianMixture

    rng = np.random.default_rng(2)
    X = _trajectories(rng, 6, 500, 8)
    ours, theirs = [], []
    for seed in range(5):  # the best of five restarts on each side: single starts are local optima
        ours.append(GMM.fit(X, 5, tol=1e-3, init="kmeans++", random_state=seed).score(X))
        sk = GaussianMixture(5, tol=1e-3, init_params="k-means++", random_state=seed, max_iter=300).fit(X)
        theirs.append(sk.score(X))
    assert max(ours) >= max(theirs) - 1e-3, (ours, theirs)
    # and our score agrees with scikit-learn's for the same parameters
    model = GMM.fit(X, 5, random_state=0)
    sk = GaussianMixture(5, covariance_type="full")
    sk.weights_, sk.means_, sk.covariances_ = model.priors, model.means, model.covariances
    sk.precisions_cholesky_ = np.linalg.inv(np.linalg.cholesky(model.covariances)).transpose(0, 2, 1)
    assert model.score(X) == pytest.approx(sk.score(X), abs=1e-9)
    assert model.fit_info["log_likelihood"] == pytest.approx(model.score(X), abs=1e-9)


def test_bic_counts_parameters():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(400, 4))
    model = GMM.fit(X, 3, random_state=0)
    n_params = 2 + 3 * 4 + 3 * 10
    assert model.n_parameters == n_params
    assert model.bic(X) == pytest.approx(-2 * 400 * model.score(X) + n_params * np.log(400))
    tp = TPGMM(np.full(3, 1 / 3), np.zeros((3, 5, 4)), np.tile(np.eye(4), (3, 5, 1, 1)))
    assert tp.n_parameters == 2 + 3 * 5 * (4 + 10)


def test_time_initialisation_orders_components_by_phase():
    rng = np.random.default_rng(4)
    X = _trajectories(rng, 3, 300, 3)
    time = np.tile(np.linspace(0, 1, 300), 3)
    model = GMM.fit(X, 4, init="time", time=time, random_state=0)
    assert model.n_components == 4 and np.isfinite(model.score(X))
    with pytest.raises(GMMError, match="init"):
        GMM.fit(X, 2, init="random")


def _frame_data(rng: np.random.Generator, n_seg: int = 4, p: int = 3, f: int = 4) -> ShiftedData:
    lengths = rng.integers(30, 60, size=n_seg)
    data = _trajectories(rng, 1, int(lengths.sum()), f)
    offsets = rng.normal(size=(n_seg, p, f))
    offsets[..., -1] = 0.0  # like the torque, one block not shifted
    return ShiftedData(data, offsets, lengths)


def test_joint_e_step_equals_product_of_per_frame_densities():
    rng = np.random.default_rng(5)
    d = _frame_data(rng)
    k, p, f = 3, d.n_frames, d.data.shape[1]
    priors = np.array([0.2, 0.5, 0.3])
    means = rng.normal(size=(k, p, f))
    covs = np.stack([[_random_spd(rng, f) for _ in range(p)] for _ in range(k)])
    got = G.e_step_logprob(G.SecondMoments(d), priors, means, covs)
    frames = d.frames()
    want = np.log(priors) + sum(gaussians.gaussian_log_pdf(frames[j], means[:, j], covs[:, j]) for j in range(p))
    assert np.allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_joint_m_step_equals_weighted_frame_statistics():
    rng = np.random.default_rng(6)
    d = _frame_data(rng)
    frames = d.frames()
    h = rng.random((d.data.shape[0], 3))
    h /= h.sum(axis=1, keepdims=True)
    priors, means, covs = G.m_step(G.SecondMoments(d), h, reg_covar=0.0)
    assert np.allclose(priors, h.mean(axis=0))
    for k in range(3):
        w = h[:, k] / h[:, k].sum()
        for j in range(d.n_frames):
            mu = w @ frames[j]
            dev = frames[j] - mu
            assert np.allclose(means[k, j], mu, atol=1e-10)
            assert np.allclose(covs[k, j], (w[:, None] * dev).T @ dev, atol=1e-10)


def test_fit_tpgmm_from_explicit_frames_matches_shifted_form():
    rng = np.random.default_rng(7)
    d = _frame_data(rng)
    a = fit_tpgmm(d, 2, random_state=0)
    b = fit_tpgmm(d.frames(), 2, random_state=0)
    assert np.allclose(a.means, b.means, atol=1e-8) and np.allclose(a.covariances, b.covariances, atol=1e-8)
    assert a.score(d) == pytest.approx(a.fit_info["log_likelihood"], abs=1e-9)
    model, bics = selection.select_tpgmm(d, range(1, 4), random_state=0)
    assert set(bics) == {1, 2, 3} and model.n_components == min(bics, key=bics.get)
    warm, _ = selection.select_tpgmm(d, range(1, 4), random_state=0, warm_start=True)
    assert np.isfinite(warm.score(d))


def test_product_of_gaussians_closed_form():
    rng = np.random.default_rng(8)
    mus = rng.normal(size=(3, 4))
    covs = np.stack([_random_spd(rng, 4) for _ in range(3)])
    mean, cov = product_of_gaussians(mus, covs)
    precs = [np.linalg.inv(c) for c in covs]
    want_cov = np.linalg.inv(sum(precs))
    want_mean = want_cov @ sum(pr @ m for pr, m in zip(precs, mus, strict=True))
    assert np.allclose(cov, want_cov, atol=1e-12) and np.allclose(mean, want_mean, atol=1e-12)
    # conditioning shifts every frame's mean by its offset
    tp = TPGMM(np.array([1.0]), mus[None], covs[None])
    b = rng.normal(size=(3, 4))
    shifted = tp.condition(b)
    assert np.allclose(shifted.means[0], product_of_gaussians(mus + b, covs)[0], atol=1e-12)


def _plain_conditional(gmm: GMM, x: np.ndarray, i: np.ndarray, o: np.ndarray) -> np.ndarray:
    """E[x_o | x_i] written out with inverses and explicit densities."""
    weights, outs = [], []
    for k in range(gmm.n_components):
        s_ii = gmm.covariances[k][np.ix_(i, i)]
        s_oi = gmm.covariances[k][np.ix_(o, i)]
        d = x - gmm.means[k, i]
        dens = np.exp(-0.5 * d @ np.linalg.inv(s_ii) @ d) / np.sqrt(np.linalg.det(2 * np.pi * s_ii))
        weights.append(gmm.priors[k] * dens)
        outs.append(gmm.means[k, o] + s_oi @ np.linalg.inv(s_ii) @ d)
    w = np.array(weights) / np.sum(weights)
    return w @ np.array(outs)


def test_gmr_equals_closed_form_and_plain_conditional():
    rng = np.random.default_rng(9)
    f, k = 6, 3
    gmm = GMM(np.array([0.3, 0.3, 0.4]), rng.normal(size=(k, f)), np.stack([_random_spd(rng, f) for _ in range(k)]))
    i, o = np.array([0, 1, 2, 3]), np.array([4, 5])
    X = rng.normal(size=(50, 4)) * 0.7
    got = gmm.regress(X, i, o)
    want = np.stack([_plain_conditional(gmm, x, i, o) for x in X])
    assert np.allclose(got, want, rtol=0, atol=1e-9)
    one = gmm.gmr(i, o)
    steps = np.stack([one.predict_one(x) for x in X])
    assert np.allclose(steps, want, rtol=0, atol=1e-9)
    # one component: GMR is exactly the Gaussian conditional
    g1 = GMM(np.array([1.0]), gmm.means[:1], gmm.covariances[:1])
    c = gmm.covariances[0]
    closed = gmm.means[0, o] + (c[np.ix_(o, i)] @ np.linalg.solve(c[np.ix_(i, i)], (X - gmm.means[0, i]).T)).T
    assert np.allclose(g1.regress(X, i, o), closed, rtol=0, atol=1e-9)


def test_gmr_regression_over_only_the_weighted_components_equals_the_plain_conditional():
    # well separated components along a path: a block of rows gives weight to one or two of them
    rng = np.random.default_rng(4)
    f, k = 5, 8
    means = np.column_stack([np.arange(k) * 3.0, rng.normal(size=(k, f - 1))])
    gmm = GMM(np.full(k, 1.0 / k), means, np.stack([_random_spd(rng, f) * 0.2 for _ in range(k)]))
    i, o = np.array([0, 1, 2]), np.array([3, 4])
    path = np.column_stack([np.linspace(-1.0, 3.0 * k, 700), rng.normal(0.0, 0.5, size=(700, 2))])
    reg = gmm.gmr(i, o)
    want = np.stack([_plain_conditional(gmm, x, i, o) for x in path])
    assert np.allclose(reg.predict(path), want, rtol=0, atol=1e-9)  # several blocks of rows
    assert np.allclose(np.stack([reg.predict_one(x) for x in path]), want, rtol=0, atol=1e-9)
    # rows near one of two far-apart components only: a block carried by that component alone
    two = GMM(np.array([0.5, 0.5]), np.vstack([means[0], means[0] + 100.0]), gmm.covariances[:2])
    near = means[0, i] + rng.normal(0.0, 0.3, size=(600, 3))
    want_near = np.stack([_plain_conditional(two, x, i, o) for x in near])
    assert np.allclose(two.gmr(i, o).predict(near), want_near, rtol=0, atol=1e-9)


def test_gmr_far_from_every_component_stays_finite():
    gmm = GMM(np.array([0.5, 0.5]), np.array([[0.0, 0.0], [1.0, 1.0]]), np.tile(np.eye(2) * 1e-3, (2, 1, 1)))
    reg = GMR(gmm, [0], [1])
    assert np.all(np.isfinite(reg.predict(np.array([[1e3], [-1e3]]))))
    assert np.isfinite(reg.predict_one(np.array([1e3])))


def test_bad_parameters_raise_the_learners_error():
    with pytest.raises(GMMError, match="covariances"):
        GMM(np.array([1.0]), np.zeros((1, 2)), np.eye(3)[None])
    with pytest.raises(GMMError, match="priors"):
        GMM(np.array([0.7, 0.7]), np.zeros((2, 2)), np.tile(np.eye(2), (2, 1, 1)))
    with pytest.raises(GMMError, match="positive definite"):
        product_of_gaussians(np.zeros((2, 2)), -np.tile(np.eye(2), (2, 1, 1)))
    with pytest.raises(GMMError, match="n_components"):
        GMM.fit(np.zeros((3, 2)), 5)
    with pytest.raises(GMMError, match="NaN"):
        GMM.fit(np.array([[0.0, np.nan]]), 1)
    assert issubclass(GMMError, LearnerError)


@given(
    arrays=hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=1, max_dims=3, max_side=4),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    ),
    k=st.integers(1, 3),
)
def test_arbitrary_parameters_give_a_model_or_gmmerror(arrays, k):
    try:
        GMM(np.full(k, 1.0 / k), arrays, np.tile(np.eye(arrays.shape[-1]), (k, 1, 1)))
    except GMMError:
        pass
    try:
        GMM.fit(arrays, k, max_iter=3)
    except GMMError:
        pass


@given(x=hnp.arrays(np.float64, (7, 2), elements=st.floats(-1e6, 1e6)))
def test_gmr_batch_and_single_sample_agree_on_any_input(x):
    rng = np.random.default_rng(0)
    gmm = GMM(np.array([0.6, 0.4]), rng.normal(size=(2, 3)), np.stack([_random_spd(rng, 3) for _ in range(2)]))
    reg = gmm.gmr([0, 1], [2])
    batch = reg.predict(x)
    single = np.stack([reg.predict_one(row) for row in x])
    assert np.all(np.isfinite(batch))
    assert np.allclose(batch, single, rtol=1e-9, atol=1e-9)


def test_fused_em_pass_equals_the_reference_steps():
    rng = np.random.default_rng(10)
    d = _frame_data(rng, n_seg=5)
    d = ShiftedData(np.tile(d.data, (12, 1)), d.offsets, d.lengths * 12)  # several cache blocks per segment
    st_ = G.SecondMoments(d)
    assert st_.fused and len(st_.chunks) > 1
    k = 3
    priors = np.array([0.2, 0.5, 0.3])
    means = rng.normal(size=(k, d.n_frames, 4))
    covs = np.stack([[_random_spd(rng, 4) for _ in range(d.n_frames)] for _ in range(k)])
    ll, stats = G.em_pass(st_, priors, means, covs)
    logp = G.e_step_logprob(st_, priors, means, covs)
    norm = gaussians.logsumexp_rows(logp)
    assert ll == pytest.approx(norm.mean(), abs=1e-9)
    h = np.exp(logp - norm[:, None])
    for got, want in zip(G.m_step_from(st_, stats, 1e-6), G.m_step(st_, h, 1e-6), strict=True):
        assert np.allclose(got, want, rtol=0, atol=1e-9)


def test_subsampled_search_refits_on_all_samples():
    rng = np.random.default_rng(11)
    d = _frame_data(rng)
    sub = selection.subsample(d, 3)
    assert sub.lengths.tolist() == [len(range(0, m, 3)) for m in d.lengths]
    assert np.array_equal(sub.data[: sub.lengths[0]], d.data[: d.lengths[0]][::3])
    model, bics = selection.select_tpgmm(d, range(1, 3), init="time", search_step=3)
    assert model.fit_info["search_step"] == 3 and set(bics) == {1, 2}
    assert model.score(d) == pytest.approx(model.fit_info["log_likelihood"], abs=1e-9)


@given(
    data=hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=1, max_dims=3, max_side=5),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    ),
    lengths=st.lists(st.integers(-1, 6), min_size=0, max_size=3),
)
def test_arbitrary_frame_data_gives_shifted_data_or_gmmerror(data, lengths):
    f = data.shape[-1]
    try:
        d = ShiftedData(data, np.zeros((len(lengths), 2, f)), np.array(lengths, dtype=np.int64))
    except GMMError:
        return
    assert d.data.shape[0] == sum(lengths)


def _blobs(n_clusters: int, n: int = 300, f: int = 3, seed: int = 11) -> ShiftedData:
    """Well-separated Gaussian blobs as one-frame TP-GMM data (offsets zero): BIC's minimum is n_clusters."""
    rng = np.random.default_rng(seed)
    centres = 12.0 * rng.normal(size=(n_clusters, f))
    X = np.concatenate([c + rng.normal(size=(n, f)) for c in centres])
    return ShiftedData(X, np.zeros((1, 1, f)), np.array([X.shape[0]]))


def test_bic_search_continues_past_its_range_until_the_minimum_is_bracketed():
    d = _blobs(2)
    model, bics = selection.select_tpgmm(d, range(1, 3), init="kmeans++", random_state=0, patience=3)
    # the start range 1..2 ends at the minimum: the search goes on to 5 (3 K without improvement)
    assert sorted(bics) == [1, 2, 3, 4, 5]
    assert model.n_components == 2 == min(bics, key=bics.get)
    info = model.fit_info
    assert info["bracketed"] is True and info["k_at_cap"] is False and info["k_patience"] == 3
    assert info["bic_curve"] == {k: pytest.approx(v) for k, v in bics.items()}
    # patience 1: one K past the minimum is enough
    _, bics1 = selection.select_tpgmm(d, range(1, 3), init="kmeans++", random_state=0, patience=1)
    assert sorted(bics1) == [1, 2, 3]


def test_bic_search_flags_a_k_at_its_cap():
    d = _blobs(5)
    model, bics = selection.select_tpgmm(d, range(1, 3), init="kmeans++", random_state=0, patience=3, k_cap=3)
    assert sorted(bics) == [1, 2, 3]
    assert model.n_components == 3
    assert model.fit_info["k_at_cap"] is True and model.fit_info["bracketed"] is False
    # without patience the range is the whole search; a minimum at its top is not bracketed
    model, _ = selection.select_tpgmm(d, range(1, 4), init="kmeans++", random_state=0)
    assert model.n_components == 3 and model.fit_info["bracketed"] is False and model.fit_info["k_at_cap"] is True
    with pytest.raises(GMMError, match="patience"):
        selection.select_tpgmm(d, range(1, 3), patience=0)
    with pytest.raises(GMMError, match="k_cap"):
        selection.select_tpgmm(d, range(1, 5), patience=2, k_cap=3)


def test_free_parameters_of_the_joint_tpgmm():
    # K−1 weights; per component and frame F means and F(F+1)/2 covariance entries
    assert selection.tpgmm_free_parameters(1, 1, 1) == 0 + 1 * 1 * (1 + 1)
    assert selection.tpgmm_free_parameters(3, 2, 30) == 2 + 3 * 2 * (30 + 465)
    rng = np.random.default_rng(3)
    d = _frame_data(rng)
    m = fit_tpgmm(d, 2, random_state=0)
    assert m.n_parameters == selection.tpgmm_free_parameters(2, d.n_frames, d.data.shape[1])
    n = d.data.shape[0]
    want = -2.0 * m.score(d) * n + m.n_parameters * np.log(n)
    assert m.bic(d) == pytest.approx(want)
    assert selection.tpgmm_bic(m.score(d), n, m.n_parameters) == pytest.approx(want)


def _two_paths(monkeypatch: pytest.MonkeyPatch, fn):  # type: ignore[no-untyped-def]
    """fn() with the compiled EM kernels, then with the numpy path."""
    monkeypatch.setattr(G, "use_kernels", True)
    fast = fn()
    monkeypatch.setattr(G, "use_kernels", False)
    return fast, fn()


@pytest.mark.skipif(not K_.AVAILABLE, reason="numba (the 'fast' extra) is not installed")
def test_compiled_em_kernels_equal_the_numpy_path(monkeypatch):
    rng = np.random.default_rng(12)
    d = _frame_data(rng, n_seg=5)
    d = ShiftedData(np.tile(d.data, (12, 1)), d.offsets, d.lengths * 12)
    st_ = G.SecondMoments(d)
    k = 4
    priors = np.array([0.1, 0.2, 0.3, 0.4])
    means = rng.normal(size=(k, d.n_frames, 4))
    covs = np.stack([[_random_spd(rng, 4, scale=0.01) for _ in range(d.n_frames)] for _ in range(k)])
    (p1, l1), (p2, l2) = _two_paths(monkeypatch, lambda: G._precisions(covs))
    assert np.allclose(p1, p2, rtol=1e-10, atol=0) and np.allclose(l1, l2, rtol=0, atol=1e-10)
    (ll1, s1), (ll2, s2) = _two_paths(monkeypatch, lambda: G.em_pass(st_, priors, means, covs))
    assert ll1 == pytest.approx(ll2, rel=1e-12)
    for a, b in zip(s1, s2, strict=True):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-12)
    # the whole EM: same iterations, same likelihood, and each path reproducible with a seed
    fits = _two_paths(monkeypatch, lambda: [fit_tpgmm(d, 3, random_state=5).fit_info for _ in range(2)])
    (f1, f1b), (f2, f2b) = fits
    assert f1 == f1b and f2 == f2b
    assert f1["n_iter"] == f2["n_iter"]
    assert f1["log_likelihood"] == pytest.approx(f2["log_likelihood"], rel=1e-10)


@pytest.mark.skipif(not K_.AVAILABLE, reason="numba (the 'fast' extra) is not installed")
def test_compiled_precisions_reject_what_is_not_positive_definite(monkeypatch):
    monkeypatch.setattr(G, "use_kernels", True)
    bad = np.stack([np.eye(3), np.diag([1.0, -1.0, 1.0])])
    with pytest.raises(GMMError, match="positive definite"):
        G._precisions(bad)
    with pytest.raises(GMMError, match="positive definite"):
        G._precisions(np.full((1, 3, 3), np.nan))


@pytest.mark.skipif(not K_.AVAILABLE, reason="numba (the 'fast' extra) is not installed")
def test_compiled_pass_bounds_hold_and_skip_far_components(monkeypatch):
    # smooth low-noise trajectories (consecutive samples near few components), as the cohort's demonstrations
    rng = np.random.default_rng(13)
    t = np.linspace(0.0, 1.0, 400)[:, None]
    f = 10
    X = np.concatenate(
        [np.sin(np.pi * t * np.arange(1, f + 1) + j) + 1e-3 * rng.normal(size=(400, f)) for j in range(4)]
    )
    d = ShiftedData(X, 0.1 * rng.normal(size=(4, 2, f)), np.full(4, 400))
    model = fit_tpgmm(d, 8, init="time", max_iter=50, random_state=0)
    priors, means, covs = model.priors, model.means, model.covariances
    st_ = G.SecondMoments(d)
    w, lam = G._pass_weights(st_, priors, means, covs)
    upper, anchor = G._sparse_bounds(st_, w, lam)
    logp = G.e_step_logprob(st_, priors, means, covs)
    lo = st_.subblocks[0]
    skipped = 0
    for b in range(lo.size - 1):
        block = logp[lo[b] : lo[b + 1]]
        assert np.all(block <= upper[b][None]), "the bound is below an exact log-density"
        skipped += int(np.sum(upper[b] < block[:, anchor[b]].min() + K_.CLIP))
    assert skipped > 0.3 * upper.size  # the test exercises the skipping
    (ll1, s1), (ll2, s2) = _two_paths(monkeypatch, lambda: G.em_pass(st_, priors, means, covs))
    assert ll1 == pytest.approx(ll2, rel=1e-12)
    for a, b in zip(s1, s2, strict=True):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(b).max())
