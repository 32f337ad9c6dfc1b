"""The synthetic cohort: determinism, task points, variation effects, impairments, policy and wrenches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hw_sim import scenario as sc
from hw_sim.errors import SimError

SEED = 7


def kinematics(
    pair: sc.PairSpec, persona: str, variation: int, repetition: int, impaired: bool = True, variability: float = 1.0
) -> sc.Kinematics:
    spec = sc.TASKS[persona]
    imp = pair.impairments[persona] if impaired else None
    return sc.patient_kinematics(
        spec, spec.variation(variation), imp, sc.trial_rng(pair, persona, variation, repetition), variability
    )


@pytest.fixture(scope="module")
def pair() -> sc.PairSpec:
    return sc.make_pair(SEED, 3)


def test_study_design_matches_the_paper():
    assert [s.task_points for s in sc.TASKS.values()] == [3, 5, 5]
    for spec in sc.TASKS.values():
        assert len(spec.variations) == 6
        assert len(spec.sub_tasks) == spec.task_points - 1
        assert [len(f.levels) for f in spec.factors] == [2, 3]
    assert sc.TASKS["P1"].variation(6).label == "far/internal"
    assert sc.task_spec("jug_pour") is sc.TASKS["P3"]
    with pytest.raises(SimError, match="task: expected one of"):
        sc.task_spec("P4")
    with pytest.raises(SimError, match="variation: expected 1..6"):
        sc.TASKS["P2"].variation(7)


def test_cohort_is_deterministic_and_seed_dependent():
    a = sc.make_cohort(4, seed=SEED)
    b = sc.make_cohort(4, seed=SEED)
    c = sc.make_cohort(4, seed=SEED + 1)
    assert [p.height_m for p in a] == [p.height_m for p in b]
    assert [p.height_m for p in a] != [p.height_m for p in c]
    assert len({p.height_m for p in a}) == 4  # pairs differ
    for p, q in zip(a, b, strict=True):
        for persona in sc.TASKS:
            assert np.array_equal(p.policies[persona].stiffness_nm_per_rad, q.policies[persona].stiffness_nm_per_rad)
    # Pair 2 does not depend on how many pairs the cohort has.
    assert sc.make_cohort(2, seed=SEED)[1].height_m == a[1].height_m
    heights = np.array([p.height_m for p in sc.make_cohort(40, seed=1)])
    assert 1.60 < heights.mean() < 1.78 and np.all((heights >= 1.5) & (heights <= 1.95))
    with pytest.raises(SimError, match="--pairs"):
        sc.make_cohort(0)


def test_trial_kinematics_are_bit_for_bit_reproducible(pair):
    k1 = kinematics(pair, "P2", 4, 2)
    k2 = kinematics(pair, "P2", 4, 2)
    assert np.array_equal(k1.q, k2.q) and np.array_equal(k1.task_points, k2.task_points)
    other = kinematics(pair, "P2", 4, 3)
    assert k1.q.shape != other.q.shape or not np.array_equal(k1.q, other.q)
    assert not np.array_equal(k1.task_postures, other.task_postures)


@pytest.mark.parametrize("persona", ["P1", "P2", "P3"])
def test_task_points_are_where_the_task_postures_are_reached(pair, persona):
    spec = sc.TASKS[persona]
    for v in spec.variations:
        k = kinematics(pair, persona, v.index, 1)
        tp = k.task_points
        assert tp.shape == (spec.task_points,)
        assert np.all(np.diff(tp) > 0) and tp[0] > 0 and tp[-1] < k.q.shape[0]
        np.testing.assert_allclose(k.q[tp], k.task_postures, atol=1e-12)
        speed = np.linalg.norm(k.qdot, axis=1)
        assert np.all(speed[tp] < 0.05 * speed.max())  # the patient is at rest at each task point
        for p in range(1, spec.task_points):
            # Within the sub-movement that ends at TPp, the patient is nowhere closer to posture p.
            window = slice(tp[p - 1], tp[p] + 1)
            dist = np.linalg.norm(k.q[window] - k.task_postures[p], axis=1)
            assert np.argmin(dist) == dist.shape[0] - 1
            assert dist[0] > 0.1  # and it is a real movement
        assert np.allclose(np.diff(k.t), sc.DT_S)


def test_variation_levels_move_the_task_postures():
    post = {v.label: sc.nominal_task_postures(sc.TASKS["P1"], v) for v in sc.TASKS["P1"].variations}
    assert post["far/none"][1, sc.SHOULDER_FLEXION] > post["close/none"][1, sc.SHOULDER_FLEXION] + 0.2
    assert post["far/none"][1, sc.ELBOW_FLEXION] < post["close/none"][1, sc.ELBOW_FLEXION] - 0.3
    rot = [post[f"close/{r}"][1, sc.SHOULDER_ROTATION] for r in ("external", "none", "internal")]
    assert rot[0] < rot[1] < rot[2]
    p2 = {v.label: sc.nominal_task_postures(sc.TASKS["P2"], v) for v in sc.TASKS["P2"].variations}
    flex = [p2[f"upright/{d}"][3, sc.SHOULDER_FLEXION] for d in ("close", "middle", "far")]
    assert flex[0] < flex[1] < flex[2]
    assert p2["sideways/close"][1, sc.FOREARM_PRONATION] > p2["upright/close"][1, sc.FOREARM_PRONATION] + 0.5
    p3 = {v.label: sc.nominal_task_postures(sc.TASKS["P3"], v) for v in sc.TASKS["P3"].variations}
    assert p3["half/far"][2, sc.SHOULDER_FLEXION] > p3["half/close"][2, sc.SHOULDER_FLEXION]
    assert p3["half/close"][2, sc.FOREARM_PRONATION] > p3["full/close"][2, sc.FOREARM_PRONATION]
    for posts in (p2, p3):
        for q in posts.values():
            np.testing.assert_array_equal(q[0], sc.HOME_POSTURE)
            np.testing.assert_array_equal(q[-1], sc.HOME_POSTURE)
    # P1's start/return mark is in line with the cup: it moves with both factors (TP0 = TP2)
    for q in post.values():
        np.testing.assert_array_equal(q[0], q[-1])
    assert post["far/none"][0, sc.SHOULDER_FLEXION] > post["close/none"][0, sc.SHOULDER_FLEXION]
    assert post["close/internal"][0, sc.SHOULDER_ROTATION] > post["close/external"][0, sc.SHOULDER_ROTATION]


def test_repetitions_vary_in_timing_and_amplitude(pair):
    reps = [kinematics(pair, "P3", 2, r) for r in range(1, 5)]
    lengths = {k.q.shape[0] for k in reps}
    assert len(lengths) > 1
    tp2 = np.array([k.task_postures[2] for k in reps])
    spread = tp2.std(axis=0)
    assert np.all(spread > 1e-4) and np.all(spread < 0.15)
    nominal = kinematics(pair, "P3", 2, 1, variability=0.0)
    again = kinematics(pair, "P3", 2, 2, variability=0.0)
    np.testing.assert_allclose(nominal.q, again.q)  # the variability is all there is between trials


def _range_and_speed(k: sc.Kinematics, joint: int) -> tuple[float, float]:
    return float(np.ptp(k.q[:, joint])), float(np.abs(k.qdot[:, joint]).max())


def test_p1_severe_weakness_is_slow_with_little_range_against_gravity():
    for index in range(1, 6):
        pair = sc.make_pair(SEED, index)
        imp = pair.impairments["P1"]
        for v in (1, 6):
            k = kinematics(pair, "P1", v, 1)
            healthy = kinematics(pair, "P1", v, 1, impaired=False)
            r_imp, s_imp = _range_and_speed(k, sc.SHOULDER_FLEXION)
            r_ok, s_ok = _range_and_speed(healthy, sc.SHOULDER_FLEXION)
            assert r_imp < 0.8 * r_ok
            assert s_imp < 0.5 * s_ok
            assert k.t[-1] > 1.4 * healthy.t[-1]
            excursion = (k.task_postures[1] - k.task_postures[0])[sc.SHOULDER_FLEXION]
            ok_excursion = (healthy.task_postures[1] - healthy.task_postures[0])[sc.SHOULDER_FLEXION]
            assert excursion == pytest.approx(imp.range_fraction * ok_excursion, rel=1e-9)


def test_p2_limited_forearm_control():
    pair = sc.make_pair(SEED, 1)
    for v in range(1, 7):
        k = kinematics(pair, "P2", v, 2)
        healthy = kinematics(pair, "P2", v, 2, impaired=False)
        pron = sc.FOREARM_PRONATION
        assert np.ptp(k.task_postures[:, pron]) < 0.7 * np.ptp(healthy.task_postures[:, pron])
        # The forearm lags the arm: it reaches half its turn later in every sub-movement.
        spec = sc.TASKS["P2"]
        imp = pair.impairments["P2"]
        calm = sc.patient_kinematics(spec, spec.variation(v), imp, np.random.default_rng(0), 0.0)
        no_lag = sc.patient_kinematics(
            spec, spec.variation(v), dataclasses.replace(imp, pronation_lag=0.0), np.random.default_rng(0), 0.0
        )
        assert imp.pronation_lag >= 0.2
        for a, b in zip(calm.task_points[:-1], calm.task_points[1:], strict=True):
            assert _half_time(calm.q[a : b + 1, pron]) > _half_time(no_lag.q[a : b + 1, pron]) + 5


def _half_time(x: np.ndarray) -> int:
    """First sample at which x has covered half of its change."""
    progress = (x - x[0]) / (x[-1] - x[0])
    return int(np.argmax(progress >= 0.5))


def test_p3_shoulder_hitching_and_trunk_compensation():
    pair = sc.make_pair(SEED, 2)
    a = sc.anatomical
    for v in (1, 6):
        k = kinematics(pair, "P3", v, 1)
        healthy = kinematics(pair, "P3", v, 1, impaired=False)
        lift = k.q[:, sc.SHOULDER_FLEXION]
        hitch = a(k.q)[:, sc.CLAVICLE_ELEVATION] - a(healthy.q)[0, sc.CLAVICLE_ELEVATION]
        assert np.corrcoef(lift, hitch)[0, 1] > 0.9
        assert a(k.task_postures)[2, sc.CLAVICLE_ELEVATION] > a(healthy.task_postures)[2, sc.CLAVICLE_ELEVATION] + 0.05
        assert a(k.task_postures)[2, sc.TRUNK_FLEXION] > a(healthy.task_postures)[2, sc.TRUNK_FLEXION] + 0.02
        # elevation is a negative angle of the body model (right-handed about ISB X)
        assert k.task_postures[2, sc.CLAVICLE_ELEVATION] < healthy.task_postures[2, sc.CLAVICLE_ELEVATION]
    half = kinematics(pair, "P3", 3, 1, variability=0.0)
    full = kinematics(pair, "P3", 6, 1, variability=0.0)  # same bowl distance, full jug
    assert a(full.task_postures)[2, sc.CLAVICLE_ELEVATION] > a(half.task_postures)[2, sc.CLAVICLE_ELEVATION]


def test_minimum_jerk_profile():
    s = np.linspace(0, 1, 101)
    y = sc.minimum_jerk(s)
    assert y[0] == 0.0 and y[-1] == 1.0 and np.all(np.diff(y) >= 0)
    dy = np.gradient(y, s)
    assert abs(dy[0]) < 1e-3 and abs(dy[-1]) < 1e-3 and dy.max() == pytest.approx(1.875, rel=1e-3)


# --------------------------------------------------------------------------- with the body model


@pytest.fixture(scope="module")
def body(pair):
    return sc.patient_body(pair)


@pytest.fixture(scope="module")
def p3_trials(pair, body):
    return sc.generate_task(pair, "P3", body)


def test_all_trials_stay_inside_the_body_models_joint_limits(body):
    for persona in sc.TASKS:
        for index in (1, 2):
            pair = sc.make_pair(SEED, index)
            for v in range(1, 7):
                k = kinematics(pair, persona, v, 1)
                assert np.all(k.q >= body.lower_limits) and np.all(k.q <= body.upper_limits), (persona, v)


def test_one_trial_regenerates_alone_bit_for_bit(pair, body, p3_trials):
    alone = sc.generate_trial(pair, "P3", 5, 3, body)
    in_task = p3_trials[(5 - 1) * 4 + (3 - 1)]
    assert (in_task.variation.index, in_task.repetition) == (5, 3)
    for name in ("t", "q", "qdot", "tau", "task_points", "task_postures"):
        assert np.array_equal(getattr(alone, name), getattr(in_task, name)), name
    assert alone.levels == {"jug_volume": "full", "bowl_distance": "middle"}
    with pytest.raises(SimError, match="repetition"):
        sc.generate_trial(pair, "P3", 1, 5, body)


def test_arm_gravity_leaves_the_trunk_weight_out(body):
    q = np.random.default_rng(1).uniform(body.lower_limits, body.upper_limits, (40, 10))
    arm = sc.arm_gravity_torques(body, q)
    total = body.gravity_torques(q)
    np.testing.assert_array_equal(arm[:, 3:], total[:, 3:])  # the trunk weighs on trunk joints only
    trunk = body.segments["trunk"]
    fd = np.zeros((q.shape[0], 3))
    for j in range(3):  # dV/dq of the trunk's potential energy, by central differences
        dq = np.zeros(10)
        dq[j] = 1e-6
        heights = []
        for qq in (q + dq, q - dq):
            rot, pos = body.segment_poses(qq)["trunk"]
            heights.append(pos[:, 2] + rot[:, 2, :] @ trunk.com)
        fd[:, j] = trunk.mass * 9.81 * (heights[0] - heights[1]) / 2e-6
    np.testing.assert_allclose(total[:, :3] - arm[:, :3], fd, atol=1e-6)


def test_policy_terms_are_physically_meaningful(pair, body, p3_trials):
    trial = p3_trials[0]
    spec = sc.TASKS["P3"]
    path = sc.nominal_path(spec, trial.variation)
    terms = sc.policy_terms(body, trial.policy, trial.q, trial.qdot, path, trial.nominal_postures)
    np.testing.assert_allclose(terms["support"], trial.policy.support_fraction * sc.arm_gravity_torques(body, trial.q))
    assert 0.05 <= trial.policy.support_fraction <= 0.4  # P3 (mild) needs little support
    # damping opposes the motion
    assert np.all(terms["damping"] * trial.qdot <= 0)
    # guidance pulls toward the nominal path: zero on it
    on_path = sc.policy_terms(body, trial.policy, path, np.zeros_like(path), path, trial.nominal_postures)
    np.testing.assert_allclose(on_path["guidance"], 0.0, atol=1e-12)
    # the corrective pushes act near the inner task postures, not far from them
    near = sc.policy_terms(
        body,
        trial.policy,
        trial.nominal_postures[1:2] + 0.1 * sc.ANATOMICAL_SIGN,
        np.zeros((1, 10)),
        path,
        trial.nominal_postures,
    )["push"]
    far = sc.policy_terms(
        body, trial.policy, sc.HOME_POSTURE[None] - 0.5, np.zeros((1, 10)), path, trial.nominal_postures
    )["push"]
    assert np.linalg.norm(near) > 10 * np.linalg.norm(far)
    # the jug: extra upward support at the forearm while it is held
    held = sc.policy_terms(body, trial.policy, trial.q, trial.qdot, path, trial.nominal_postures, object_mass_kg=1.25)
    assert np.abs(held["object"]).max() > 0.1


def test_ground_truth_is_what_the_cuffs_can_apply_and_differs_per_pair_and_trial(pair, body, p3_trials):
    from hw_sim.wrenches import reachable_torques

    for trial in p3_trials[:3]:
        jac = body.jacobians(trial.q)
        np.testing.assert_allclose(reachable_torques(jac, trial.tau), trial.tau, atol=1e-9)
        # only the unreachable direction was removed from the policy's torque
        removed = trial.extras["tau_policy"] - trial.tau
        assert np.abs(removed).max() < 0.5 * np.abs(trial.tau).max()
    assert np.abs(p3_trials[0].tau).max() > 0.5  # N·m: the therapist does something
    other = sc.make_pair(SEED, 4)
    assert other.policies["P3"].support_fraction != pair.policies["P3"].support_fraction
    a, b = p3_trials[0].policy, p3_trials[1].policy
    assert a.support_fraction != b.support_fraction  # jittered trial to trial
    ratio = a.stiffness_nm_per_rad / pair.policies["P3"].stiffness_nm_per_rad
    assert np.all((ratio > 0.5) & (ratio < 2.0))


def test_p1_gets_more_weight_support_than_p3():
    cohort = sc.make_cohort(10, seed=SEED)
    p1 = [p.policies["P1"].support_fraction for p in cohort]
    p3 = [p.policies["P3"].support_fraction for p in cohort]
    assert min(p1) > max(p3)


# --------------------------------------------------------------------------- wrenches


def test_wrenches_map_back_to_the_ground_truth_exactly_before_noise(body, p3_trials):
    from hw_sim import wrenches as wr

    q = np.concatenate([t.q for t in p3_trials[:6]])
    tau = np.concatenate([t.tau for t in p3_trials[:6]])
    r = wr.sensor_readings(body, q, tau, np.arange(q.shape[0]) * 0.01, None, None)
    np.testing.assert_allclose(body.joint_torques(q, r.interaction), tau, atol=1e-10, rtol=0)
    assert np.all(r.noise == 0) and np.all(r.bias == 0)
    # forces dominate: the torque part of each cuff wrench, over the lever length, is the smaller part
    force = np.linalg.norm(r.interaction[..., :3], axis=-1)
    torque = np.linalg.norm(r.interaction[..., 3:], axis=-1) / wr.WrenchModel().torque_length_m
    assert np.median(force) > np.median(torque)


def test_split_is_the_weighted_minimum_norm_solution(body, p3_trials):
    from hw_sim import wrenches as wr

    trial = p3_trials[2]
    q, tau = trial.q[::50], trial.tau[::50]
    jac = body.jacobians(q)
    w = wr.split_torques(jac, tau)
    length = 0.05
    weights = np.tile([1.0] * 3 + [1 / length**2] * 3, 3)
    rng = np.random.default_rng(0)
    for i in range(q.shape[0]):
        a = jac[i].reshape(18, 10).T  # J^T: (10, 18)
        null = np.linalg.svd(a)[2][np.linalg.matrix_rank(a) :]  # wrenches that make no torque
        base = w[i].reshape(18)
        cost = base @ (weights * base)
        for _ in range(5):
            other = base + null.T @ rng.normal(0, 1.0, null.shape[0])
            np.testing.assert_allclose(a @ other, a @ base, atol=1e-9)
            assert other @ (weights * other) > cost


def test_quantisation_saturation_and_overload_bits():
    from hw_sim import wrenches as wr

    w = np.array([[1.234, -0.011, 500.0, 0.0123, -25.0, 19.9]])
    raw, decoded, bits = wr.quantise(w)
    assert raw.dtype == np.int16
    assert raw.tolist() == [[62, -1, 24000, 12, -24000, 19900]]
    np.testing.assert_allclose(decoded, [[1.24, -0.02, 480.0, 0.012, -24.0, 19.9]])
    assert bits.tolist() == [0b001010]  # Fz (bit3) and Ty (bit1)
    assert wr.quantise(np.zeros((2, 3, 6)))[2].shape == (2, 3)


def test_noise_and_quantisation_stay_within_the_stated_bound(body, p3_trials):
    from hw_sim import wrenches as wr

    model = wr.WrenchModel()
    q = np.concatenate([t.q for t in p3_trials[:8]])
    tau = np.concatenate([t.tau for t in p3_trials[:8]])
    t_s = np.arange(q.shape[0]) * 0.01
    bias = wr.draw_bias(model, np.random.default_rng(3), 0.0)
    r = wr.sensor_readings(body, q, tau, t_s, bias, np.random.default_rng(4), model)
    # gravity: each cuff's weight, m g, whatever the orientation
    for s, cuff in enumerate(model.cuffs):
        np.testing.assert_allclose(np.linalg.norm(r.gravity[:, s, :3], axis=1), cuff.mass_kg * 9.81)
        np.testing.assert_allclose(r.gravity[:, s, 3:], np.cross(cuff.com_m, r.gravity[:, s, :3]), atol=1e-12)
    np.testing.assert_allclose(r.bias, bias.at(t_s))
    assert r.bias[-1, 0, 0] != r.bias[0, 0, 0]  # it drifts
    back = body.joint_torques(q, r.wrench - r.gravity - r.bias)
    err = back - tau
    sd = wr.torque_noise_sd(body, q, model)
    assert np.all(np.abs(err) <= 6.0 * sd)  # the stated bound: 6 SD of noise + quantisation
    z = err / sd
    assert 0.8 < z.std() < 1.2 and abs(z.mean()) < 0.05
    np.testing.assert_allclose(np.abs(r.noise).std(axis=(0, 1)) / model.noise_sd, np.sqrt(1 - 2 / np.pi), rtol=0.05)


def test_bias_captured_while_still_is_the_cuffs_offset(body):
    from hw_sim import wrenches as wr

    model = wr.WrenchModel(drift_force_n_per_s=0.0, drift_torque_nm_per_s=0.0)
    q = np.repeat(sc.HOME_POSTURE[None], 500, axis=0)
    bias = wr.draw_bias(model, np.random.default_rng(5), 0.0)
    r = wr.sensor_readings(body, q, np.zeros_like(q), np.arange(500) * 0.01, bias, np.random.default_rng(6), model)
    captured = (r.wrench - r.gravity).mean(axis=0)
    np.testing.assert_allclose(captured, bias.offset, atol=4 * model.noise_force_n / np.sqrt(500) + 0.02)
