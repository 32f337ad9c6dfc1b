"""The therapist's ground-truth torque policy g(q, q̇, variation), projected onto what the cuffs can apply."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from hw_sim.design import N_JOINTS, TRUNK_FLEXION, TRUNK_LATERAL, TRUNK_ROTATION
from hw_sim.personas import PolicyParams


class BodyLike(Protocol):
    """What the policy needs of daq.body.UpperBodyModel."""

    def gravity_torques(self, q: np.ndarray) -> np.ndarray: ...

    def jacobians(self, q: np.ndarray) -> np.ndarray: ...

    def sensor_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def segment_poses(self, q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]: ...


GRAVITY = np.array([0.0, 0.0, -9.81])
FOREARM_SENSOR = 2


def arm_gravity_torques(body: Any, q: np.ndarray) -> np.ndarray:
    """The generalised gravity of the arm alone (the trunk's own weight left out): q (N, 10) -> (N, 10) N·m.

    body.gravity_torques includes the trunk segment, whose weight the therapist does
    not carry. Its share is on the trunk joints only (Z, X, Y at the pelvis origin):
    tau_j = a_j . (c x (-m g)), with a_j the joint axes in the world, c the trunk's
    centre of mass.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    total = np.asarray(body.gravity_torques(q)).reshape(q.shape)
    poses = body.segment_poses(q)
    r_pelvis = poses["pelvis"][0]  # (N, 3, 3) world<-pelvis
    r_trunk, p_trunk = poses["trunk"]
    trunk = body.segments["trunk"]
    com = p_trunk + r_trunk @ trunk.com
    moment = np.cross(com, -trunk.mass * GRAVITY)
    c0, s0 = np.cos(q[:, TRUNK_FLEXION, None]), np.sin(q[:, TRUNK_FLEXION, None])
    axes = (
        r_pelvis[:, :, 2],  # Z in the pelvis
        r_pelvis[:, :, 0] * c0 + r_pelvis[:, :, 1] * s0,  # X after Rz(q0)
        r_trunk[:, :, 1],  # Y of the trunk
    )
    out = total.copy()
    for j, axis in zip((TRUNK_FLEXION, TRUNK_LATERAL, TRUNK_ROTATION), axes, strict=True):
        out[:, j] -= np.einsum("nd,nd->n", axis, moment)
    return out


def nearest_on_path(q: np.ndarray, path: np.ndarray) -> np.ndarray:
    """For each q (N, 10), the nearest point of path (M, 10). Returns (N, 10)."""
    d2 = (q**2).sum(1)[:, None] - 2.0 * q @ path.T + (path**2).sum(1)[None, :]
    return path[np.argmin(d2, axis=1)]


def policy_terms(
    body: BodyLike,
    params: PolicyParams,
    q: np.ndarray,
    qdot: np.ndarray,
    path: np.ndarray,
    postures: np.ndarray,
    object_mass_kg: float = 0.0,
    holding: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The therapist's torque, term by term: each (N, 10) N·m; their sum is g(q, qdot, variation).

    q, qdot: (N, 10); path: (M, 10) the nominal task path; postures: (P, 10) nominal
    task postures (pushes act near the inner ones, not at home); holding: (N,) bool,
    where the object is in the hand.
    """
    q = np.atleast_2d(q)
    qdot = np.atleast_2d(qdot)
    support = params.support_fraction * arm_gravity_torques(body, q)
    guidance = params.stiffness_nm_per_rad * (nearest_on_path(q, path) - q)
    damping = -params.damping_nms_per_rad * qdot
    push = np.zeros_like(q)
    for p in postures[1:-1]:
        diff = p - q
        gate = np.exp(-(diff**2).sum(1) / (2.0 * params.push_width_rad**2))
        push += gate[:, None] * params.push_gain_nm_per_rad * diff
    terms = {"support": support, "guidance": guidance, "damping": damping, "push": push}
    if object_mass_kg > 0.0 and params.object_support_fraction > 0.0:
        # Carry part of the object's weight upward at the forearm cuff: tau = J^T [R^T F_up; 0].
        jac = np.asarray(body.jacobians(q)).reshape(q.shape[0], 3, 6, N_JOINTS)[:, FOREARM_SENSOR]
        rot = np.asarray(body.sensor_poses(q)[0]).reshape(q.shape[0], 3, 3, 3)[:, FOREARM_SENSOR]
        f_world = -params.object_support_fraction * object_mass_kg * GRAVITY
        f_local = np.einsum("nji,j->ni", rot, f_world)
        obj = np.einsum("nri,nr->ni", jac[:, :3, :], f_local)
        if holding is not None:
            obj = obj * holding[:, None]
        terms["object"] = obj
    return terms


def therapist_torques(
    body: BodyLike,
    params: PolicyParams,
    q: np.ndarray,
    qdot: np.ndarray,
    path: np.ndarray,
    postures: np.ndarray,
    object_mass_kg: float = 0.0,
    holding: np.ndarray | None = None,
) -> np.ndarray:
    """g(q, qdot, variation): the sum of `policy_terms`. Returns (N, 10) N·m."""
    terms = policy_terms(body, params, q, qdot, path, postures, object_mass_kg, holding)
    return sum(terms.values())  # type: ignore[return-value]
