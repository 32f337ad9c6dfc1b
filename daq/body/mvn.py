"""MVN ↔ q: the one table of signs and offsets (`MVN_TO_Q`), MVN joint angles and segment orientations to q and back.

MVN joint angles arrive as the triple (x, y, z) in degrees and mean Rz(z)·Rx(x)·Ry(y), distal
relative to proximal. MVN segment quaternions are world←segment in MVN's segment axes (X forward,
Y left, Z up in the N-pose), so world←ISB segment = world←MVN segment · Rx(+90°) for every
segment. The trunk is the composition of the four spine joints; the clavicle's Ry·Rx is not a
sub-sequence of ZXY, so jRightT4Shoulder goes through the rotation matrix both ways (exact for
model-generated data; real MVN data with a clavicle axial rotation is projected).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq import kernels
from daq.body.checks import as_float_array, as_q
from daq.body.joints import JOINT_GROUPS, group_sequence
from daq.errors import BodyModelError
from daq.rotations import (
    axis_rotation,
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_quat,
    quat_to_matrix,
    rotation_power,
)
from daq.samples import N_JOINTS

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


def _table_signs(table: tuple[MvnAngleMap, ...] = MVN_TO_Q) -> dict[str, np.ndarray]:
    signs = {group: np.ones(3) for group in JOINT_GROUPS}
    for row in table:
        signs[row.group][_COMPONENT_INDEX[row.component]] = row.sign
    return signs


def _table_offsets(table: tuple[MvnAngleMap, ...] = MVN_TO_Q) -> np.ndarray:
    return np.array([row.offset_rad for row in sorted(table, key=lambda r: r.q_index)])


_MVN_SIGNS = _table_signs()
_Q_OFFSETS = _table_offsets()


def mvn_table(signs: Mapping[int, float], offsets_rad: Mapping[int, float]) -> tuple[MvnAngleMap, ...]:
    """MVN_TO_Q with the sign and offset of some q joints replaced (a lab's measured convention).

    signs: {q index: ±1}, offsets_rad: {q index: rad}; joints not named keep MVN_TO_Q's values. What
    `rhhi calibrate mvn` estimates and the calibration file's [mvn] table holds.
    """
    rows = []
    for row in MVN_TO_Q:
        sign = float(signs.get(row.q_index, row.sign))
        if sign not in (-1.0, 1.0):
            raise BodyModelError(f"MVN sign of q[{row.q_index}]: expected +1 or -1, got {sign}")
        offset = float(offsets_rad.get(row.q_index, row.offset_rad))
        if not np.isfinite(offset):
            raise BodyModelError(f"MVN offset of q[{row.q_index}]: expected a finite angle, got {offset}")
        rows.append(MvnAngleMap(row.q_index, row.group, row.component, sign, offset))
    return tuple(rows)


# MVN segment axes (X forward, Y left, Z up in the N-pose) vs the model's ISB segment axes:
# world←ISB segment = world←MVN segment · Rx(+90°), the same constant for every segment.
_MVN_FROM_ISB = axis_rotation("X", np.pi / 2)


def _decompose(R: np.ndarray, sequence: str) -> np.ndarray:
    """Angles of R in the model's axis sequence of a joint group: (..., 3, 3) -> (..., len(sequence))."""
    if sequence == "ZXY":
        return matrix_to_euler(R, "ZXY")
    if sequence == "ZY":  # the elbow: ZXY with the (carrying-angle) X dropped
        return matrix_to_euler(R, "ZXY")[..., [0, 2]]
    if sequence == "YX":
        # the clavicle, R = Ry(a)·Rx(b): row 1 is (0, cos b, -sin b), column 0 (cos a, 0, -sin a). Exact
        # for Ry·Rx; for a measured rotation with an axial part this is the model's own projection.
        a = np.arctan2(-R[..., 2, 0], R[..., 0, 0])
        b = np.arctan2(-R[..., 1, 2], R[..., 1, 1])
        return np.stack([a, b], axis=-1)
    raise BodyModelError(f"axis sequence: expected ZXY, ZY or YX, got {sequence!r}")


# The compiled single-sample paths (daq.kernels, once loaded) hard-code the groups' joints, segments and
# axis sequences; they are used only while the tables here are the ones they were written for.
_KERNEL_JOINTS = tuple(MVN_JOINTS[j] for names in MVN_GROUP_JOINTS.values() for j in names)
_KERNEL_SEGMENTS = (1, 5, 8, 9, 10)
_KERNEL_LAYOUT = (
    tuple(JOINT_GROUPS.items())
    == (("trunk", (0, 1, 2)), ("clavicle", (3, 4)), ("shoulder", (5, 6, 7)), ("elbow", (8, 9)))
    and tuple(group_sequence(g) for g in JOINT_GROUPS) == ("ZXY", "YX", "ZXY", "ZY")
    and tuple(MVN_GROUP_JOINTS) == tuple(JOINT_GROUPS)
    and tuple(len(names) for names in MVN_GROUP_JOINTS.values()) == (4, 1, 1, 1)
    and tuple(MVN_GROUP_SEGMENTS.values()) == ((1, 5), (5, 8), (8, 9), (9, 10))
)


@functools.lru_cache(maxsize=8)
def _kernel_operands(table: tuple[MvnAngleMap, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The table as the joint-angle kernel's operands: signs per MVN joint row (7, 3), offsets (10,)."""
    signs = _table_signs(table)
    rows = [signs[group] for group, names in MVN_GROUP_JOINTS.items() for _ in names]
    return np.ascontiguousarray(rows, dtype=np.float64), np.ascontiguousarray(_table_offsets(table), dtype=np.float64)


def _single_sample(value: Any, size: int) -> bool:
    return type(value) is np.ndarray and value.shape == (size,) and value.dtype.kind in "fiu"


def _compiled_q_from_joints(joints: Mapping[tuple[int, int], Any], table: tuple[MvnAngleMap, ...]) -> np.ndarray | None:
    """q of one sample through the compiled kernel; None where the numpy path must decide (or say what is wrong)."""
    deg = np.empty((len(_KERNEL_JOINTS), 3))
    for i, key in enumerate(_KERNEL_JOINTS):
        value = joints.get(key)
        if not _single_sample(value, 3):
            return None
        deg[i] = value
    signs, offsets = _kernel_operands(table)
    q = np.empty(N_JOINTS)
    return q if kernels.q_from_joint_angles(deg, signs, offsets, q) else None


def _compiled_q_from_segments(quats: Mapping[int, Any]) -> np.ndarray | None:
    """q of one sample's segment quaternions through the compiled kernel; None as `_compiled_q_from_joints`."""
    stacked = np.empty((len(_KERNEL_SEGMENTS), 4))
    for i, seg_id in enumerate(_KERNEL_SEGMENTS):
        value = quats.get(seg_id)
        if isinstance(value, tuple) and len(value) == 2:  # PoseSample.segments: (position, quaternion)
            value = value[1]
        if not _single_sample(value, 4):
            return None
        stacked[i] = value
    q = np.empty(N_JOINTS)
    return q if kernels.q_from_segment_quats(stacked, _kernel_operands(MVN_TO_Q)[1], q) else None


def q_from_mvn_joint_angles(
    joints: Mapping[tuple[int, int], Any], table: tuple[MvnAngleMap, ...] = MVN_TO_Q
) -> np.ndarray:
    """q from MVN joint angles.

    joints: {(parent point ID, child point ID): (3,) or (N, 3) MVN angles (x, y, z) in degrees};
    needs jL5S1, jL4L3, jL1T12, jT9T8, jRightT4Shoulder, jRightShoulder, jRightElbow (others,
    e.g. ergonomic joints, are ignored). table: the signs and offsets (default MVN_TO_Q; a lab's
    measured one from `mvn_table`). Returns q (10,) or (N, 10) radians.

    One sample goes through the compiled kernel once daq.kernels is loaded (equal to this numpy path to
    ~1e-15 rad: tests/daq/test_kernels.py).
    """
    if kernels.q_from_joint_angles is not None and _KERNEL_LAYOUT:
        q = _compiled_q_from_joints(joints, table)
        if q is not None:
            return q
    mvn_signs, offsets = (_MVN_SIGNS, _Q_OFFSETS) if table is MVN_TO_Q else (_table_signs(table), _table_offsets(table))
    signed: list[np.ndarray] = []
    lead: tuple[int, ...] | None = None
    for group, names in MVN_GROUP_JOINTS.items():
        for joint in names:
            key = MVN_JOINTS[joint]
            if key not in joints:
                raise BodyModelError(
                    f"MVN joint angles: expected joint {joint} (points 0x{key[0]:04X}->0x{key[1]:04X}), missing"
                )
            a = as_float_array(joints[key], f"MVN joint {joint}")
            if a.ndim not in (1, 2) or a.shape[-1] != 3:
                raise BodyModelError(f"MVN joint {joint}: expected (3,) or (N, 3) degrees, got shape {a.shape}")
            lead = _same_samples(lead, a.shape[:-1], f"MVN joint {joint}")
            signed.append(np.radians(a) * mvn_signs[group])
    # every joint in one call (Rz(z)·Rx(x)·Ry(y) of the MVN triple (x, y, z)): one MVN sample per tick
    R_joint = iter(euler_to_matrix(np.stack(signed)[..., [2, 0, 1]], "ZXY"))  # (joints, ..., 3, 3)
    groups: dict[str, np.ndarray] = {}
    for group, names in MVN_GROUP_JOINTS.items():
        R = next(R_joint)
        for _ in names[1:]:
            R = R @ next(R_joint)
        groups[group] = R
    return _q_from_group_rotations(groups, offsets)


def _same_samples(lead: tuple[int, ...] | None, shape: tuple[int, ...], name: str) -> tuple[int, ...]:
    if lead is not None and shape != lead:
        raise BodyModelError(
            f"{name}: expected the same number of samples as the other MVN values ({lead}), got {shape}"
        )
    return shape


def _q_from_group_rotations(groups: dict[str, np.ndarray], offsets: np.ndarray = _Q_OFFSETS) -> np.ndarray:
    (lead,) = {R.shape[:-2] for R in groups.values()}  # the callers checked that they agree
    q = np.empty(lead + (N_JOINTS,))
    for group, idx in JOINT_GROUPS.items():
        q[..., list(idx)] = _decompose(groups[group], group_sequence(group))
    return q + offsets


def _group_rotations_from_q(q: np.ndarray) -> dict[str, np.ndarray]:
    qm = q - _Q_OFFSETS
    return {group: euler_to_matrix(qm[..., list(idx)], group_sequence(group)) for group, idx in JOINT_GROUPS.items()}


def mvn_joint_angles_from_q(q: Any) -> dict[tuple[int, int], np.ndarray]:
    """MVN joint angles from q: q (10,) or (N, 10) rad -> {(parent, child): (3,) or (N, 3) degrees (x, y, z)}.

    The trunk rotation is split into four equal quarter rotations (jL5S1, jL4L3, jL1T12, jT9T8),
    so that composing them gives the trunk rotation exactly.
    """
    q = as_q(q)
    out: dict[tuple[int, int], np.ndarray] = {}
    for group, R in _group_rotations_from_q(q).items():
        names = MVN_GROUP_JOINTS[group]
        if len(names) > 1:
            R = rotation_power(R, 1.0 / len(names))
        z, x, y = np.moveaxis(matrix_to_euler(R, "ZXY"), -1, 0)
        angles = np.degrees(np.stack([x, y, z], axis=-1) * _MVN_SIGNS[group])
        for joint in names:
            out[MVN_JOINTS[joint]] = angles.copy()
    return out


def _segment_quaternion(value: Any, seg_id: int) -> np.ndarray:
    if isinstance(value, tuple) and len(value) == 2:  # PoseSample.segments: (position, quaternion)
        value = value[1]
    quat = as_float_array(value, f"MVN segment {seg_id}")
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
    RightForeArm 10. Returns q (10,) or (N, 10) radians. One sample goes through the compiled kernel once
    daq.kernels is loaded (as q_from_mvn_joint_angles).
    """
    if kernels.q_from_segment_quats is not None and _KERNEL_LAYOUT:
        q = _compiled_q_from_segments(quats)
        if q is not None:
            return q
    needed = sorted({seg for pair in MVN_GROUP_SEGMENTS.values() for seg in pair})
    checked: list[np.ndarray] = []
    lead: tuple[int, ...] | None = None
    for seg_id in needed:
        if seg_id not in quats:
            name = next(k for k, v in MVN_SEGMENT_IDS.items() if v == seg_id)
            raise BodyModelError(f"MVN segments: expected segment {seg_id} ({name}), missing")
        quat = _segment_quaternion(quats[seg_id], seg_id)
        lead = _same_samples(lead, quat.shape[:-1], f"MVN segment {seg_id}")
        checked.append(quat)
    # one conversion for every segment: per call, not per quaternion, is what a conversion costs
    world_isb = quat_to_matrix(np.stack(checked)) @ _MVN_FROM_ISB  # (segments, ..., 3, 3)
    R_isb = dict(zip(needed, world_isb, strict=True))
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
    q = as_q(q)
    groups = _group_rotations_from_q(q)
    pelvis_quat = _segment_quaternion(pelvis, 1)
    if pelvis_quat.shape not in ((4,), q.shape[:-1] + (4,)):
        raise BodyModelError(f"pelvis: expected shape (4,) or {q.shape[:-1] + (4,)}, got {pelvis_quat.shape}")
    R = np.broadcast_to(quat_to_matrix(pelvis_quat) @ _MVN_FROM_ISB, q.shape[:-1] + (3, 3))
    quarter = rotation_power(groups["trunk"], 0.25)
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
    quats = matrix_to_quat(np.stack([R_seg @ back for R_seg in isb.values()]))  # (segments, ..., 4)
    return dict(zip(isb, quats, strict=True))
