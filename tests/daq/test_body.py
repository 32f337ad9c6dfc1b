"""Body model: torques against Pinocchio's rnea, virtual work, MVN round trips, cuff gravity, URDF, CLI."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from daq.body import (
    JOINT_GROUPS,
    JOINT_NAMES,
    MVN_GROUP_JOINTS,
    MVN_JOINTS,
    MVN_SEGMENT_IDS,
    MVN_TO_Q,
    SEGMENT_NAMES,
    SENSOR_FRAMES,
    SensorMount,
    UpperBodyModel,
    cuff_gravity_wrench,
    mvn_joint_angles_from_q,
    mvn_segments_from_q,
    q_from_mvn_joint_angles,
    q_from_mvn_segments,
)
from daq.body.urdf import model_to_urdf
from daq.errors import BodyModelError
from rhhi.cli import main as rhhi_main


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return pin.Quaternion(*quat).toRotationMatrix()  # (x, y, z, w) order is irrelevant for a random one


@pytest.fixture(scope="module")
def model() -> UpperBodyModel:
    return UpperBodyModel.from_anthropometrics(1.70, 65.0)


@pytest.fixture(scope="module")
def odd_model() -> UpperBodyModel:
    """Cuffs at arbitrary poses (rotated sensor frames), so a frame mix-up cannot cancel out."""
    rng = np.random.default_rng(7)
    mounts = {
        "clavicle": SensorMount("shoulder", rng.normal(scale=0.05, size=3), _random_rotation(rng)),
        "upper_arm": SensorMount("upper_arm", rng.normal(scale=0.05, size=3), _random_rotation(rng)),
        "forearm": SensorMount("hand", rng.normal(scale=0.05, size=3), _random_rotation(rng)),
    }
    return UpperBodyModel.from_anthropometrics(1.83, 80.0, mounts)


def _random_q(model: UpperBodyModel, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    size = None if n is None else (n, 10)
    return rng.uniform(model.lower_limits, model.upper_limits, size=size)


# --------------------------------------------------------------------------- structure
def test_model_structure(model: UpperBodyModel) -> None:
    assert model.model.nq == model.model.nv == 10
    assert model.joint_names == JOINT_NAMES
    assert tuple(model.model.names)[1:] == JOINT_NAMES
    assert model.sensor_frames == ("clavicle", "upper_arm", "forearm")
    for name in SENSOR_FRAMES:
        assert model.model.existFrame(name)
    axes = [model.model.joints[i].shortname()[-1] for i in range(1, 11)]
    assert "".join(axes) == "ZXYYXZXYZY"
    assert model.lower_limits.shape == model.upper_limits.shape == (10,)
    assert np.all(model.lower_limits < model.upper_limits)
    # a serial chain: each joint's parent is the previous one
    assert list(model.model.parents)[1:] == list(range(10))


def test_de_leva_scaling(model: UpperBodyModel) -> None:
    segs = model.segments
    assert segs["upper_arm"].mass == pytest.approx(0.0271 * 65.0)
    assert segs["forearm"].mass == pytest.approx(0.0162 * 65.0)
    assert segs["hand"].mass == pytest.approx(0.0061 * 65.0)
    assert segs["upper_arm"].length == pytest.approx(1.70 * 281.7 / 1741.0)
    assert segs["forearm"].length == pytest.approx(1.70 * 268.9 / 1741.0)
    # CM of the upper arm at 57.72 % of its length from the shoulder, along -Y
    assert segs["upper_arm"].com == pytest.approx([0.0, -0.5772 * segs["upper_arm"].length, 0.0])
    # lengths scale with stature, masses with body mass
    tall = UpperBodyModel.from_anthropometrics(1.90, 65.0)
    heavy = UpperBodyModel.from_anthropometrics(1.70, 90.0)
    assert tall.segments["forearm"].length / segs["forearm"].length == pytest.approx(1.90 / 1.70)
    assert heavy.segments["trunk"].mass / segs["trunk"].mass == pytest.approx(90.0 / 65.0)
    # Pinocchio carries the same total mass
    assert sum(inertia.mass for inertia in model.model.inertias) == pytest.approx(
        sum(seg.mass for seg in segs.values())
    )


def test_world_frame_conventions(model: UpperBodyModel) -> None:
    """World X forward, Y left, Z up; the right arm hangs at q = 0 and flexing the shoulder points it forward."""
    q = np.zeros(10)
    poses = model.segment_poses(q)
    shoulder = poses["upper_arm"][1]
    elbow = poses["forearm"][1]
    assert shoulder[1] < -0.1  # the right shoulder is to the right of the pelvis (world -Y)
    assert shoulder[2] > 0.2  # and above it
    assert (elbow - shoulder) / np.linalg.norm(elbow - shoulder) == pytest.approx([0, 0, -1], abs=1e-12)
    q[5] = np.pi / 2
    poses = model.segment_poses(q)
    arm = poses["forearm"][1] - poses["upper_arm"][1]
    assert arm / np.linalg.norm(arm) == pytest.approx([1, 0, 0], abs=1e-12)
    # ...and then the patient's own arm weight needs a positive shoulder_flexion torque, equal to
    # the weight of the arm times its horizontal lever
    segs = model.segments
    lever = (
        segs["upper_arm"].mass * -segs["upper_arm"].com[1]
        + segs["forearm"].mass * (segs["upper_arm"].length - segs["forearm"].com[1])
        + segs["hand"].mass * (segs["upper_arm"].length + segs["forearm"].length - segs["hand"].com[1])
    )
    assert model.gravity_torques(q)[5] == pytest.approx(9.81 * lever)


# --------------------------------------------------------------------------- torques
def _rnea_torques(model: UpperBodyModel, q: np.ndarray, wrenches: np.ndarray) -> np.ndarray:
    """−rnea(q, 0, 0, f_ext) without gravity: each cuff wrench moved into its parent joint's frame."""
    pmodel = model.model.copy()
    pmodel.gravity = pin.Motion.Zero()
    data = pmodel.createData()
    fext = pin.StdVec_Force()
    for _ in range(pmodel.njoints):
        fext.append(pin.Force.Zero())
    for name, w in zip(SENSOR_FRAMES, wrenches, strict=True):
        frame = pmodel.frames[pmodel.getFrameId(name)]
        fext[frame.parentJoint] = fext[frame.parentJoint] + frame.placement.act(pin.Force(w[:3], w[3:]))
    zeros = np.zeros(pmodel.nv)
    return -np.array(pin.rnea(pmodel, data, q, zeros, zeros, fext))


@pytest.mark.parametrize("which", ["model", "odd_model"])
def test_joint_torques_match_rnea_with_external_forces(which: str, request: pytest.FixtureRequest) -> None:
    body: UpperBodyModel = request.getfixturevalue(which)
    rng = np.random.default_rng(1)
    qs = _random_q(body, rng, 25)
    ws = rng.normal(scale=[20, 20, 20, 2, 2, 2], size=(25, 3, 6))
    expected = np.stack([_rnea_torques(body, q, w) for q, w in zip(qs, ws, strict=True)])
    single = np.stack([body.joint_torques(q, w) for q, w in zip(qs, ws, strict=True)])
    batch = body.joint_torques(qs, ws)
    assert np.abs(expected).max() > 1.0  # not trivially zero
    np.testing.assert_allclose(single, expected, atol=1e-10)
    np.testing.assert_allclose(batch, expected, atol=1e-10)


def test_each_sensor_moves_only_its_ancestors(model: UpperBodyModel) -> None:
    rng = np.random.default_rng(2)
    q = _random_q(model, rng)
    last_joint = {"clavicle": 4, "upper_arm": 7, "forearm": 9}
    for s, name in enumerate(SENSOR_FRAMES):
        w = np.zeros((3, 6))
        w[s] = rng.normal(size=6)
        tau = model.joint_torques(q, w)
        assert np.all(tau[last_joint[name] + 1 :] == 0.0)
        assert np.all(np.abs(tau[: last_joint[name] + 1]) > 0.0)


def test_jacobians_and_poses_match_pinocchio(odd_model: UpperBodyModel) -> None:
    body = odd_model
    rng = np.random.default_rng(3)
    qs = _random_q(body, rng, 10)
    J_batch = body.jacobians(qs)
    R_batch, p_batch = body.sensor_poses(qs)
    seg_batch = body.segment_poses(qs)
    assert J_batch.shape == (10, 3, 6, 10) and R_batch.shape == (10, 3, 3, 3) and p_batch.shape == (10, 3, 3)
    data = body.model.createData()
    for n, q in enumerate(qs):
        pin.computeJointJacobians(body.model, data, q)
        pin.updateFramePlacements(body.model, data)
        J = body.jacobians(q)
        R, p = body.sensor_poses(q)
        for s, name in enumerate(SENSOR_FRAMES):
            fid = body.model.getFrameId(name)
            expected = pin.getFrameJacobian(body.model, data, fid, pin.LOCAL)
            np.testing.assert_allclose(J[s], expected, atol=1e-12)
            np.testing.assert_allclose(J_batch[n, s], expected, atol=1e-12)
            np.testing.assert_allclose(R[s], data.oMf[fid].rotation, atol=1e-12)
            np.testing.assert_allclose(p_batch[n, s], data.oMf[fid].translation, atol=1e-12)
        for seg in SEGMENT_NAMES:
            fid = body.model.getFrameId(f"{seg}_link")
            np.testing.assert_allclose(seg_batch[seg][0][n], data.oMf[fid].rotation, atol=1e-12)
            np.testing.assert_allclose(seg_batch[seg][1][n], data.oMf[fid].translation, atol=1e-12)
        # τ = Σ Jᵀ w with the LOCAL Jacobian: a wrench in the sensor frame
        w = rng.normal(size=(3, 6))
        np.testing.assert_allclose(np.einsum("sij,si->j", J, w), body.joint_torques(q, w), atol=1e-12)


def test_virtual_work(odd_model: UpperBodyModel) -> None:
    """The power of each cuff wrench on its sensor frame's twist (finite differences of the poses) equals τ·q̇."""
    body = odd_model
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(10):
        q = _random_q(body, rng)
        qdot = rng.normal(size=10)
        w = rng.normal(scale=[20, 20, 20, 2, 2, 2], size=(3, 6))
        R0, _ = body.sensor_poses(q)
        Rp, pp = body.sensor_poses(q + h * qdot)
        Rm, pm = body.sensor_poses(q - h * qdot)
        power = 0.0
        for s in range(3):
            v_local = R0[s].T @ (pp[s] - pm[s]) / (2 * h)
            omega_hat = R0[s].T @ (Rp[s] - Rm[s]) / (2 * h)
            omega_local = np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])
            power += w[s, :3] @ v_local + w[s, 3:] @ omega_local
        assert body.joint_torques(q, w) @ qdot == pytest.approx(power, rel=1e-6, abs=1e-7)


def test_gravity_torques_match_pinocchio(odd_model: UpperBodyModel) -> None:
    body = odd_model
    rng = np.random.default_rng(5)
    qs = _random_q(body, rng, 20)
    data = body.model.createData()
    expected = np.stack([pin.computeGeneralizedGravity(body.model, data, q) for q in qs])
    np.testing.assert_allclose(body.gravity_torques(qs), expected, atol=1e-10)
    np.testing.assert_allclose(body.gravity_torques(qs[3]), expected[3], atol=1e-12)
    # hanging straight down, the forearm's weight makes no torque about the elbow or pronation axes
    assert body.gravity_torques(np.zeros(10))[8:] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_batch_of_one_and_empty_batch(model: UpperBodyModel) -> None:
    rng = np.random.default_rng(6)
    q = _random_q(model, rng, 1)
    w = rng.normal(size=(1, 3, 6))
    assert model.joint_torques(q, w).shape == (1, 10)
    assert model.joint_torques(np.zeros((0, 10)), np.zeros((0, 3, 6))).shape == (0, 10)
    # chunk boundaries of the batch path do not change the result
    qs = _random_q(model, rng, 9000)
    ws = rng.normal(size=(9000, 3, 6))
    full = model.joint_torques(qs, ws)
    np.testing.assert_allclose(full[8190:8200], model.joint_torques(qs[8190:8200], ws[8190:8200]), atol=1e-12)


@pytest.mark.parametrize(
    ("q", "w"),
    [
        (np.zeros(9), np.zeros((3, 6))),
        (np.zeros(10), np.zeros((3, 5))),
        (np.zeros(10), np.zeros((2, 6))),
        (np.zeros((4, 10)), np.zeros((3, 3, 6))),
        (np.zeros((4, 10)), np.zeros((3, 6))),
        (np.zeros((2, 2, 10)), np.zeros((2, 2, 3, 6))),
        (np.full(10, np.nan), np.zeros((3, 6))),
        (np.zeros(10), np.full((3, 6), np.inf)),
        ("not numbers", np.zeros((3, 6))),
    ],
)
def test_shape_errors_raise_body_model_error(model: UpperBodyModel, q: object, w: object) -> None:
    with pytest.raises(BodyModelError):
        model.joint_torques(q, w)


def test_bad_construction_raises_body_model_error() -> None:
    with pytest.raises(BodyModelError, match="height"):
        UpperBodyModel.from_anthropometrics(170.0, 65.0)  # centimetres
    with pytest.raises(BodyModelError, match="mass"):
        UpperBodyModel.from_anthropometrics(1.70, float("nan"))
    with pytest.raises(BodyModelError, match="rotation"):
        SensorMount("forearm", (0, 0, 0), np.diag([1.0, 1.0, -1.0]))  # a reflection
    with pytest.raises(BodyModelError, match="segment"):
        SensorMount("pelvis", (0, 0, 0))
    with pytest.raises(BodyModelError, match="translation"):
        SensorMount("forearm", (0, 0))
    with pytest.raises(BodyModelError, match="sensor mount"):
        UpperBodyModel.from_anthropometrics(1.70, 65.0, {"wrist": SensorMount("hand", (0, 0, 0))})
    with pytest.raises(BodyModelError, match="height"):
        UpperBodyModel.from_anthropometrics("tall", 65.0)  # type: ignore[arg-type]
    with pytest.raises(BodyModelError, match="mass"):
        UpperBodyModel.from_anthropometrics(1.70, [65.0, 70.0])  # type: ignore[arg-type]
    with pytest.raises(BodyModelError, match="cuff mass"):
        cuff_gravity_wrench(np.eye(3), [0.1, 0.2], (0, 0, 0))
    # mounts compare by value
    assert SensorMount("hand", [0.0, 0.1, 0.0]) == SensorMount("hand", np.array([0.0, 0.1, 0.0]), np.eye(3))
    assert SensorMount("hand", [0.0, 0.1, 0.0]) != SensorMount("forearm", [0.0, 0.1, 0.0])


def test_with_mounts_moves_the_sensor_frame(model: UpperBodyModel) -> None:
    moved = model.with_mounts({"forearm": SensorMount("forearm", (0.0, -0.2, 0.0))})
    _, p = moved.sensor_poses(np.zeros(10))
    elbow = moved.segment_poses(np.zeros(10))["forearm"][1]
    assert p[2] == pytest.approx(elbow + [0.0, 0.0, -0.2])
    assert moved.mounts["upper_arm"] == model.mounts["upper_arm"]


# --------------------------------------------------------------------------- cuff gravity
def test_cuff_gravity_at_known_orientations() -> None:
    m, c = 0.4, np.array([0.01, 0.02, 0.03])
    # sensor aligned with the world: the weight pulls along -z
    w = cuff_gravity_wrench(np.eye(3), m, c)
    assert w[:3] == pytest.approx([0.0, 0.0, -m * 9.81])
    assert w[3:] == pytest.approx(np.cross(c, [0.0, 0.0, -m * 9.81]))
    # sensor upside down (180° about x): gravity along the sensor's +z
    flipped = np.diag([1.0, -1.0, -1.0])
    assert cuff_gravity_wrench(flipped, m, c)[:3] == pytest.approx([0.0, 0.0, m * 9.81])
    # sensor x pointing down (-90° about world y takes x to -z... rotate +90° about y: x -> -z)
    x_down = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    assert x_down @ [1, 0, 0] == pytest.approx([0, 0, -1])
    w = cuff_gravity_wrench(x_down, m, c)
    assert w[:3] == pytest.approx([m * 9.81, 0.0, 0.0])
    assert w[3:] == pytest.approx([0.0, c[2] * m * 9.81, -c[1] * m * 9.81])
    # vectorised over N, and the force is the weight whatever the orientation
    rng = np.random.default_rng(8)
    Rs = np.stack([_random_rotation(rng) for _ in range(50)])
    ws = cuff_gravity_wrench(Rs, m, c)
    assert ws.shape == (50, 6)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Rs, ws[:, :3]), np.tile([0, 0, -m * 9.81], (50, 1)), atol=1e-12)
    np.testing.assert_allclose(ws[:, 3:], np.cross(c, ws[:, :3]), atol=1e-15)
    with pytest.raises(BodyModelError):
        cuff_gravity_wrench(np.eye(4), m, c)
    with pytest.raises(BodyModelError):
        cuff_gravity_wrench(np.eye(3), m, (0, 0))


# --------------------------------------------------------------------------- MVN mapping
def test_mvn_table_covers_every_joint_once() -> None:
    assert sorted(row.q_index for row in MVN_TO_Q) == list(range(10))
    for row in MVN_TO_Q:
        assert row.q_index in JOINT_GROUPS[row.group]
        assert row.component in ("x", "y", "z")
        assert row.sign in (1.0, -1.0)
        # the component named in the table is the axis of the model joint it feeds
        assert row.component.upper() == "ZXYYXZXYZY"[row.q_index]
    assert set(MVN_GROUP_JOINTS) == set(JOINT_GROUPS)
    assert MVN_JOINTS["jRightShoulder"] == (0x0802, 0x0901)
    assert MVN_SEGMENT_IDS["RightForeArm"] == 10


def test_round_trips_through_mvn(model: UpperBodyModel) -> None:
    rng = np.random.default_rng(9)
    qs = _random_q(model, rng, 2000)
    qs[:10] = model.lower_limits  # the corners too
    qs[10:20] = model.upper_limits
    np.testing.assert_allclose(q_from_mvn_joint_angles(mvn_joint_angles_from_q(qs)), qs, atol=1e-10)
    np.testing.assert_allclose(q_from_mvn_segments(mvn_segments_from_q(qs)), qs, atol=1e-10)
    # the MVN codec hands over float32 angles and quaternions
    angles32 = {k: v.astype(np.float32) for k, v in mvn_joint_angles_from_q(qs).items()}
    np.testing.assert_allclose(q_from_mvn_joint_angles(angles32), qs, atol=1e-5)
    segs32 = {k: v.astype(np.float32) for k, v in mvn_segments_from_q(qs).items()}
    np.testing.assert_allclose(q_from_mvn_segments(segs32), qs, atol=1e-5)
    for q in qs[:20]:  # the single-sample forms
        np.testing.assert_allclose(q_from_mvn_joint_angles(mvn_joint_angles_from_q(q)), q, atol=1e-10)
        np.testing.assert_allclose(q_from_mvn_segments(mvn_segments_from_q(q)), q, atol=1e-10)


def test_mvn_joint_angles_and_segments_agree(model: UpperBodyModel) -> None:
    """The four spine joints are equal quarters composing the trunk; each joint rotation equals
    the relative rotation of its MVN segments; the pelvis's heading changes nothing."""
    rng = np.random.default_rng(10)
    q = _random_q(model, rng)
    angles = mvn_joint_angles_from_q(q)
    spine = [angles[MVN_JOINTS[j]] for j in MVN_GROUP_JOINTS["trunk"]]
    for a in spine[1:]:
        np.testing.assert_array_equal(a, spine[0])
    heading = (np.cos(0.4), 0.1, -0.2, np.sin(0.4))
    segs = mvn_segments_from_q(q, pelvis=heading / np.linalg.norm(heading))

    def rot(seg_id: int) -> np.ndarray:
        w, x, y, z = segs[seg_id]
        return pin.Quaternion(w, x, y, z).toRotationMatrix()

    pairs = {
        "jL5S1": (1, 2),
        "jL4L3": (2, 3),
        "jL1T12": (3, 4),
        "jT9T8": (4, 5),
        "jRightT4Shoulder": (5, 8),
        "jRightShoulder": (8, 9),
        "jRightElbow": (9, 10),
    }
    to_isb = pin.utils.rotate("x", np.pi / 2)
    for joint, (parent, child) in pairs.items():
        ax, ay, az = np.radians(angles[MVN_JOINTS[joint]])
        expected = pin.utils.rotate("z", az) @ pin.utils.rotate("x", ax) @ pin.utils.rotate("y", ay)
        relative = to_isb.T @ rot(parent).T @ rot(child) @ to_isb
        np.testing.assert_allclose(relative, expected, atol=1e-12, err_msg=joint)
    np.testing.assert_allclose(q_from_mvn_segments(segs), q, atol=1e-10)
    # PoseSample.segments form: (position, quaternion)
    np.testing.assert_allclose(q_from_mvn_segments({k: (np.zeros(3), v) for k, v in segs.items()}), q, atol=1e-10)


def test_mvn_known_pose(model: UpperBodyModel) -> None:
    """Shoulder flexed 90° and elbow flexed 45°: MVN reads z = 90 and z = 45; the upper arm points forward."""
    q = np.zeros(10)
    q[5] = np.pi / 2
    q[8] = np.pi / 4
    angles = mvn_joint_angles_from_q(q)
    assert angles[MVN_JOINTS["jRightShoulder"]] == pytest.approx([0.0, 0.0, 90.0])
    assert angles[MVN_JOINTS["jRightElbow"]] == pytest.approx([0.0, 0.0, 45.0])
    assert angles[MVN_JOINTS["jL5S1"]] == pytest.approx([0.0, 0.0, 0.0])
    segs = mvn_segments_from_q(q)
    assert segs[MVN_SEGMENT_IDS["Pelvis"]] == pytest.approx([1, 0, 0, 0])
    # MVN's upper-arm frame in the N-pose has Z up along the arm; flexed 90° about the lateral
    # (MVN -Y) axis, Z turns to point backward... so the distal direction (-Z) points forward
    w, x, y, z = segs[MVN_SEGMENT_IDS["RightUpperArm"]]
    R = pin.Quaternion(w, x, y, z).toRotationMatrix()
    assert R @ [0, 0, -1] == pytest.approx([1, 0, 0], abs=1e-12)
    # and the model's own kinematics agree (world = MVN global frame)
    poses = model.segment_poses(q)
    np.testing.assert_allclose(poses["upper_arm"][0] @ pin.utils.rotate("x", -np.pi / 2), R, atol=1e-12)


def test_mvn_clavicle_and_elbow_projection() -> None:
    """Real MVN data has angles the 2-DOF joints do not: the elbow drops x, the clavicle projects onto Ry·Rx."""
    angles = mvn_joint_angles_from_q(np.zeros(10))
    angles[MVN_JOINTS["jRightElbow"]] = np.array([7.0, -30.0, 60.0])  # carrying angle 7°
    q = q_from_mvn_joint_angles(angles)
    assert q[8:] == pytest.approx(np.radians([60.0, -30.0]))
    angles[MVN_JOINTS["jRightT4Shoulder"]] = np.array([-10.0, 15.0, 0.0])  # x then y, no z
    q = q_from_mvn_joint_angles(angles)
    assert np.degrees(q[3:5]) == pytest.approx([15.0, -10.0], abs=2.0)


def test_mvn_input_errors() -> None:
    angles = mvn_joint_angles_from_q(np.zeros(10))
    missing = dict(angles)
    del missing[MVN_JOINTS["jRightElbow"]]
    with pytest.raises(BodyModelError, match="jRightElbow"):
        q_from_mvn_joint_angles(missing)
    with pytest.raises(BodyModelError, match="jL5S1"):
        q_from_mvn_joint_angles({**angles, MVN_JOINTS["jL5S1"]: np.zeros(2)})
    segs = mvn_segments_from_q(np.zeros(10))
    with pytest.raises(BodyModelError, match="RightUpperArm"):
        q_from_mvn_segments({k: v for k, v in segs.items() if k != 9})
    with pytest.raises(BodyModelError, match="unit quaternion"):
        q_from_mvn_segments({**segs, 5: np.zeros(4)})
    with pytest.raises(BodyModelError, match="same number of samples"):
        q_from_mvn_segments({**segs, 5: np.tile(segs[5], (3, 1))})
    with pytest.raises(BodyModelError, match="same number of samples"):
        q_from_mvn_joint_angles(
            {**angles, MVN_JOINTS["jL4L3"]: np.zeros((2, 3)), MVN_JOINTS["jL1T12"]: np.zeros((3, 3))}
        )
    with pytest.raises(BodyModelError, match="pelvis"):
        mvn_segments_from_q(np.zeros(10), pelvis=np.tile([1.0, 0, 0, 0], (2, 1)))
    # extra (ergonomic) joints are ignored
    extra = {**angles, (0x0101, 0x0909): np.array([1.0, 2.0, 3.0])}
    assert q_from_mvn_joint_angles(extra) == pytest.approx(np.zeros(10), abs=1e-12)


_values = hnp.arrays(
    np.float64,
    st.sampled_from([(3,), (4,), (2,), (1, 3), (1, 4), (2, 3), (2, 4), (3, 3), (3, 4), ()]),
    elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
)


_angles = st.one_of(hnp.arrays(np.float64, (3,), elements=st.floats(-720.0, 720.0)), _values)
_quats = st.one_of(hnp.arrays(np.float64, (4,), elements=st.floats(-2.0, 2.0)), _values)
_joint_keys = sorted(MVN_JOINTS.values())
_segment_keys = [1, 2, 3, 4, 5, 8, 9, 10, 11]


@given(
    st.fixed_dictionaries({k: _angles for k in _joint_keys}),
    st.sets(st.sampled_from(_joint_keys), max_size=2),
    st.dictionaries(st.tuples(st.integers(0, 0xFFFF), st.integers(0, 0xFFFF)), _values, max_size=3),
)
def test_mvn_joint_angles_from_arbitrary_input_are_rejected_or_finite(joints: dict, drop: set, extra: dict) -> None:
    joints = {**extra, **{k: v for k, v in joints.items() if k not in drop}}
    try:
        q = q_from_mvn_joint_angles(joints)
    except BodyModelError:
        return
    assert not drop and q.shape[-1] == 10 and np.all(np.isfinite(q))


@given(
    st.fixed_dictionaries({k: _quats for k in _segment_keys}),
    st.sets(st.sampled_from(_segment_keys), max_size=2),
)
def test_mvn_segments_from_arbitrary_input_are_rejected_or_finite(segments: dict, drop: set) -> None:
    segments = {k: v for k, v in segments.items() if k not in drop}
    try:
        q = q_from_mvn_segments(segments)
    except BodyModelError:
        return
    assert q.shape[-1] == 10 and np.all(np.isfinite(q))


# --------------------------------------------------------------------------- URDF
def test_urdf_parses_to_the_same_model(odd_model: UpperBodyModel) -> None:
    body = odd_model
    urdf_model = pin.buildModelFromXML(model_to_urdf(body))
    assert urdf_model.nq == urdf_model.nv == 10
    assert tuple(urdf_model.names)[1:] == JOINT_NAMES
    np.testing.assert_allclose(urdf_model.lowerPositionLimit, body.lower_limits)
    np.testing.assert_allclose(urdf_model.upperPositionLimit, body.upper_limits)
    names = [f.name for f in body.model.frames if f.name != "universe"]
    assert all(urdf_model.existFrame(n) for n in names)
    rng = np.random.default_rng(11)
    data, urdf_data = body.model.createData(), urdf_model.createData()
    for q in _random_q(body, rng, 5):
        pin.framesForwardKinematics(body.model, data, q)
        pin.framesForwardKinematics(urdf_model, urdf_data, q)
        for name in names:
            a = data.oMf[body.model.getFrameId(name)]
            b = urdf_data.oMf[urdf_model.getFrameId(name)]
            np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(b.translation, a.translation, atol=1e-12, err_msg=name)
        # same masses and inertias: same generalised gravity
        np.testing.assert_allclose(
            pin.computeGeneralizedGravity(urdf_model, urdf_data, q), body.gravity_torques(q), atol=1e-10
        )


def test_urdf_display_cylinders_span_their_segments(model: UpperBodyModel) -> None:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(model_to_urdf(model))
    data = model.model.createData()
    pin.framesForwardKinematics(model.model, data, np.zeros(10))
    ends = {
        "trunk_link": "shoulder_link",
        "upper_arm_link": "forearm_link",
        "forearm_link": "hand_link",
    }
    for link in root.iter("link"):
        cylinder = link.find("visual/geometry/cylinder")
        if link.get("name") not in ends:
            continue
        assert cylinder is not None
        origin = link.find("visual/origin")
        xyz = np.array([float(v) for v in origin.get("xyz").split()])
        R = pin.rpy.rpyToMatrix(*[float(v) for v in origin.get("rpy").split()])
        half = R @ [0.0, 0.0, float(cylinder.get("length")) / 2]
        ends_local = sorted([tuple(np.round(xyz - half, 9)), tuple(np.round(xyz + half, 9))])
        frame = data.oMf[model.model.getFrameId(link.get("name"))]
        tip = frame.actInv(data.oMf[model.model.getFrameId(ends[link.get("name")])]).translation
        expected = sorted([(0.0, 0.0, 0.0), tuple(np.round(tip, 9))])
        np.testing.assert_allclose(ends_local, expected, atol=1e-9)


def test_default_mounts_sit_where_documented(model: UpperBodyModel) -> None:
    q = np.zeros(10)
    R, p = model.sensor_poses(q)
    poses = model.segment_poses(q)
    shoulder_centre = poses["upper_arm"][1]
    elbow, wrist = poses["forearm"][1], poses["hand"][1]
    # on top of the shoulder, z up
    assert p[0][2] > shoulder_centre[2] and R[0][:, 2] == pytest.approx([0, 0, 1])
    # mid upper arm and mid forearm, on the lateral side (world -Y for the right arm), z outward
    for s, (top, bottom) in ((1, (shoulder_centre, elbow)), (2, (elbow, wrist))):
        assert p[s][2] == pytest.approx((top[2] + bottom[2]) / 2)
        assert p[s][1] < top[1] and R[s][:, 2] == pytest.approx([0, -1, 0])


# --------------------------------------------------------------------------- CLI
def test_cli_prints_the_model(capsys: pytest.CaptureFixture[str]) -> None:
    assert rhhi_main(["model", "--height", "1.70", "--mass", "65"]) == 0
    out = capsys.readouterr().out
    for name in JOINT_NAMES + SENSOR_FRAMES + SEGMENT_NAMES:
        assert name in out
    assert "1.700 m" in out and "65.0 kg" in out


def _tau_column(out: str) -> np.ndarray:
    """The tau_Nm column of the joint torque table `rhhi model` prints."""
    table = out.split("joint torques", 1)[1].splitlines()[2:12]
    assert [row.split()[1] for row in table] == list(JOINT_NAMES)
    return np.array([float(row.split()[-1]) for row in table])


def test_cli_prints_joint_torques(model: UpperBodyModel, capsys: pytest.CaptureFixture[str]) -> None:
    q = [0.1, -0.1, 0.2, 0.05, -0.1, 1.2, -0.4, 0.3, 0.9, -0.5]
    wrench = np.arange(18, dtype=float).reshape(3, 6) - 8.0
    arg_q = ",".join(map(str, q))
    assert rhhi_main(["model", f"--q={arg_q}", "--wrench=" + ",".join(map(str, wrench.ravel()))]) == 0
    tau = _tau_column(capsys.readouterr().out)
    np.testing.assert_allclose(tau, model.joint_torques(np.array(q), wrench), atol=1e-4)
    # SENSOR= form, degrees
    q_deg = ",".join(f"{v:.10f}" for v in np.degrees(q))
    assert rhhi_main(["model", "--deg", f"--q={q_deg}", "--wrench", "forearm=0,0,-20,0,0,0"]) == 0
    w = np.zeros((3, 6))
    w[2, 2] = -20.0
    tau = _tau_column(capsys.readouterr().out)
    np.testing.assert_allclose(tau, model.joint_torques(np.array(q), w), atol=1e-4)


def test_cli_writes_urdf(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "body.urdf"
    assert rhhi_main(["model", "--height", "1.6", "--mass", "55", "--urdf", str(path)]) == 0
    assert pin.buildModelFromXML(path.read_text()).nq == 10
    assert rhhi_main(["model", "--urdf", str(tmp_path / "missing" / "x.urdf")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.urdf" in err[0]


@pytest.mark.parametrize(
    "argv",
    [
        ["--height", "tall"],
        ["--height", "170"],
        ["--mass", "nan"],
        ["--q", "1,2,3"],
        ["--q", "0,0,0,0,0,0,0,0,0,x"],
        ["--q", "0,0,0,0,0,0,0,0,0,0", "--wrench", "1,2,3"],
        ["--q", "0,0,0,0,0,0,0,0,0,0", "--wrench", "wrist=0,0,0,0,0,0"],
        ["--q", "0,0,0,0,0,0,0,0,0,0", "--wrench", "forearm=0,0,0", "--wrench", "clavicle=0,0,0,0,0,0"],
        ["--q", "0,0,0,0,0,0,0,0,0,0", "--wrench", "forearm=0,0,0,0,0,0", "--wrench", "forearm=0,0,0,0,0,0"],
        ["--wrench", "forearm=0,0,0,0,0,0"],
    ],
)
def test_cli_bad_values_end_with_one_line_and_status_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert rhhi_main(["model", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rhhi: error:")


@given(st.text(max_size=60))
def test_cli_number_lists_from_arbitrary_text(text: str) -> None:
    from daq.commands.model import parse_numbers, parse_wrenches

    for parse in (lambda t: parse_numbers(t, 10, "--q"), lambda t: parse_wrenches([t])):
        try:
            values = parse(text)
        except BodyModelError as exc:
            assert "\n" not in str(exc)
            continue
        assert all(np.isfinite(np.ravel(values)))


def test_the_three_cuffs_span_all_ten_joint_torques():
    # regression: with the clavicle pivot on the trunk axis the stacked Jacobian had rank 9
    # (trunk_rotation and clavicle_protraction torques always equal)
    body = UpperBodyModel.from_anthropometrics(height=1.70, mass=65.0)
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = rng.uniform(body.lower_limits, body.upper_limits)
        stacked = body.jacobians(q).reshape(18, 10)
        assert np.linalg.matrix_rank(stacked, tol=1e-6) == 10


def test_the_batch_chain_is_kept_for_an_equal_q_and_only_then():
    """BatchKinematics keeps its last forward kinematics (the simulator asks for gravity, poses and Jacobians of
    one trajectory in turn): an equal q gets it again, read-only; another q gets its own; results unchanged."""
    from daq.body.kinematics import BatchKinematics

    model = UpperBodyModel.from_anthropometrics(1.7, 65.0)
    kin = model._batch
    assert isinstance(kin, BatchKinematics)
    rng = np.random.default_rng(5)
    q = rng.uniform(-0.5, 0.5, (40, 10))
    first = kin.chain(q)
    assert kin.chain(q.copy()) is first
    assert not first[0].flags.writeable
    other = q.copy()
    other[7, 3] += 1e-12
    assert kin.chain(other) is not first
    fresh = BatchKinematics(model.geometry, model.mounts)._chain(q)
    np.testing.assert_array_equal(kin.chain(q)[1], fresh[1])
    poses = model.segment_poses(q)
    poses["forearm"][0][0, 0, 0] = 7.0  # the caller's own copy: the kept chain is not touched
    np.testing.assert_array_equal(model.segment_poses(q)["forearm"][0][1:], poses["forearm"][0][1:])
    assert model.segment_poses(q)["forearm"][0][0, 0, 0] != 7.0
