"""The patient's 10-DOF upper-body model (pelvis to right wrist): cuff wrenches → joint torques, MVN ↔ q.

Frames and conventions
----------------------
* Segment frames follow ISB-aligned axes: X anterior, Y superior, Z to the right (lateral for the
  right arm). At q = 0 every segment frame is parallel to the pelvis frame and the arm hangs along
  -Y with the palm facing the thigh (MVN's N-pose).
* The model's world frame is MVN's global frame: X forward, Y left, Z up, gravity (0, 0, -9.81).
  The pelvis is the fixed base at the world origin, upright: world←pelvis = Rx(+90°). The model does
  not follow the pelvis's own motion (the trunk joints carry everything the pelvis-relative
  kinematics has).
* Each joint angle is a right-handed rotation about its ISB axis (the names say which anatomical
  motion the axis carries, not the sign): for the right side +Z flexes the shoulder and elbow (and
  extends the trunk), +X adducts the shoulder, bends the trunk to the right and depresses the
  clavicle, +Y protracts the clavicle.
* 3-DOF joints compose R = Rz(q_a)·Rx(q_b)·Ry(q_c), so MVN's ZXY Euler angles map one to one.
  The elbow composes Rz(elbow_flexion)·Ry(forearm_pronation) (ZXY without X). The clavicle composes
  Ry(clavicle_protraction)·Rx(clavicle_elevation): DESIGN.md orders protraction first, which is not
  a sub-sequence of ZXY, so MVN's jRightT4Shoulder angles go through the rotation matrix both ways
  (exact for model-generated data; real MVN data with a clavicle axial rotation is projected).
* MVN joint angles arrive as the triple (x, y, z) in degrees and mean Rz(z)·Rx(x)·Ry(y), distal
  relative to proximal. MVN segment quaternions are world←segment in MVN's segment axes (X forward,
  Y left, Z up in the N-pose), so world←ISB segment = world←MVN segment · Rx(+90°) for every
  segment. The mapping's signs and offsets live in one table, `MVN_TO_Q`.
* Segments (`SEGMENT_NAMES`): pelvis (fixed), trunk (omphalion, standing in for L5/S1, to the
  suprasternale/T8 level), shoulder (MVN's RightShoulder: midline to the shoulder joint centre),
  upper_arm, forearm, and the hand rigid on the forearm. Pinocchio frames: "<segment>_link" per
  segment and one operational frame per sensor, "clavicle" (on the shoulder segment), "upper_arm",
  "forearm", placed by `SensorMount`s (`default_mounts`).
* Wrenches w = [Fx, Fy, Fz, Tx, Ty, Tz] (N, N·m) act on the patient, expressed in the sensor frame at
  its origin; τ = Σᵢ Jᵢᵀ wᵢ with Jᵢ the LOCAL frame Jacobian (rows linear, then angular).

Anthropometrics: de Leva (1996), "Adjustments to Zatsiorsky-Seluyanov's segment inertia
parameters", J. Biomech. 29(9):1223-1230, Table 4, male values, scaled by stature and body mass
(`DE_LEVA_MALE`). The shoulder breadth (not in de Leva) follows Drillis & Contini (1966).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.errors import BodyModelError
from daq.rotations import matrix_to_quat as _matrix_to_quat
from daq.rotations import quat_to_matrix as _quat_to_matrix
from daq.samples import N_JOINTS, SENSOR_NAMES

JOINT_NAMES: tuple[str, ...] = (
    "trunk_flexion",
    "trunk_lateral",
    "trunk_rotation",
    "clavicle_protraction",
    "clavicle_elevation",
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_rotation",
    "elbow_flexion",
    "forearm_pronation",
)
# ISB axis of each joint, in q order.
JOINT_AXES: tuple[str, ...] = ("Z", "X", "Y", "Y", "X", "Z", "X", "Y", "Z", "Y")
SENSOR_FRAMES: tuple[str, ...] = SENSOR_NAMES
SEGMENT_NAMES: tuple[str, ...] = ("pelvis", "trunk", "shoulder", "upper_arm", "forearm", "hand")

# Joint limits (degrees, right-handed about the ISB axis). The X joints stay inside ±90°, where
# the ZXY decomposition is unique, so q → MVN → q is exact over the whole range.
_LIMITS_DEG: tuple[tuple[float, float], ...] = (
    (-60.0, 30.0),  # trunk_flexion: negative flexes forward
    (-30.0, 30.0),  # trunk_lateral
    (-40.0, 40.0),  # trunk_rotation
    (-25.0, 25.0),  # clavicle_protraction: positive protracts
    (-35.0, 10.0),  # clavicle_elevation: negative elevates
    (-50.0, 170.0),  # shoulder_flexion: positive flexes
    (-85.0, 30.0),  # shoulder_abduction: negative abducts
    (-80.0, 80.0),  # shoulder_rotation
    (-5.0, 150.0),  # elbow_flexion: positive flexes
    (-85.0, 85.0),  # forearm_pronation
)

# The joint groups that MVN measures as one joint, with the q indices they hold.
JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "trunk": (0, 1, 2),
    "clavicle": (3, 4),
    "shoulder": (5, 6, 7),
    "elbow": (8, 9),
}
# segment -> index (into q) of the joint whose frame carries it; -1: the fixed pelvis.
_SEGMENT_JOINT: dict[str, int] = {
    "pelvis": -1,
    "trunk": 2,
    "shoulder": 4,
    "upper_arm": 7,
    "forearm": 9,
    "hand": 9,
}
# radii of the URDF's display cylinders, fractions of stature (display only, no physics)
_VISUAL_RADIUS_FRACTION = {"pelvis": 0.06, "trunk": 0.07, "shoulder": 0.012, "upper_arm": 0.022, "forearm": 0.018,
                           "hand": 0.015}  # fmt: skip
_CARRYING_JOINTS = frozenset(j for j in _SEGMENT_JOINT.values() if j >= 0)

# ---------------------------------------------------------------------------------------------
# de Leva (1996) Table 4, males (mean stature 1.741 m, body mass 73.0 kg).
# segment: (proximal-distal landmarks, length mm, mass % of body mass, CM % of the length from
# the first landmark, radii of gyration % of the length about the sagittal (X, anteroposterior),
# transverse (Z, mediolateral) and longitudinal (Y) axes).
DE_LEVA_STATURE_MM = 1741.0
DE_LEVA_MALE: dict[str, tuple[str, float, float, float, float, float, float]] = {
    "upper_trunk": ("SUPR-XYPH", 170.7, 15.96, 29.99, 71.6, 45.4, 65.9),
    "middle_trunk": ("XYPH-OMPH", 215.5, 16.33, 45.02, 48.2, 38.3, 46.8),
    "upper_arm": ("SJC-EJC", 281.7, 2.71, 57.72, 28.5, 26.9, 15.8),
    "forearm": ("EJC-WJC", 268.9, 1.62, 45.74, 27.6, 26.5, 12.1),
    "hand": ("WJC-MET3", 86.2, 0.61, 79.00, 62.8, 51.3, 40.1),
}
# Shoulder joint centre relative to the suprasternale (fractions of stature, trunk frame):
# half of Drillis & Contini's shoulder breadth (0.259 H / 2) less ~0.02 H from the acromion to
# the joint centre, a little below and behind the notch.
_SHOULDER_OFFSET_FRACTION = (-0.02, -0.02, 0.11)
# The clavicle pivots at the right sternoclavicular joint, lateral of the midline. It must not sit
# on the trunk's axis: there the clavicle protraction axis (Y) would be the trunk rotation axis (Y)
# on one line, every wrench distal to it would give trunk_rotation == clavicle_protraction torque,
# and the three cuffs could not span the 10 joint torques (the stacked Jacobian had rank 9).
_STERNOCLAVICULAR_FRACTION = (0.0, 0.0, 0.015)

# ---------------------------------------------------------------------------------------------
# MVN side (protocols/xsens.md)
MVN_SEGMENT_IDS: dict[str, int] = {
    "Pelvis": 1,
    "L5": 2,
    "L3": 3,
    "T12": 4,
    "T8": 5,
    "RightShoulder": 8,
    "RightUpperArm": 9,
    "RightForeArm": 10,
    "RightHand": 11,
}
# joint name -> (parent point ID, child point ID); point ID = 256 × segment ID + local point.
MVN_JOINTS: dict[str, tuple[int, int]] = {
    "jL5S1": (0x0102, 0x0201),
    "jL4L3": (0x0202, 0x0301),
    "jL1T12": (0x0302, 0x0401),
    "jT9T8": (0x0402, 0x0501),
    "jRightT4Shoulder": (0x0503, 0x0801),
    "jRightShoulder": (0x0802, 0x0901),
    "jRightElbow": (0x0902, 0x0A01),
}
# Which MVN joints make up each group (the trunk is the composition of the four spine joints)
# and which MVN segments bound it (parent, child).
MVN_GROUP_JOINTS: dict[str, tuple[str, ...]] = {
    "trunk": ("jL5S1", "jL4L3", "jL1T12", "jT9T8"),
    "clavicle": ("jRightT4Shoulder",),
    "shoulder": ("jRightShoulder",),
    "elbow": ("jRightElbow",),
}
MVN_GROUP_SEGMENTS: dict[str, tuple[int, int]] = {
    "trunk": (1, 5),
    "clavicle": (5, 8),
    "shoulder": (8, 9),
    "elbow": (9, 10),
}


@dataclass(frozen=True, slots=True)
class MvnAngleMap:
    """One row of the MVN → q table.

    MVN sends each joint as the angle triple (x, y, z) in degrees, applied as Rz(z)·Rx(x)·Ry(y)
    (distal relative to proximal, ISB axes). Before composing, component `component` of every MVN
    joint of `group` is multiplied by `sign` (±1: a mirrored axis convention); after decomposing in
    the model's axis sequence, `offset_rad` is added to q[q_index] (a different zero pose).
    """

    q_index: int
    group: str
    component: str  # "x", "y" or "z"
    sign: float
    offset_rad: float


# THE table. protocols/xsens.md gives MVN's axes and sequence but no signs; the right side is
# taken as right-handed about the ISB axes with the N-pose as zero, which is also the model's
# convention, so every sign is +1 and every offset 0. If a real MVN recording disagrees (or for a
# left-arm model, or another MVN export), change signs/offsets here and nowhere else.
MVN_TO_Q: tuple[MvnAngleMap, ...] = (
    MvnAngleMap(0, "trunk", "z", 1.0, 0.0),
    MvnAngleMap(1, "trunk", "x", 1.0, 0.0),
    MvnAngleMap(2, "trunk", "y", 1.0, 0.0),
    MvnAngleMap(3, "clavicle", "y", 1.0, 0.0),
    MvnAngleMap(4, "clavicle", "x", 1.0, 0.0),
    MvnAngleMap(5, "shoulder", "z", 1.0, 0.0),
    MvnAngleMap(6, "shoulder", "x", 1.0, 0.0),
    MvnAngleMap(7, "shoulder", "y", 1.0, 0.0),
    MvnAngleMap(8, "elbow", "z", 1.0, 0.0),
    MvnAngleMap(9, "elbow", "y", 1.0, 0.0),
)

_COMPONENT_INDEX = {"x": 0, "y": 1, "z": 2}
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


def _table_signs() -> dict[str, np.ndarray]:
    signs = {group: np.ones(3) for group in JOINT_GROUPS}
    for row in MVN_TO_Q:
        signs[row.group][_COMPONENT_INDEX[row.component]] = row.sign
    return signs


_MVN_SIGNS = _table_signs()
_Q_OFFSETS = np.array([row.offset_rad for row in sorted(MVN_TO_Q, key=lambda r: r.q_index)])


# ---------------------------------------------------------------------------------------------
# Rotation helpers, vectorised over leading dimensions.
def _rot(axis: str, angle: np.ndarray) -> np.ndarray:
    """Elementary rotation about X, Y or Z: angle (...,) rad -> (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    k = _AXIS_INDEX[axis]
    i, j = (k + 1) % 3, (k + 2) % 3
    out[..., k, k] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def _compose(angles: np.ndarray, sequence: str) -> np.ndarray:
    """R = Rot(seq[0], a[..., 0]) · Rot(seq[1], a[..., 1]) ...: angles (..., k) -> (..., 3, 3)."""
    out = _rot(sequence[0], angles[..., 0])
    for n, axis in enumerate(sequence[1:], start=1):
        out = out @ _rot(axis, angles[..., n])
    return out


def _euler_zxy(R: np.ndarray) -> np.ndarray:
    """(z, x, y) with R = Rz(z)·Rx(x)·Ry(y), x in [-π/2, π/2]: R (..., 3, 3) -> (..., 3)."""
    x = np.arctan2(R[..., 2, 1], np.hypot(R[..., 2, 0], R[..., 2, 2]))
    z = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
    y = np.arctan2(-R[..., 2, 0], R[..., 2, 2])
    return np.stack([z, x, y], axis=-1)


def _decompose(R: np.ndarray, sequence: str) -> np.ndarray:
    """Angles of R in the model's axis sequence of a joint group: (..., 3, 3) -> (..., len(sequence))."""
    if sequence == "ZXY":
        return _euler_zxy(R)
    if sequence == "ZY":  # the elbow: ZXY with the (carrying-angle) X dropped
        return _euler_zxy(R)[..., [0, 2]]
    if sequence == "YX":  # R = Ry(a)·Rx(b): row 1 is (0, cos b, -sin b), column 0 (cos a, 0, -sin a)
        a = np.arctan2(-R[..., 2, 0], R[..., 0, 0])
        b = np.arctan2(-R[..., 1, 2], R[..., 1, 1])
        return np.stack([a, b], axis=-1)
    raise BodyModelError(f"axis sequence: expected ZXY, ZY or YX, got {sequence!r}")


def _group_sequence(group: str) -> str:
    return "".join(JOINT_AXES[i] for i in JOINT_GROUPS[group])


def _rotation_power(R: np.ndarray, t: float) -> np.ndarray:
    """R^t about R's own axis (the shortest rotation): (..., 3, 3) -> (..., 3, 3)."""
    quat = _matrix_to_quat(R)
    w = np.clip(quat[..., 0], -1.0, 1.0)
    v = quat[..., 1:]
    half = np.arctan2(np.linalg.norm(v, axis=-1), w)  # θ/2
    sin_half = np.sin(half)
    # sin(tθ/2)/sin(θ/2) → t as θ → 0
    scale = np.where(sin_half > 1e-12, np.sin(t * half) / np.where(sin_half > 1e-12, sin_half, 1.0), t)
    out = np.concatenate([np.cos(t * half)[..., None], v * scale[..., None]], axis=-1)
    return _quat_to_matrix(out)


# MVN segment axes (X forward, Y left, Z up in the N-pose) vs the model's ISB segment axes:
# world←ISB segment = world←MVN segment · Rx(+90°), the same constant for every segment.
_MVN_FROM_ISB = _rot("X", np.pi / 2)


# ---------------------------------------------------------------------------------------------
# Input checking
def _as_q(q: Any, name: str = "q") -> np.ndarray:
    if isinstance(q, np.ndarray) and q.dtype == np.float64:
        arr = q  # the hot path: no copy, no conversion
    else:
        arr = _as_float_array(q, name)
    if arr.ndim not in (1, 2) or arr.shape[-1] != N_JOINTS:
        raise BodyModelError(f"{name}: expected shape (10,) or (N, 10) radians, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise BodyModelError(f"{name}: expected finite joint angles, got NaN or inf")
    return arr


def _as_float_array(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BodyModelError(f"{name}: expected numbers, got {type(value).__name__}") from exc
    if not np.all(np.isfinite(arr)):
        raise BodyModelError(f"{name}: expected finite numbers, got NaN or inf")
    return arr


def _as_scalar(value: Any, name: str) -> float:
    arr = _as_float_array(value, name)
    if arr.shape != ():
        raise BodyModelError(f"{name}: expected one number, got shape {arr.shape}")
    return float(arr)


# ---------------------------------------------------------------------------------------------
# MVN ↔ q
def q_from_mvn_joint_angles(joints: Mapping[tuple[int, int], Any]) -> np.ndarray:
    """q from MVN joint angles.

    joints: {(parent point ID, child point ID): (3,) or (N, 3) MVN angles (x, y, z) in degrees};
    needs jL5S1, jL4L3, jL1T12, jT9T8, jRightT4Shoulder, jRightShoulder, jRightElbow (others,
    e.g. ergonomic joints, are ignored). Returns q (10,) or (N, 10) radians.
    """
    groups: dict[str, np.ndarray] = {}
    lead: tuple[int, ...] | None = None
    for group, names in MVN_GROUP_JOINTS.items():
        R = None
        for joint in names:
            key = MVN_JOINTS[joint]
            if key not in joints:
                raise BodyModelError(
                    f"MVN joint angles: expected joint {joint} (points 0x{key[0]:04X}->0x{key[1]:04X}), missing"
                )
            a = _as_float_array(joints[key], f"MVN joint {joint}")
            if a.ndim not in (1, 2) or a.shape[-1] != 3:
                raise BodyModelError(f"MVN joint {joint}: expected (3,) or (N, 3) degrees, got shape {a.shape}")
            lead = _same_samples(lead, a.shape[:-1], f"MVN joint {joint}")
            a = np.radians(a) * _MVN_SIGNS[group]
            Rj = _rot("Z", a[..., 2]) @ _rot("X", a[..., 0]) @ _rot("Y", a[..., 1])
            R = Rj if R is None else R @ Rj
        groups[group] = R
    return _q_from_group_rotations(groups)


def _same_samples(lead: tuple[int, ...] | None, shape: tuple[int, ...], name: str) -> tuple[int, ...]:
    if lead is not None and shape != lead:
        raise BodyModelError(
            f"{name}: expected the same number of samples as the other MVN values ({lead}), got {shape}"
        )
    return shape


def _q_from_group_rotations(groups: dict[str, np.ndarray]) -> np.ndarray:
    (lead,) = {R.shape[:-2] for R in groups.values()}  # the callers checked that they agree
    q = np.empty(lead + (N_JOINTS,))
    for group, idx in JOINT_GROUPS.items():
        q[..., list(idx)] = _decompose(groups[group], _group_sequence(group))
    return q + _Q_OFFSETS


def _group_rotations_from_q(q: np.ndarray) -> dict[str, np.ndarray]:
    qm = q - _Q_OFFSETS
    return {group: _compose(qm[..., list(idx)], _group_sequence(group)) for group, idx in JOINT_GROUPS.items()}


def mvn_joint_angles_from_q(q: Any) -> dict[tuple[int, int], np.ndarray]:
    """MVN joint angles from q: q (10,) or (N, 10) rad -> {(parent, child): (3,) or (N, 3) degrees (x, y, z)}.

    The trunk rotation is split into four equal quarter rotations (jL5S1, jL4L3, jL1T12, jT9T8),
    so that composing them gives the trunk rotation exactly.
    """
    q = _as_q(q)
    out: dict[tuple[int, int], np.ndarray] = {}
    for group, R in _group_rotations_from_q(q).items():
        names = MVN_GROUP_JOINTS[group]
        if len(names) > 1:
            R = _rotation_power(R, 1.0 / len(names))
        z, x, y = np.moveaxis(_euler_zxy(R), -1, 0)
        angles = np.degrees(np.stack([x, y, z], axis=-1) * _MVN_SIGNS[group])
        for joint in names:
            out[MVN_JOINTS[joint]] = angles.copy()
    return out


def _segment_quaternion(value: Any, seg_id: int) -> np.ndarray:
    if isinstance(value, tuple) and len(value) == 2:  # PoseSample.segments: (position, quaternion)
        value = value[1]
    quat = _as_float_array(value, f"MVN segment {seg_id}")
    if quat.ndim not in (1, 2) or quat.shape[-1] != 4:
        raise BodyModelError(
            f"MVN segment {seg_id}: expected a (4,) or (N, 4) w-x-y-z quaternion, got shape {quat.shape}"
        )
    with np.errstate(over="ignore"):  # a huge component is rejected just below
        norm = np.linalg.norm(quat, axis=-1, keepdims=True)
    if np.any(norm < 1e-6) or not np.all(np.isfinite(norm)):
        raise BodyModelError(f"MVN segment {seg_id}: expected a unit quaternion, got norm {float(norm.min()):.3g}")
    return quat / norm


def q_from_mvn_segments(quats: Mapping[int, Any]) -> np.ndarray:
    """q from MVN segment orientations.

    quats: {segment ID: (4,) or (N, 4) world←segment quaternion w-x-y-z} (or PoseSample.segments'
    (position, quaternion) tuples); needs Pelvis 1, T8 5, RightShoulder 8, RightUpperArm 9,
    RightForeArm 10. Returns q (10,) or (N, 10) radians.
    """
    needed = sorted({seg for pair in MVN_GROUP_SEGMENTS.values() for seg in pair})
    R_isb: dict[int, np.ndarray] = {}
    lead: tuple[int, ...] | None = None
    for seg_id in needed:
        if seg_id not in quats:
            name = next(k for k, v in MVN_SEGMENT_IDS.items() if v == seg_id)
            raise BodyModelError(f"MVN segments: expected segment {seg_id} ({name}), missing")
        quat = _segment_quaternion(quats[seg_id], seg_id)
        lead = _same_samples(lead, quat.shape[:-1], f"MVN segment {seg_id}")
        R_isb[seg_id] = _quat_to_matrix(quat) @ _MVN_FROM_ISB
    groups = {
        group: np.swapaxes(R_isb[parent], -1, -2) @ R_isb[child]
        for group, (parent, child) in MVN_GROUP_SEGMENTS.items()
    }
    return _q_from_group_rotations(groups)


def mvn_segments_from_q(q: Any, pelvis: Any = (1.0, 0.0, 0.0, 0.0)) -> dict[int, np.ndarray]:
    """MVN segment orientations from q.

    q: (10,) or (N, 10) rad; pelvis: world←pelvis quaternion (4,) w-x-y-z in MVN's global frame
    (identity: the model's own upright pelvis). Returns {segment ID: (4,) or (N, 4) w-x-y-z} for
    Pelvis, L5, L3, T12 (the trunk split into quarter rotations), T8, RightShoulder, RightUpperArm,
    RightForeArm and RightHand (rigid on the forearm: the model has no wrist).
    """
    q = _as_q(q)
    groups = _group_rotations_from_q(q)
    pelvis_quat = _segment_quaternion(pelvis, 1)
    if pelvis_quat.shape not in ((4,), q.shape[:-1] + (4,)):
        raise BodyModelError(f"pelvis: expected shape (4,) or {q.shape[:-1] + (4,)}, got {pelvis_quat.shape}")
    R = np.broadcast_to(_quat_to_matrix(pelvis_quat) @ _MVN_FROM_ISB, q.shape[:-1] + (3, 3))
    quarter = _rotation_power(groups["trunk"], 0.25)
    isb: dict[int, np.ndarray] = {1: R}
    for seg_id in (2, 3, 4):
        R = R @ quarter
        isb[seg_id] = R
    isb[5] = isb[1] @ groups["trunk"]  # exactly, not through four roundings
    isb[8] = isb[5] @ groups["clavicle"]
    isb[9] = isb[8] @ groups["shoulder"]
    isb[10] = isb[9] @ groups["elbow"]
    isb[11] = isb[10]
    back = _MVN_FROM_ISB.T
    return {seg_id: _matrix_to_quat(R_seg @ back) for seg_id, R_seg in isb.items()}


# ---------------------------------------------------------------------------------------------
# Cuff gravity
def cuff_gravity_wrench(R_world_sensor: Any, mass: float, com: Any, gravity: Any = (0.0, 0.0, -9.81)) -> np.ndarray:
    """The wrench a cuff's own weight puts on its sensor, in the sensor frame.

    R_world_sensor: (3, 3) or (N, 3, 3) world←sensor rotation; mass: kg; com: (3,) m, cuff centre
    of mass in the sensor frame; gravity: (3,) m/s² in the world frame.
    Returns (6,) or (N, 6) [F; T] with F = m Rᵀ g, T = c × F (N, N·m).
    """
    R = _as_float_array(R_world_sensor, "R_world_sensor")
    if R.ndim not in (2, 3) or R.shape[-2:] != (3, 3):
        raise BodyModelError(f"R_world_sensor: expected shape (3, 3) or (N, 3, 3), got {R.shape}")
    c = _as_float_array(com, "cuff com")
    g = _as_float_array(gravity, "gravity")
    if c.shape != (3,) or g.shape != (3,):
        raise BodyModelError(f"cuff com and gravity: expected shape (3,), got {c.shape} and {g.shape}")
    m = _as_scalar(mass, "cuff mass")
    force = m * np.einsum("...ji,j->...i", R, g)
    return np.concatenate([force, np.cross(c, force)], axis=-1)


# ---------------------------------------------------------------------------------------------
# The model
@dataclass(frozen=True, eq=False)
class SensorMount:
    """Pose of a sensor frame on its segment.

    segment: one of SEGMENT_NAMES except "pelvis"; translation: (3,) m, sensor origin in the segment frame;
    rotation: (3, 3) segment←sensor (columns: the sensor's axes in segment coordinates).
    """

    segment: str
    translation: Any
    rotation: Any = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    def __post_init__(self) -> None:
        if self.segment not in SEGMENT_NAMES[1:]:  # a cuff on the fixed pelvis would carry nothing
            raise BodyModelError(
                f"sensor mount segment: expected one of {', '.join(SEGMENT_NAMES[1:])}, got {self.segment!r}"
            )
        t = _as_float_array(self.translation, "sensor mount translation")
        R = _as_float_array(self.rotation, "sensor mount rotation")
        if t.shape != (3,):
            raise BodyModelError(f"sensor mount translation: expected shape (3,) m, got {t.shape}")
        if R.shape != (3, 3):
            raise BodyModelError(f"sensor mount rotation: expected shape (3, 3), got {R.shape}")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise BodyModelError("sensor mount rotation: expected a proper rotation matrix (RᵀR = I, det = +1)")
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "rotation", R)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorMount):
            return NotImplemented
        return (
            self.segment == other.segment
            and np.array_equal(self.translation, other.translation)
            and np.array_equal(self.rotation, other.rotation)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable numpy fields


@dataclass(frozen=True)
class Segment:
    """One rigid segment: length m, mass kg, com (3,) m and inertia (3, 3) kg·m² about the com, in the segment frame."""

    name: str
    length: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray


def _de_leva_segment(
    key: str, height: float, mass: float, com_from_distal: bool
) -> tuple[float, float, float, np.ndarray]:
    """(length m, mass kg, CM distance from the proximal end m, principal inertia (Ixx, Iyy, Izz)) of a de Leva segment.

    com_from_distal: de Leva measures the CM from the first landmark; for the trunk pieces that is
    the upper (here distal) end.
    """
    _, length_mm, mass_pct, cm_pct, r_sag, r_trans, r_long = DE_LEVA_MALE[key]
    length = height * length_mm / DE_LEVA_STATURE_MM
    m = mass * mass_pct / 100.0
    cm = length * cm_pct / 100.0
    if com_from_distal:
        cm = length - cm
    inertia = m * (length * np.array([r_sag, r_long, r_trans]) / 100.0) ** 2
    return length, m, cm, inertia


def default_mounts(height: float) -> dict[str, SensorMount]:
    """Default cuff poses for a subject of `height` m.

    On top of the shoulder (sensor z up), mid upper arm lateral and mid forearm dorsal (sensor z lateral).
    """
    # in the shoulder segment's frame, whose origin is the sternoclavicular joint
    clav = height * (np.asarray(_SHOULDER_OFFSET_FRACTION) - np.asarray(_STERNOCLAVICULAR_FRACTION))
    l_ua = height * DE_LEVA_MALE["upper_arm"][1] / DE_LEVA_STATURE_MM
    l_fa = height * DE_LEVA_MALE["forearm"][1] / DE_LEVA_STATURE_MM
    sensor_up = _rot("X", -np.pi / 2)  # sensor z up (segment +Y), x anterior
    return {
        "clavicle": SensorMount("shoulder", 0.8 * clav + np.array([0.0, 0.03 * height, 0.0]), sensor_up),
        # sensor z lateral (segment +Z), x anterior, y up the arm
        "upper_arm": SensorMount("upper_arm", np.array([0.0, -0.5 * l_ua, 0.025 * height])),
        # in the N-pose the dorsum of the forearm faces laterally
        "forearm": SensorMount("forearm", np.array([0.0, -0.5 * l_fa, 0.02 * height])),
    }


class UpperBodyModel:
    """The scaled 10-DOF pelvis-to-right-wrist chain (Pinocchio model plus vectorised numpy kinematics).

    Not thread-safe: the single-sample methods reuse one pinocchio.Data.
    """

    sensor_frames: tuple[str, ...] = SENSOR_FRAMES
    joint_names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, height: float, mass: float, mounts: Mapping[str, SensorMount] | None = None) -> None:
        import pinocchio as pin

        height = _as_scalar(height, "height")
        mass = _as_scalar(mass, "mass")
        if not (math.isfinite(height) and 0.5 <= height <= 2.5):
            raise BodyModelError(f"height: expected metres in [0.5, 2.5], got {height:g}")
        if not (math.isfinite(mass) and 10.0 <= mass <= 300.0):
            raise BodyModelError(f"mass: expected kilograms in [10, 300], got {mass:g}")
        self.height = height
        self.mass = mass
        chosen = default_mounts(height)
        for name, mount in (mounts or {}).items():
            if name not in SENSOR_FRAMES:
                raise BodyModelError(f"sensor mount: expected one of {', '.join(SENSOR_FRAMES)}, got {name!r}")
            if not isinstance(mount, SensorMount):
                raise BodyModelError(f"sensor mount {name}: expected a SensorMount, got {type(mount).__name__}")
            chosen[name] = mount
        self.mounts: dict[str, SensorMount] = chosen
        self.lower_limits = np.radians([lo for lo, _ in _LIMITS_DEG])
        self.upper_limits = np.radians([hi for _, hi in _LIMITS_DEG])

        # --- geometry and inertia (segment frames = joint frames of the carrying joint)
        l_upt, m_upt, cm_upt, i_upt = _de_leva_segment("upper_trunk", height, mass, com_from_distal=True)
        l_mpt, m_mpt, cm_mpt, i_mpt = _de_leva_segment("middle_trunk", height, mass, com_from_distal=True)
        l_ua, m_ua, cm_ua, i_ua = _de_leva_segment("upper_arm", height, mass, com_from_distal=False)
        l_fa, m_fa, cm_fa, i_fa = _de_leva_segment("forearm", height, mass, com_from_distal=False)
        l_h, m_h, cm_h, i_h = _de_leva_segment("hand", height, mass, com_from_distal=False)
        # The trunk pivots at the omphalion (the lower end of de Leva's middle trunk, standing in
        # for L5/S1) and reaches the suprasternale (the T8/T4 level where the clavicles start).
        l_trunk = l_mpt + l_upt
        sternoclavicular = height * np.asarray(_STERNOCLAVICULAR_FRACTION)
        clavicle = height * np.asarray(_SHOULDER_OFFSET_FRACTION) - sternoclavicular
        self._joint_translations = np.zeros((N_JOINTS, 3))
        self._joint_translations[3] = np.array([0.0, l_trunk, 0.0]) + sternoclavicular
        self._joint_translations[5] = clavicle
        self._joint_translations[8] = (0.0, -l_ua, 0.0)
        self._pelvis_rotation = _rot("X", np.pi / 2)  # world←pelvis

        trunk_m = m_mpt + m_upt
        c_mpt = np.array([0.0, cm_mpt, 0.0])
        c_upt = np.array([0.0, l_mpt + cm_upt, 0.0])
        trunk_c = (m_mpt * c_mpt + m_upt * c_upt) / trunk_m
        trunk_i = np.diag(i_mpt) + np.diag(i_upt)
        for m_part, c_part in ((m_mpt, c_mpt), (m_upt, c_upt)):  # parallel axes to the joint COM
            d = c_part - trunk_c
            trunk_i = trunk_i + m_part * (d @ d * np.eye(3) - np.outer(d, d))
        self.segments: dict[str, Segment] = {
            "pelvis": Segment("pelvis", 0.0, 0.0, np.zeros(3), np.zeros((3, 3))),
            "trunk": Segment("trunk", l_trunk, trunk_m, trunk_c, trunk_i),
            # the shoulder girdle's mass is part of de Leva's upper trunk
            "shoulder": Segment("shoulder", float(np.linalg.norm(clavicle)), 0.0, np.zeros(3), np.zeros((3, 3))),
            "upper_arm": Segment("upper_arm", l_ua, m_ua, np.array([0.0, -cm_ua, 0.0]), np.diag(i_ua)),
            "forearm": Segment("forearm", l_fa, m_fa, np.array([0.0, -cm_fa, 0.0]), np.diag(i_fa)),
            "hand": Segment("hand", l_h, m_h, np.array([0.0, -cm_h, 0.0]), np.diag(i_h)),
        }
        # Placement of each segment frame in its carrying joint's frame (only the hand is offset).
        self._segment_offsets = {name: np.zeros(3) for name in SEGMENT_NAMES}
        self._segment_offsets["hand"] = np.array([0.0, -l_fa, 0.0])

        # --- Pinocchio model
        model = pin.Model()
        model.name = "rhhi_upper_body"
        parent = 0
        for j, (name, axis) in enumerate(zip(JOINT_NAMES, JOINT_AXES, strict=True)):
            rotation = self._pelvis_rotation if j == 0 else np.eye(3)
            placement = pin.SE3(rotation, self._joint_translations[j])
            joint_model = {"X": pin.JointModelRX, "Y": pin.JointModelRY, "Z": pin.JointModelRZ}[axis]()
            parent = model.addJoint(parent, joint_model, placement, name)
        model.lowerPositionLimit = self.lower_limits.copy()
        model.upperPositionLimit = self.upper_limits.copy()
        model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))

        previous = 0
        for name in SEGMENT_NAMES:
            j = _SEGMENT_JOINT[name]
            jid = j + 1
            seg = self.segments[name]
            offset = self._segment_offsets[name]
            if name == "pelvis":
                frame_placement = pin.SE3(self._pelvis_rotation, np.zeros(3))
            else:
                frame_placement = pin.SE3(np.eye(3), offset)
            if seg.mass > 0.0:
                model.appendBodyToJoint(jid, pin.Inertia(seg.mass, offset + seg.com, seg.inertia), pin.SE3.Identity())
            previous = model.addBodyFrame(f"{name}_link", jid, frame_placement, previous)
        self._sensor_frame_ids: list[int] = []
        for name in SENSOR_FRAMES:
            mount = self.mounts[name]
            jid = _SEGMENT_JOINT[mount.segment] + 1
            segment_frame = model.getFrameId(f"{mount.segment}_link")
            placement = model.frames[segment_frame].placement * pin.SE3(mount.rotation, mount.translation)
            frame = pin.Frame(name, jid, segment_frame, placement, pin.FrameType.OP_FRAME)
            self._sensor_frame_ids.append(model.addFrame(frame, False))
        self.model = model
        self._data = model.createData()
        self._pin = pin

        # --- numpy kinematics tables
        self._axis_index = np.array([_AXIS_INDEX[a] for a in JOINT_AXES])
        # sensors: (carrying joint index, R joint←sensor, t joint←sensor)
        self._sensor_joint = np.array([_SEGMENT_JOINT[self.mounts[s].segment] for s in SENSOR_FRAMES])
        self._sensor_rotation = np.stack([self.mounts[s].rotation for s in SENSOR_FRAMES])
        self._sensor_translation = np.stack(
            [self._segment_offsets[self.mounts[s].segment] + self.mounts[s].translation for s in SENSOR_FRAMES]
        )
        # bodies with mass: (joint index, mass, com in the joint frame)
        self._bodies = [
            (_SEGMENT_JOINT[name], seg.mass, self._segment_offsets[name] + seg.com)
            for name, seg in self.segments.items()
            if seg.mass > 0.0
        ]
        self._grav = np.array([0.0, 0.0, -9.81])
        # 6×6 per cuff: [F; T] in the sensor frame -> [F; M] in the carrying joint's frame, about its origin
        self._mount_transform = np.zeros((18, 18))
        for k in range(len(SENSOR_FRAMES)):
            R, t = self._sensor_rotation[k], self._sensor_translation[k]
            block = self._mount_transform[6 * k : 6 * k + 6, 6 * k : 6 * k + 6]
            block[:3, :3] = R
            block[3:, 3:] = R
            block[3:, :3] = np.cross(t, R.T).T  # [t]× R, column by column
        self._sensors_on_joint = [[k for k, js in enumerate(self._sensor_joint) if js == j] for j in range(N_JOINTS)]

    def _segment_tip(self, segment: str) -> np.ndarray:
        """The distal end of a segment in its own frame (m): the next joint, or the end of the hand."""
        return {
            "pelvis": np.zeros(3),
            "trunk": self._joint_translations[3],
            "shoulder": self._joint_translations[5],
            "upper_arm": self._joint_translations[8],
            "forearm": self._segment_offsets["hand"],
            "hand": np.array([0.0, -self.segments["hand"].length, 0.0]),
        }[segment]

    @classmethod
    def from_anthropometrics(
        cls, height: float, mass: float, mounts: Mapping[str, SensorMount] | None = None
    ) -> UpperBodyModel:
        """Scale the model from stature (m) and body mass (kg).

        mounts: {sensor frame: SensorMount} overriding `default_mounts(height)`.
        """
        return cls(height, mass, mounts)

    def with_mounts(self, mounts: Mapping[str, SensorMount]) -> UpperBodyModel:
        """The same subject with other sensor mounts (e.g. from a calibration file)."""
        return UpperBodyModel(self.height, self.mass, {**self.mounts, **mounts})

    # ----- kinematics (numpy, vectorised over samples)
    def _chain(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward kinematics: q (N, 10) -> axes (N, 10, 3) world joint axes, origins (N, 10, 3) m,
        frames {j: (N, 3, 3)} for the joints that carry a segment, with frames[j][:, k] the world
        coordinates of joint j's local axis k
        (that is, the transpose of world←joint j after its motion)."""
        n = q.shape[0]
        c = np.cos(q)
        s = np.sin(q)
        E = np.empty((n, 3, 3))
        E[:] = self._pelvis_rotation.T
        p = np.zeros((n, 3))
        axes = np.empty((n, N_JOINTS, 3))
        origins = np.empty((n, N_JOINTS, 3))
        frames: dict[int, np.ndarray] = {}
        for j in range(N_JOINTS):
            t = self._joint_translations[j]
            if t.any():
                p = p + t[0] * E[:, 0] + t[1] * E[:, 1] + t[2] * E[:, 2]
            k = self._axis_index[j]
            i, m = (k + 1) % 3, (k + 2) % 3
            cj = c[:, j, None]
            sj = s[:, j, None]
            ei = E[:, i].copy()
            em = E[:, m]
            E[:, i] = ei * cj + em * sj
            E[:, m] = em * cj - ei * sj
            axes[:, j] = E[:, k]
            origins[:, j] = p
            if j in _CARRYING_JOINTS:
                frames[j] = E.copy()
        return axes, origins, frames

    def _sensor_kinematics(self, frames: np.ndarray, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sensor frames from the chain: -> E_s (N, 3, 3, 3) (rows: sensor axes in world), p_s (N, 3, 3)."""
        Ej = np.stack([frames[j] for j in self._sensor_joint], axis=1)  # (N, 3 sensors, 3, 3)
        E_s = np.einsum("skm,nskd->nsmd", self._sensor_rotation, Ej)
        p_s = origins[:, self._sensor_joint] + np.einsum("sk,nskd->nsd", self._sensor_translation, Ej)
        return E_s, p_s

    @staticmethod
    def _torques_from_point_loads(
        axes: np.ndarray, origins: np.ndarray, loads: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]]
    ) -> np.ndarray:
        """τ_j = a_j · Σ_{loads on joint ≥ j} (T + (p − p_j) × F), all world (N, 3); -> (N, 10)."""
        n = axes.shape[0]
        tau = np.empty((n, N_JOINTS))
        force = np.zeros((n, 3))
        moment = np.zeros((n, 3))  # about the world origin
        by_joint: dict[int, list] = {}
        for load in loads:
            by_joint.setdefault(load[0], []).append(load)
        for j in range(N_JOINTS - 1, -1, -1):
            for _, point, f, t in by_joint.get(j, ()):
                force = force + f
                moment = moment + np.cross(point, f)
                if t is not None:
                    moment = moment + t
            tau[:, j] = np.einsum("nd,nd->n", axes[:, j], moment - np.cross(origins[:, j], force))
        return tau

    def _batch_joint_torques(self, q: np.ndarray, wrenches: np.ndarray) -> np.ndarray:
        """Backward recursion in local frames (RNEA's backward pass without inertia): q (N, 10), wrenches (N, 3, 6).

        The wrench carried by joint j, expressed in frame j about its origin, is moved to frame j-1
        by the joint's rotation and the parent's lever; τ_j is its moment about joint j's axis.
        No forward kinematics is needed, and every operation is on contiguous (N,) rows.
        """
        n = q.shape[0]
        c = np.cos(q.T)
        s = np.sin(q.T)
        # every cuff wrench, moved into its carrying joint's frame by the constant mount transform
        local = self._mount_transform @ wrenches.reshape(n, 18).T  # (18, N)
        force = np.zeros((3, n))
        moment = np.zeros((3, n))
        tau = np.empty((N_JOINTS, n))
        for j in range(N_JOINTS - 1, -1, -1):
            for k in self._sensors_on_joint[j]:
                force += local[6 * k : 6 * k + 3]
                moment += local[6 * k + 3 : 6 * k + 6]
            a = self._axis_index[j]
            tau[j] = moment[a]
            if j == 0:
                break
            i, m = (a + 1) % 3, (a + 2) % 3
            cj, sj = c[j], s[j]
            fi, fm = force[i].copy(), force[m]
            force[i] = cj * fi - sj * fm
            force[m] = sj * fi + cj * fm
            mi, mm = moment[i].copy(), moment[m]
            moment[i] = cj * mi - sj * mm
            moment[m] = sj * mi + cj * mm
            t = self._joint_translations[j]
            if t.any():  # moment about the parent's origin: + t × F
                moment[0] += t[1] * force[2] - t[2] * force[1]
                moment[1] += t[2] * force[0] - t[0] * force[2]
                moment[2] += t[0] * force[1] - t[1] * force[0]
        return tau.T

    def joint_torques(self, q: Any, wrenches: Any) -> np.ndarray:
        """τ = Σᵢ Jᵢᵀ wᵢ: q (10,) or (N, 10) rad, wrenches (3, 6) or (N, 3, 6) [F; T] in each sensor frame
        (N, N·m, applied to the patient, order SENSOR_FRAMES) -> τ (10,) or (N, 10) N·m."""
        if (
            type(q) is np.ndarray
            and type(wrenches) is np.ndarray
            and q.shape == (N_JOINTS,)
            and wrenches.shape == (3, 6)
            and q.dtype == np.float64
            and wrenches.dtype == np.float64
        ):
            # the on-line path (one sample per 100 Hz tick): a NaN or inf anywhere in the input
            # shows in τ, so one check of the result replaces two of the inputs
            tau = self._single_joint_torques(q, wrenches)
            if math.isfinite(tau.sum()):
                return tau
        q = _as_q(q)
        w = _as_float_array(wrenches, "wrenches")
        if w.shape != q.shape[:-1] + (3, 6):
            raise BodyModelError(
                f"wrenches: expected shape {q.shape[:-1] + (3, 6)} for q of shape {q.shape}, got {w.shape}"
            )
        if q.ndim == 1:
            return self._single_joint_torques(q, w)
        out = np.empty(q.shape)
        chunk = 1024  # keeps the working set in L1/L2 (measured: larger chunks are slower)
        for start in range(0, q.shape[0], chunk):
            stop = start + chunk
            out[start:stop] = self._batch_joint_torques(q[start:stop], w[start:stop])
        return out

    def _single_joint_torques(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Pinocchio: one pass of joint Jacobians, then the three LOCAL frame Jacobians (measured
        faster than the numpy recursion for one sample, whose cost is per-call overhead)."""
        pin = self._pin
        model, data = self.model, self._data
        f0, f1, f2 = self._sensor_frame_ids
        pin.computeJointJacobians(model, data, q)
        with np.errstate(invalid="ignore"):  # inf × 0 in a rejected input is reported by the caller
            tau = w[0] @ pin.getFrameJacobian(model, data, f0, pin.LOCAL)
            tau += w[1] @ pin.getFrameJacobian(model, data, f1, pin.LOCAL)
            tau += w[2] @ pin.getFrameJacobian(model, data, f2, pin.LOCAL)
        return tau

    def jacobians(self, q: Any) -> np.ndarray:
        """LOCAL frame Jacobians of the sensor frames, rows [v; ω].

        q (10,) or (N, 10) -> (3, 6, 10) or (N, 3, 6, 10), order SENSOR_FRAMES.
        """
        q = _as_q(q)
        single = q.ndim == 1
        qb = q[None] if single else q
        axes, origins, frames = self._chain(qb)
        E_s, p_s = self._sensor_kinematics(frames, origins)
        n = qb.shape[0]
        J = np.zeros((n, len(SENSOR_FRAMES), 6, N_JOINTS))
        for s, js in enumerate(self._sensor_joint):
            a = axes[:, : js + 1]  # (N, k, 3)
            v = np.cross(a, p_s[:, s, None, :] - origins[:, : js + 1])
            J[:, s, :3, : js + 1] = np.einsum("nmd,nkd->nmk", E_s[:, s], v)
            J[:, s, 3:, : js + 1] = np.einsum("nmd,nkd->nmk", E_s[:, s], a)
        return J[0] if single else J

    def sensor_poses(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the sensor frames.

        q (10,) or (N, 10) -> R (3, 3, 3) | (N, 3, 3, 3) world←sensor, p (3, 3) | (N, 3, 3) m.
        """
        q = _as_q(q)
        single = q.ndim == 1
        _, origins, frames = self._chain(q[None] if single else q)
        E_s, p_s = self._sensor_kinematics(frames, origins)
        R = np.swapaxes(E_s, -1, -2)
        return (R[0], p_s[0]) if single else (R, p_s)

    def segment_poses(self, q: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World poses of the segment frames: {segment: (R (3, 3) | (N, 3, 3) world←segment, p (3,) | (N, 3) m)}."""
        q = _as_q(q)
        single = q.ndim == 1
        qb = q[None] if single else q
        _, origins, frames = self._chain(qb)
        out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name in SEGMENT_NAMES:
            j = _SEGMENT_JOINT[name]
            if j < 0:
                R = np.broadcast_to(self._pelvis_rotation, (qb.shape[0], 3, 3)).copy()
                p = np.zeros((qb.shape[0], 3))
            else:
                E = frames[j]
                R = np.swapaxes(E, -1, -2)
                p = origins[:, j] + np.einsum("k,nkd->nd", self._segment_offsets[name], E)
            out[name] = (R[0], p[0]) if single else (R, p)
        return out

    def gravity_torques(self, q: Any) -> np.ndarray:
        """Generalised gravity of the patient's own segments, g(q) (the τ that holds q static):
        q (10,) or (N, 10) -> (10,) or (N, 10) N·m."""
        q = _as_q(q)
        if q.ndim == 1:
            return np.array(self._pin.computeGeneralizedGravity(self.model, self._data, q))
        axes, origins, frames = self._chain(q)
        loads = []
        for j, m, com in self._bodies:
            point = origins[:, j] + np.einsum("k,nkd->nd", com, frames[j])
            loads.append((j, point, np.broadcast_to(-m * self._grav, point.shape), None))
        return self._torques_from_point_loads(axes, origins, loads)

    # ----- export
    def to_urdf(self) -> str:
        """The scaled model as URDF (links per segment, massless links between the axes of a
        multi-DOF joint, and one fixed child link per sensor frame)."""
        pin = self._pin

        def fmt(values: Any) -> str:
            return " ".join(repr(float(v)) for v in np.ravel(values))

        def rpy(R: np.ndarray) -> str:
            return fmt(pin.rpy.matrixToRpy(np.asarray(R)))

        lines = ['<?xml version="1.0"?>', f'<robot name="{self.model.name}">', '  <link name="world"/>']
        segment_of_joint = {j: name for name, j in _SEGMENT_JOINT.items() if name not in ("pelvis", "hand")}

        def visual(segment: str) -> list[str]:
            """A cylinder from the segment origin to its distal end (a sphere for the pelvis), for viewers."""
            radius = self.height * _VISUAL_RADIUS_FRACTION[segment]
            if segment == "pelvis":
                return [f'    <visual><geometry><sphere radius="{fmt(radius)}"/></geometry></visual>']
            d = self._segment_tip(segment)
            length = float(np.linalg.norm(d))
            z = np.array([0.0, 0.0, 1.0])
            axis = np.cross(z, d / length)
            angle = math.atan2(float(np.linalg.norm(axis)), float(z @ d) / length)
            R = pin.exp3(axis / np.linalg.norm(axis) * angle) if np.linalg.norm(axis) > 1e-12 else np.eye(3)
            return [
                "    <visual>",
                f'      <origin xyz="{fmt(d / 2)}" rpy="{rpy(R)}"/>',
                f'      <geometry><cylinder radius="{fmt(radius)}" length="{fmt(length)}"/></geometry>',
                "    </visual>",
            ]

        def link(name: str, seg: Segment | None) -> None:
            shapes = visual(seg.name) if seg is not None else []
            if seg is None or seg.mass <= 0.0:
                lines.extend(
                    [f'  <link name="{name}">', *shapes, "  </link>"] if shapes else [f'  <link name="{name}"/>']
                )
                return
            inertia = seg.inertia
            lines.extend(
                [
                    f'  <link name="{name}">',
                    *shapes,
                    "    <inertial>",
                    f'      <origin xyz="{fmt(seg.com)}" rpy="0 0 0"/>',
                    f'      <mass value="{fmt(seg.mass)}"/>',
                    f'      <inertia ixx="{fmt(inertia[0, 0])}" ixy="{fmt(inertia[0, 1])}" ixz="{fmt(inertia[0, 2])}" '
                    f'iyy="{fmt(inertia[1, 1])}" iyz="{fmt(inertia[1, 2])}" izz="{fmt(inertia[2, 2])}"/>',
                    "    </inertial>",
                    "  </link>",
                ]
            )

        link("pelvis_link", self.segments["pelvis"])
        lines += [
            '  <joint name="pelvis_fixed" type="fixed">',
            '    <parent link="world"/>',
            '    <child link="pelvis_link"/>',
            f'    <origin xyz="0 0 0" rpy="{rpy(self._pelvis_rotation)}"/>',
            "  </joint>",
        ]
        parent_link = "pelvis_link"
        for j, name in enumerate(JOINT_NAMES):
            child = f"{segment_of_joint[j]}_link" if j in segment_of_joint else f"{name}_link"
            link(child, self.segments.get(segment_of_joint.get(j, "")))
            axis = np.zeros(3)
            axis[_AXIS_INDEX[JOINT_AXES[j]]] = 1.0
            lines += [
                f'  <joint name="{name}" type="revolute">',
                f'    <parent link="{parent_link}"/>',
                f'    <child link="{child}"/>',
                f'    <origin xyz="{fmt(self._joint_translations[j])}" rpy="0 0 0"/>',
                f'    <axis xyz="{fmt(axis)}"/>',
                f'    <limit lower="{fmt(self.lower_limits[j])}" upper="{fmt(self.upper_limits[j])}"'
                ' effort="300" velocity="10"/>',
                "  </joint>",
            ]
            parent_link = child
        link("hand_link", self.segments["hand"])
        lines += [
            '  <joint name="wrist_fixed" type="fixed">',
            '    <parent link="forearm_link"/>',
            '    <child link="hand_link"/>',
            f'    <origin xyz="{fmt(self._segment_offsets["hand"])}" rpy="0 0 0"/>',
            "  </joint>",
        ]
        for name in SENSOR_FRAMES:
            mount = self.mounts[name]
            lines += [
                f'  <link name="{name}"/>',
                f'  <joint name="{name}_mount" type="fixed">',
                f'    <parent link="{mount.segment}_link"/>',
                f'    <child link="{name}"/>',
                f'    <origin xyz="{fmt(mount.translation)}" rpy="{rpy(mount.rotation)}"/>',
                "  </joint>",
            ]
        lines.append("</robot>")
        return "\n".join(lines) + "\n"
