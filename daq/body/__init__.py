"""The patient's 10-DOF upper-body model (pelvis to right wrist): cuff wrenches → joint torques, MVN ↔ q.

The room, one job per module:

* `joints`: the chain's layout (joint names, ISB axes, limits, MVN joint groups, segments).
* `anthropometry`: de Leva (1996) segment lengths, masses and inertias scaled to the subject.
* `cuffs`: the sensor mounts on the segments and a cuff's own weight in its sensor frame.
* `model`: `UpperBodyModel`, the Pinocchio model and τ = Σᵢ Jᵢᵀ wᵢ.
* `kinematics`: the same chain in numpy, vectorised over samples (batches).
* `mvn`: MVN joint angles and segment orientations ↔ q, with the one table `MVN_TO_Q`.
* `urdf`: URDF export.
* `checks`: input checking (BodyModelError).

Rotations come from `daq.rotations`. Import from `daq.body`; the modules are its layout.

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

from daq.body.anthropometry import DE_LEVA_MALE, DE_LEVA_STATURE_MM, Segment
from daq.body.cuffs import SensorMount, cuff_gravity_wrench, default_mounts
from daq.body.joints import JOINT_AXES, JOINT_GROUPS, JOINT_NAMES, SEGMENT_NAMES, SENSOR_FRAMES
from daq.body.model import UpperBodyModel
from daq.body.mvn import (
    MVN_GROUP_JOINTS,
    MVN_GROUP_SEGMENTS,
    MVN_JOINTS,
    MVN_SEGMENT_IDS,
    MVN_TO_Q,
    MvnAngleMap,
    mvn_joint_angles_from_q,
    mvn_segments_from_q,
    q_from_mvn_joint_angles,
    q_from_mvn_segments,
)

__all__ = [
    "DE_LEVA_MALE",
    "DE_LEVA_STATURE_MM",
    "JOINT_AXES",
    "JOINT_GROUPS",
    "JOINT_NAMES",
    "MVN_GROUP_JOINTS",
    "MVN_GROUP_SEGMENTS",
    "MVN_JOINTS",
    "MVN_SEGMENT_IDS",
    "MVN_TO_Q",
    "MvnAngleMap",
    "SEGMENT_NAMES",
    "SENSOR_FRAMES",
    "Segment",
    "SensorMount",
    "UpperBodyModel",
    "cuff_gravity_wrench",
    "default_mounts",
    "mvn_joint_angles_from_q",
    "mvn_segments_from_q",
    "q_from_mvn_joint_angles",
    "q_from_mvn_segments",
]
