"""plugins.lut: nearest stored sample over (q, q̇), its τ, a causal low-pass shared by step and predict."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.signal import butter, sosfilt, sosfilt_zi

from learners.base import Demonstration, TaskFrames
from learners.errors import DemonstrationError
from learners.testing import synthetic_demonstrations
from plugins import lut_kernels
from plugins.lut import Lut, NearestSample, estimate_sample_rate


@pytest.fixture(scope="module")
def demos():
    return synthetic_demonstrations(n_samples=100, seed=5)


def test_lookup_is_the_nearest_stored_sample_then_the_filter(demos):
    learner = Lut().fit(demos)
    rep = learner.reproduce(TaskFrames.from_demonstration(demos[0]))
    rng = np.random.default_rng(0)
    q = demos[1].q + rng.normal(0, 0.05, size=demos[1].q.shape)
    qdot = demos[1].qdot
    stored = np.concatenate([np.hstack([d.q, d.qdot]) for d in demos])
    torques = np.concatenate([d.tau for d in demos])
    X = np.hstack([q, qdot])
    nearest = np.argmin(((X[:, None, :] - stored[None]) ** 2).sum(axis=2), axis=1)  # a plain scan
    raw = torques[nearest]
    sos = butter(4, 3.0, fs=100.0, output="sos")
    want, _ = sosfilt(sos, raw, axis=0, zi=sosfilt_zi(sos)[:, :, None] * raw[0])
    assert np.allclose(rep.predict(q, qdot), want, rtol=0, atol=1e-12)
    rep.reset()
    online = np.stack([rep.step(a, b) for a, b in zip(q, qdot, strict=True)])
    assert np.allclose(online, want, rtol=0, atol=1e-12)


def test_filter_passes_a_constant_and_damps_fast_switching(demos):
    learner = Lut(sample_rate_hz=100.0).fit(demos[:1])
    rep = learner.reproduce(TaskFrames.from_demonstration(demos[0]))
    d = demos[0]
    still = rep.predict(np.repeat(d.q[:1], 50, axis=0), np.repeat(d.qdot[:1], 50, axis=0))
    assert np.allclose(still, d.tau[0], atol=1e-9)
    alternate = np.where(np.arange(200)[:, None] % 2 == 0, d.q[:1], d.q[-1:])
    out = rep.predict(alternate, np.where(np.arange(200)[:, None] % 2 == 0, d.qdot[:1], d.qdot[-1:]))
    swing = np.abs(d.tau[0] - d.tau[-1]).max()
    assert np.abs(np.diff(out[100:], axis=0)).max() < 0.05 * swing


def test_sample_rate_from_t_or_100_hz_for_normalised_time(demos):
    assert estimate_sample_rate(demos) == pytest.approx(100.0)
    d = demos[0]
    slow = Demonstration(t=d.t * 2.0 + 5.0, q=d.q, qdot=d.qdot, tau=d.tau, task_points=d.task_points)
    assert estimate_sample_rate([slow]) == pytest.approx(50.0)
    norm = Demonstration(t=np.linspace(0, 1, d.n_samples), q=d.q, qdot=d.qdot, tau=d.tau, task_points=d.task_points)
    assert estimate_sample_rate([norm]) == 100.0
    assert Lut().fit([slow]).sample_rate_hz == pytest.approx(50.0)


def test_bad_filter_parameters_are_demonstration_errors(demos):
    with pytest.raises(DemonstrationError, match="cutoff_hz"):
        Lut(cutoff_hz=80.0).fit(demos)
    with pytest.raises(DemonstrationError, match="filter_order"):
        Lut(filter_order=0).fit(demos)
    with pytest.raises(DemonstrationError, match="sample_rate_hz"):
        Lut(sample_rate_hz=-1).fit(demos)


@given(
    q=hnp.arrays(
        np.float64,
        st.sampled_from([(10,), (9,), (2, 10), ()]),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    )
)
def test_step_accepts_valid_samples_and_rejects_others(demos, q):
    rep = Lut().fit(demos[:1]).reproduce(TaskFrames.from_demonstration(demos[0]))
    try:
        tau = rep.step(q, np.zeros(10))
    except DemonstrationError:
        assert q.shape != (10,) or not np.all(np.isfinite(q))
    else:
        assert q.shape == (10,) and np.all(np.isfinite(q)) and np.all(np.isfinite(tau))


def test_nearest_sample_is_exact_for_ties_far_queries_and_any_hint():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(0.0, 0.02, size=(300, 20)), axis=0)  # one trajectory in (q, q̇)
    samples = np.vstack([path, path[50:120], path + 0.3])  # rows 300..369 repeat 50..119: exact ties
    queries = np.vstack(
        [
            path[::7] + rng.normal(0.0, 0.01, size=path[::7].shape),  # near the stored trajectory
            path[::11] + 2.0,  # far from every stored sample
            samples[310:320],  # stored twice: the lower index wins
            rng.normal(0.0, 5.0, size=(20, 20)),
        ]
    )
    want = np.argmin(((queries[:, None, :] - samples[None]) ** 2).sum(axis=2), axis=1)  # a plain scan
    index = NearestSample(samples)
    assert np.array_equal(index.nearest(queries), want)
    search, hint = index.searcher(), -1
    for x, w in zip(queries, want, strict=True):
        got = search.nearest_one(x, hint)
        assert got == w
        assert search.nearest_one(x, int(rng.integers(samples.shape[0]))) == w  # any hint, same answer
        hint = got


def test_step_and_predict_pick_the_same_sample_among_duplicates(demos):
    d = demos[0]
    twice = [d, Demonstration(t=d.t, q=d.q, qdot=d.qdot, tau=d.tau + 1.0, task_points=d.task_points)]
    rep = Lut().fit(twice).reproduce(TaskFrames.from_demonstration(d))
    batch = rep.predict(d.q, d.qdot)
    online = np.stack([rep.step(a, b) for a, b in zip(d.q, d.qdot, strict=True)])
    assert np.allclose(batch, online, rtol=0, atol=1e-12)
    assert np.allclose(rep.predict(d.q[:1].repeat(80, axis=0), d.qdot[:1].repeat(80, axis=0)), d.tau[0], atol=1e-9)


@pytest.mark.skipif(not lut_kernels.AVAILABLE, reason="numba (the 'fast' extra) is not installed")
def test_the_compiled_search_finds_the_numpy_search_s_sample():
    rng = np.random.default_rng(11)
    path = np.cumsum(rng.normal(0.0, 0.02, size=(900, 20)), axis=0)
    samples = np.vstack([path, path[100:180], path[::3] + 0.05])  # exact ties and near neighbours
    queries = np.vstack(
        [
            path[::5] + rng.normal(0.0, 0.01, size=path[::5].shape),
            samples[905:915],
            path[::50] + 3.0,
            rng.normal(0.0, 1e151, size=(3, 20)),  # beyond the squared-distance range: the scan
        ]
    )
    compiled = NearestSample(samples).searcher()
    plain = NearestSample(samples).searcher()
    plain._kernel = None
    assert compiled._kernel is not None
    hint = -1
    for x in queries:
        want = plain.nearest_one(x, hint)
        assert compiled.nearest_one(x, hint) == want
        assert compiled.nearest_one(x, -1) == want
        assert compiled.nearest_one(x, int(rng.integers(samples.shape[0]))) == want
        hint = want
    assert compiled.nearest_one(np.full(20, np.nan), 3) == -1


def test_offline_filter_is_zero_phase_by_default_and_causal_on_request(demos):
    from scipy.signal import sosfiltfilt

    stored = np.concatenate([np.hstack([d.q, d.qdot]) for d in demos])
    torques = np.concatenate([d.tau for d in demos])
    d = demos[2]
    rng = np.random.default_rng(1)
    q = d.q + rng.normal(0, 0.05, size=d.q.shape)
    query = np.hstack([q, d.qdot])
    raw = torques[np.argmin(((query[:, None, :] - stored[None]) ** 2).sum(axis=2), axis=1)]
    lut = Lut().fit(demos)
    assert lut.get_params()["filter"] == "zero_phase"
    rep = lut.reproduce(TaskFrames.from_demonstration(d))
    sos = butter(4, 3.0, fs=lut.sample_rate_hz, output="sos")
    assert np.allclose(rep.predict_offline(q, d.qdot), sosfiltfilt(sos, raw, axis=0), atol=1e-12)
    # the on-line path stays causal whatever the off-line choice: predict equals step (the contract)
    zi = sosfilt_zi(sos)[:, :, None] * raw[0][None, None, :]
    assert np.allclose(rep.predict(q, d.qdot), sosfilt(sos, raw, axis=0, zi=zi)[0], atol=1e-12)
    causal = Lut(filter="causal").fit(demos).reproduce(TaskFrames.from_demonstration(d))
    assert np.array_equal(causal.predict_offline(q, d.qdot), causal.predict(q, d.qdot))
    with pytest.raises(DemonstrationError, match="filter"):
        Lut(filter="acausal")


def test_standard_scaling_searches_in_standardised_features(demos):
    stored = np.concatenate([np.hstack([d.q, d.qdot]) for d in demos])
    torques = np.concatenate([d.tau for d in demos])
    sd = stored.std(axis=0)
    d = demos[3]
    rng = np.random.default_rng(2)
    q = d.q + rng.normal(0, 0.05, size=d.q.shape)
    query = np.hstack([q, d.qdot])
    nearest = np.argmin((((query[:, None, :] - stored[None]) / sd) ** 2).sum(axis=2), axis=1)
    lut = Lut(scaling="standard", filter="causal").fit(demos)
    rep = lut.reproduce(TaskFrames.from_demonstration(d))
    sos = butter(4, 3.0, fs=lut.sample_rate_hz, output="sos")
    raw = torques[nearest]
    zi = sosfilt_zi(sos)[:, :, None] * raw[0][None, None, :]
    want = sosfilt(sos, raw, axis=0, zi=zi)[0]
    assert np.allclose(rep.predict(q, d.qdot), want, atol=1e-12)
    online = np.stack([rep.step(a, b) for a, b in zip(q, d.qdot, strict=True)])
    assert np.allclose(online, want, atol=1e-9)
    # the scale travels with the model file
    state = lut.get_state()
    assert np.allclose(state["feature_scale"], sd)
    loaded = Lut(scaling="standard", filter="causal")
    loaded.set_state(state)
    assert np.allclose(loaded.reproduce(TaskFrames.from_demonstration(d)).predict(q, d.qdot), want, atol=1e-12)
    with pytest.raises(DemonstrationError, match="scaling"):
        Lut(scaling="minmax")


@pytest.mark.skipif(not lut_kernels.AVAILABLE, reason="numba (the 'fast' extra) is not installed")
@pytest.mark.parametrize("scaling", ["none", "standard"])
def test_the_compiled_step_equals_the_numpy_step_on_any_input(demos, monkeypatch, scaling):
    lut = Lut(scaling=scaling).fit(demos)
    frames = TaskFrames.from_demonstration(demos[0])
    fast, search_only, plain = (lut.reproduce(frames) for _ in range(3))
    search_only._state = None  # the compiled search, the filter in numpy
    plain._state = None
    plain._index._kernel = None  # no compiled code at all
    calls = []
    kernel = lut_kernels.step_kernel
    assert kernel is not None and fast._state is not None

    def counted(*args):  # type: ignore[no-untyped-def]
        calls.append(1)
        return kernel(*args)

    monkeypatch.setattr(lut_kernels, "step_kernel", counted)
    rng = np.random.default_rng(8)
    d = demos[2]
    wide = np.hstack([d.q, d.qdot])  # q and q̇ as strided column views below
    inputs = [(a + rng.normal(0, 0.02, 10), b) for a, b in zip(d.q, d.qdot, strict=True)]
    inputs[10] = (wide[10, :10], wide[10, 10:])  # views (contiguous)
    inputs[11] = (np.asfortranarray(np.vstack([d.q[11], d.q[11]])).T[:, 0], d.qdot[11])  # not contiguous
    inputs[12] = (np.round(d.q[12] * 0).astype(np.int64), d.qdot[12])  # not float64
    inputs[13] = (d.q[13] + 1e151, d.qdot[13])  # beyond the squared-distance range: the scaled scan
    inputs[14] = (d.q[14].tolist(), d.qdot[14])  # not an array
    for j, (a, b) in enumerate(inputs):
        if j == 30:
            for r in (fast, search_only, plain):
                r.reset()
        outs = [r.step(a, b) for r in (fast, search_only, plain)]
        assert np.allclose(outs[0], outs[2], rtol=0, atol=1e-12) and np.allclose(outs[1], outs[2], rtol=0, atol=1e-12)
    for r in (fast, search_only, plain):
        with pytest.raises(DemonstrationError, match="nan|NaN|finite"):
            r.step(np.full(10, np.nan), d.qdot[0])
    # a refused sample leaves the filter as it was
    outs = [r.step(d.q[40], d.qdot[40]) for r in (fast, search_only, plain)]
    assert np.allclose(outs[0], outs[2], rtol=0, atol=1e-12) and np.allclose(outs[1], outs[2], rtol=0, atol=1e-12)
    assert len(calls) > 0.8 * len(inputs)  # the compiled step did the usual samples
