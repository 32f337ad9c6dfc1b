"""The chain's layout: joint names, axes, limits and groups, segments and the joint that carries each."""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from daq.rotations import axis_rotation
from daq.samples import SENSOR_NAMES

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
AXIS_INDEX: dict[str, int] = {"X": 0, "Y": 1, "Z": 2}
SENSOR_FRAMES: tuple[str, ...] = SENSOR_NAMES
# The segments a cuff can sit on: every one but the fixed pelvis (a cuff there would carry nothing).
CuffSegment = Literal["trunk", "shoulder", "upper_arm", "forearm", "hand"]
SEGMENT_NAMES: tuple[str, ...] = ("pelvis", *get_args(CuffSegment))

# Joint limits (degrees, right-handed about the ISB axis). The X joints stay inside ±90°, where
# the ZXY decomposition is unique, so q → MVN → q is exact over the whole range.
LIMITS_DEG: tuple[tuple[float, float], ...] = (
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
SEGMENT_JOINT: dict[str, int] = {
    "pelvis": -1,
    "trunk": 2,
    "shoulder": 4,
    "upper_arm": 7,
    "forearm": 9,
    "hand": 9,
}
CARRYING_JOINTS = frozenset(j for j in SEGMENT_JOINT.values() if j >= 0)

# world←pelvis: the pelvis is the fixed base at the world origin, upright in MVN's Z-up world.
PELVIS_ROTATION: np.ndarray = axis_rotation("X", np.pi / 2)
PELVIS_ROTATION.flags.writeable = False  # shared by every model


def group_sequence(group: str) -> str:
    """The model's axis sequence of a joint group, e.g. "ZXY" for the shoulder."""
    return "".join(JOINT_AXES[i] for i in JOINT_GROUPS[group])


GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s² in the world frame (MVN's: Z up)
