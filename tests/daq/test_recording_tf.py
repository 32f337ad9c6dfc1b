"""daq.recording.native.body_transforms: /tf composes to the body model's own world poses."""

from __future__ import annotations

import numpy as np
import pytest

from daq.body import UpperBodyModel
from daq.body.cuffs import SensorMount
from daq.recording.native import body_transforms
from daq.rotations import axis_rotation, quat_to_matrix


def _world_poses(transforms) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {"world": (np.eye(3), np.zeros(3))}
    for tf in transforms:  # parents come before their children
        R_parent, p_parent = world[tf.parent]
        world[tf.child] = (R_parent @ quat_to_matrix(tf.rotation), p_parent + R_parent @ tf.translation)
    return world


@pytest.mark.parametrize("tilted", [False, True])
def test_body_transforms_compose_to_the_sensor_and_segment_poses(tilted):
    body = UpperBodyModel.from_anthropometrics(1.72, 68.0)
    if tilted:  # a calibrated mount: rotated and moved on its segment
        mount = SensorMount("forearm", np.array([0.01, -0.1, 0.03]), axis_rotation("Z", 0.7) @ axis_rotation("X", -0.3))
        body = body.with_mounts({"forearm": mount})
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(-1.5, 1.5, 10)
        world = _world_poses(body_transforms(body, q))
        R_s, p_s = body.sensor_poses(q)
        for k, name in enumerate(body.sensor_frames):
            np.testing.assert_allclose(world[name][0], R_s[k], atol=1e-12)
            np.testing.assert_allclose(world[name][1], p_s[k], atol=1e-12)
        for segment, (R, p) in body.segment_poses(q).items():
            np.testing.assert_allclose(world[f"{segment}_link"][0], R, atol=1e-12)
            np.testing.assert_allclose(world[f"{segment}_link"][1], p, atol=1e-12)


def test_cuff_arrows_point_along_the_force():
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from daq.recording.native import ARROW_M_PER_N, encode_cuff_arrows

    rng = np.random.default_rng(5)
    for i in range(200):
        w = rng.normal(0, 20, (3, 6))
        if i % 10 == 0:
            w[1, :3] = (-abs(w[1, 0]), 0.0, 0.0)  # straight back along -x: half a turn
        if i % 10 == 1:
            w[2, :3] = np.nan  # not finite: no arrow
        scene = SceneUpdate.FromString(encode_cuff_arrows(1_000, w))
        for entity, wrench in zip(scene.entities, w, strict=True):
            force = wrench[:3]
            arrow = entity.arrows[0]
            if not np.isfinite(force).all():
                assert entity.metadata[0].value == "0.00" and arrow.shaft_length == 0.0
                continue
            o = arrow.pose.orientation
            direction = quat_to_matrix([o.w, o.x, o.y, o.z]) @ [1.0, 0.0, 0.0]
            np.testing.assert_allclose(direction, force / np.linalg.norm(force), atol=1e-6)  # float32 fields
            assert entity.metadata[0].value == f"{np.linalg.norm(force):.2f}"
            length = np.linalg.norm(force) * ARROW_M_PER_N
            assert arrow.shaft_length == pytest.approx(max(length - 0.02, 0.0), rel=1e-6, abs=1e-7)
