"""daq.kernels: the compiled single-sample paths of the daemon equal their references (scipy, the numpy paths)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.spatial.transform import Rotation

from daq import kernels
from daq.body import mvn
from daq.processing import StreamingLowpass, butter_sos
from daq.rotations import quat_to_matrix

compiled = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba (the 'fast' extra) is not installed")


@pytest.fixture
def no_kernels(monkeypatch):
    """The numpy paths, as without numba (the module's compiled entries unset for the test)."""
    for name in ("sos_step", "q_from_joint_angles", "q_from_segment_quats", "quat_to_matrix_small"):
        monkeypatch.setattr(kernels, name, None)


def _reference_sosfilt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    flat = x.reshape(x.shape[0], -1)
    zi = signal.sosfilt_zi(sos)[:, :, None] * flat[0][None, None, :]
    y, _ = signal.sosfilt(sos, flat, axis=0, zi=zi)
    return y.reshape(x.shape)


def _stepped(lp: StreamingLowpass, x: np.ndarray) -> np.ndarray:
    return np.stack([lp.step(row) for row in x])


@pytest.mark.parametrize("use_compiled", [True, False])
@pytest.mark.parametrize(
    ("order", "cutoff", "shape"), [(4, 10.0, (3, 6)), (4, 1.5, (10,)), (2, 20.0, (1,)), (5, 3, (4,))]
)
def test_streaming_step_equals_sosfilt_with_zi(use_compiled, order, cutoff, shape, monkeypatch):
    """Sample by sample, compiled or numpy twin: the numbers of scipy's sosfilt over the block, bit for bit."""
    if use_compiled:
        if not kernels.load():
            pytest.skip("numba (the 'fast' extra) is not installed")
    else:
        monkeypatch.setattr(kernels, "sos_step", None)
    rng = np.random.default_rng(order * 100 + len(shape))
    x = rng.normal(0.0, 3.0, (400,) + shape) + rng.normal(0.0, 10.0, shape)
    lp = StreamingLowpass(order, cutoff, 100.0)
    np.testing.assert_array_equal(_stepped(lp, x), _reference_sosfilt(butter_sos(order, cutoff, 100.0), x))


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=2, max_size=60),
    st.floats(0.5, 45.0),
    st.integers(1, 6),
)
def test_streaming_step_equals_sosfilt_property(values, cutoff, order):
    kernels.load()
    x = np.array(values).reshape(-1, 1) * np.array([1.0, -0.5])
    lp = StreamingLowpass(order, cutoff, 100.0)
    np.testing.assert_allclose(
        _stepped(lp, x), _reference_sosfilt(butter_sos(order, cutoff, 100.0), x), rtol=1e-12, atol=1e-9
    )


def test_streaming_step_continues_a_block_and_vice_versa():
    """step after process and process after step carry one state, as scipy over the whole stream."""
    kernels.load()
    rng = np.random.default_rng(3)
    x = rng.normal(size=(300, 3, 6))
    lp = StreamingLowpass(4, 10.0, 100.0)
    out = np.concatenate([lp.process(x[:100]), _stepped(lp, x[100:200]), lp.process(x[200:])])
    np.testing.assert_allclose(out, _reference_sosfilt(lp.sos, x), rtol=1e-13, atol=1e-12)


def test_streaming_step_keeps_its_shape_check():
    lp = StreamingLowpass(4, 10.0, 100.0)
    lp.step(np.zeros((3, 6)))
    with pytest.raises(Exception, match="expected samples of shape"):
        lp.step(np.zeros(18))


def _wrapped_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.angle(np.exp(1j * (a - b)))).max())


def _mvn_cases(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for i in range(n):
        q = rng.uniform(-1.4, 1.4, 10)
        joints = {key: v + rng.normal(0.0, 5.0, 3) for key, v in mvn.mvn_joint_angles_from_q(q).items()}
        segments = {
            seg: (rng.normal(size=3), quat * rng.uniform(0.5, 2.0))
            for seg, quat in mvn.mvn_segments_from_q(q, pelvis=rng.normal(size=4)).items()
        }
        table = mvn.mvn_table({5: -1.0, 8: -1.0}, {6: 0.3, 0: -0.1}) if i % 2 else mvn.MVN_TO_Q
        yield joints, segments, table


@compiled
def test_q_from_mvn_compiled_equals_numpy(monkeypatch):
    """One MVN sample: q from joint angles (default and a lab's table) and from segments, both paths."""
    kernels.load()
    cases = list(_mvn_cases(300, 7))
    fast = [(mvn.q_from_mvn_joint_angles(j, t), mvn.q_from_mvn_segments(s)) for j, s, t in cases]
    monkeypatch.setattr(kernels, "q_from_joint_angles", None)
    monkeypatch.setattr(kernels, "q_from_segment_quats", None)
    for (qj, qs), (j, s, t) in zip(fast, cases, strict=True):
        assert _wrapped_difference(qj, mvn.q_from_mvn_joint_angles(j, t)) < 1e-12
        assert _wrapped_difference(qs, mvn.q_from_mvn_segments(s)) < 1e-12


@compiled
def test_q_from_mvn_compiled_keeps_the_errors():
    """What the compiled path cannot take goes to the numpy path, which says what is wrong."""
    kernels.load()
    joints, segments, _ = next(_mvn_cases(1, 8))
    bad = dict(joints)
    bad[mvn.MVN_JOINTS["jRightElbow"]] = np.array([np.nan, 0.0, 0.0])
    with pytest.raises(Exception, match="finite"):
        mvn.q_from_mvn_joint_angles(bad)
    missing = {k: v for k, v in joints.items() if k != mvn.MVN_JOINTS["jL5S1"]}
    with pytest.raises(Exception, match="jL5S1"):
        mvn.q_from_mvn_joint_angles(missing)
    zero = dict(segments)
    zero[9] = (np.zeros(3), np.zeros(4))
    with pytest.raises(Exception, match="unit quaternion"):
        mvn.q_from_mvn_segments(zero)
    batch = {k: np.stack([v, v]) for k, v in joints.items()}  # (N, 3): the numpy batch path
    assert mvn.q_from_mvn_joint_angles(batch).shape == (2, 10)


@compiled
def test_quat_to_matrix_compiled_equals_scipy():
    kernels.load()
    rng = np.random.default_rng(5)
    quats = rng.normal(size=(3, 4)) * rng.uniform(0.1, 10.0, (3, 1))
    expected = Rotation.from_quat(quats, scalar_first=True).as_matrix()
    np.testing.assert_allclose(quat_to_matrix(quats), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(quats[0]), expected[0], rtol=0, atol=1e-15)
    with_zero = np.vstack([quats, np.zeros(4), [np.nan, 0, 0, 1]])
    out = quat_to_matrix(with_zero)
    assert np.isnan(out[3:]).all() and np.allclose(out[:3], expected, atol=1e-15)


def test_quat_to_matrix_numpy_path(no_kernels):
    quats = np.random.default_rng(6).normal(size=(3, 4))
    np.testing.assert_allclose(quat_to_matrix(quats), Rotation.from_quat(quats, scalar_first=True).as_matrix())


@compiled
@pytest.mark.parametrize("masses", [(0.4, 0.3, 0.25), (0.0, 0.0, 0.0), (0.0, 0.5, 0.0)])
def test_compensate_compiled_equals_numpy(masses, monkeypatch):
    """One tick's cuff gravity, offsets and bias: the kernel's numbers are the numpy path's."""
    from daq.processing import Compensation

    kernels.load()
    rng = np.random.default_rng(int(10 * sum(masses)))
    comp = Compensation(
        masses=np.array(masses),
        coms=rng.normal(0, 0.05, (3, 3)),
        offsets=rng.normal(0, 1, (3, 6)),
        biases={"a": rng.normal(0, 1, (3, 6))},
    )
    cases = []
    for _ in range(50):
        R = quat_to_matrix(rng.normal(size=(3, 4)))
        cases.append((rng.normal(0, 20, (3, 6)), R, comp.bias_for("a")))
    cases.append((rng.normal(0, 20, (3, 6)), np.full((3, 3, 3), np.nan), comp.bias_for(None)))  # zero quaternions
    fast = [comp.compensate(w, R, b) for w, R, b in cases]
    monkeypatch.setattr(kernels, "compensate", None)
    for got, (w, R, b) in zip(fast, cases, strict=True):
        np.testing.assert_allclose(got, comp.compensate(w, R, b), rtol=1e-15, atol=1e-13)


@compiled
def test_slerp_pair_compiled_equals_numpy(monkeypatch):
    from daq.rotations import quaternion_slerp

    kernels.load()
    rng = np.random.default_rng(9)
    cases = []
    for i in range(300):
        q0 = rng.normal(size=4)
        q0 /= np.linalg.norm(q0)
        q1 = q0 + rng.normal(0, 0.01 if i % 3 == 0 else 1.0, 4)  # some pairs near each other (the lerp branch)
        q1 /= np.linalg.norm(q1)
        cases.append((q0, -q1 if i % 2 else q1, float(rng.uniform(0, 1))))
    fast = [quaternion_slerp(*c) for c in cases]
    monkeypatch.setattr(kernels, "slerp_pair", None)
    for got, c in zip(fast, cases, strict=True):
        np.testing.assert_allclose(got, quaternion_slerp(*c), rtol=0, atol=1e-15)


def _processor_run(seed: int, masses: tuple[float, float, float]) -> list:
    from daq.body import UpperBodyModel
    from daq.processing import Compensation, OnlineProcessor

    rng = np.random.default_rng(seed)
    comp = Compensation(masses=np.array(masses), coms=rng.normal(0, 0.05, (3, 3)), offsets=rng.normal(0, 1, (3, 6)))
    proc = OnlineProcessor(UpperBodyModel.from_anthropometrics(1.75, 70.0), compensation=comp)
    out = []
    for i in range(200):
        q = np.sin(0.05 * i + np.arange(10)) * 0.5 + rng.normal(0, 0.01, 10)
        sample = proc.step(i * 10_000_000, q, rng.normal(0, 5, (3, 6)), quat_to_matrix(rng.normal(size=(3, 4))))
        out.append(np.concatenate([sample.q, sample.qdot, sample.tau, sample.wrenches.reshape(-1)]))
    return out


@compiled
def test_online_processor_compiled_equals_numpy(monkeypatch):
    """The whole on-line chain, tick by tick: the same interaction samples with and without the kernels."""
    kernels.load()
    fast = _processor_run(11, (0.4, 0.3, 0.2))
    for name in ("sos_step", "compensate", "quat_to_matrix_small"):
        monkeypatch.setattr(kernels, name, None)
    monkeypatch.setattr(kernels, "load", lambda: False)
    reference = _processor_run(11, (0.4, 0.3, 0.2))
    np.testing.assert_allclose(np.array(fast), np.array(reference), rtol=1e-12, atol=1e-12)


def test_without_numba_the_numpy_paths_run(tmp_path):
    """RHHI_NO_NUMBA=1 (as a lab PC without the 'fast' extra): nothing compiled, the chain runs."""
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np\n"
        "from daq import kernels\n"
        "from daq.body import UpperBodyModel\n"
        "from daq.processing import OnlineProcessor\n"
        "p = OnlineProcessor(UpperBodyModel.from_anthropometrics(1.7, 65.0))\n"
        "s = p.step(0, np.full(10, 0.1), np.ones((3, 6)), np.stack([np.eye(3)] * 3))\n"
        "assert not kernels.AVAILABLE and kernels.sos_step is None and np.isfinite(s.tau).all()\n"
        "print('ok')\n"
    )
    env = {**os.environ, "RHHI_NO_NUMBA": "1"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
