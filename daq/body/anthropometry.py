"""Segment lengths, masses and inertias scaled from stature and body mass (de Leva 1996), and where the joints sit.

de Leva (1996), "Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters", J. Biomech.
29(9):1223-1230, Table 4, male values, scaled by stature and body mass (`DE_LEVA_MALE`). The
shoulder breadth (not in de Leva) follows Drillis & Contini (1966).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from daq.body.joints import SEGMENT_NAMES
from daq.samples import N_JOINTS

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
SHOULDER_OFFSET_FRACTION = (-0.02, -0.02, 0.11)
# The clavicle pivots at the right sternoclavicular joint, lateral of the midline. It must not sit
# on the trunk's axis: there the clavicle protraction axis (Y) would be the trunk rotation axis (Y)
# on one line, every wrench distal to it would give trunk_rotation == clavicle_protraction torque,
# and the three cuffs could not span the 10 joint torques (the stacked Jacobian had rank 9).
STERNOCLAVICULAR_FRACTION = (0.0, 0.0, 0.015)


@dataclass(frozen=True)
class Segment:
    """One rigid segment: length m, mass kg, com (3,) m and inertia (3, 3) kg·m² about the com, in the segment frame."""

    name: str
    length: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray


def de_leva_segment(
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


@dataclass(frozen=True, eq=False)
class ScaledGeometry:
    """The chain scaled to one subject (segment frames = joint frames of the carrying joint).

    segments: {name: Segment}; joint_translations (10, 3) m: each joint's origin in its parent's
    frame; segment_offsets: {segment: (3,) m}, each segment frame's origin in its carrying joint's
    frame (only the hand is offset).
    """

    segments: dict[str, Segment]
    joint_translations: np.ndarray
    segment_offsets: dict[str, np.ndarray]

    def segment_tip(self, segment: str) -> np.ndarray:
        """The distal end of a segment in its own frame (m): the next joint, or the end of the hand."""
        return {
            "pelvis": np.zeros(3),
            "trunk": self.joint_translations[3],
            "shoulder": self.joint_translations[5],
            "upper_arm": self.joint_translations[8],
            "forearm": self.segment_offsets["hand"],
            "hand": np.array([0.0, -self.segments["hand"].length, 0.0]),
        }[segment]


def scaled_geometry(height: float, mass: float) -> ScaledGeometry:
    """Segments and joint placements for a subject of `height` m and `mass` kg."""
    l_upt, m_upt, cm_upt, i_upt = de_leva_segment("upper_trunk", height, mass, com_from_distal=True)
    l_mpt, m_mpt, cm_mpt, i_mpt = de_leva_segment("middle_trunk", height, mass, com_from_distal=True)
    l_ua, m_ua, cm_ua, i_ua = de_leva_segment("upper_arm", height, mass, com_from_distal=False)
    l_fa, m_fa, cm_fa, i_fa = de_leva_segment("forearm", height, mass, com_from_distal=False)
    l_h, m_h, cm_h, i_h = de_leva_segment("hand", height, mass, com_from_distal=False)
    # The trunk pivots at the omphalion (the lower end of de Leva's middle trunk, standing in
    # for L5/S1) and reaches the suprasternale (the T8/T4 level where the clavicles start).
    l_trunk = l_mpt + l_upt
    sternoclavicular = height * np.asarray(STERNOCLAVICULAR_FRACTION)
    clavicle = height * np.asarray(SHOULDER_OFFSET_FRACTION) - sternoclavicular
    joint_translations = np.zeros((N_JOINTS, 3))
    joint_translations[3] = np.array([0.0, l_trunk, 0.0]) + sternoclavicular
    joint_translations[5] = clavicle
    joint_translations[8] = (0.0, -l_ua, 0.0)

    trunk_m = m_mpt + m_upt
    c_mpt = np.array([0.0, cm_mpt, 0.0])
    c_upt = np.array([0.0, l_mpt + cm_upt, 0.0])
    trunk_c = (m_mpt * c_mpt + m_upt * c_upt) / trunk_m
    trunk_i = np.diag(i_mpt) + np.diag(i_upt)
    for m_part, c_part in ((m_mpt, c_mpt), (m_upt, c_upt)):  # parallel axes to the joint COM
        d = c_part - trunk_c
        trunk_i = trunk_i + m_part * (d @ d * np.eye(3) - np.outer(d, d))
    segments = {
        "pelvis": Segment("pelvis", 0.0, 0.0, np.zeros(3), np.zeros((3, 3))),
        "trunk": Segment("trunk", l_trunk, trunk_m, trunk_c, trunk_i),
        # the shoulder girdle's mass is part of de Leva's upper trunk
        "shoulder": Segment("shoulder", float(np.linalg.norm(clavicle)), 0.0, np.zeros(3), np.zeros((3, 3))),
        "upper_arm": Segment("upper_arm", l_ua, m_ua, np.array([0.0, -cm_ua, 0.0]), np.diag(i_ua)),
        "forearm": Segment("forearm", l_fa, m_fa, np.array([0.0, -cm_fa, 0.0]), np.diag(i_fa)),
        "hand": Segment("hand", l_h, m_h, np.array([0.0, -cm_h, 0.0]), np.diag(i_h)),
    }
    segment_offsets = {name: np.zeros(3) for name in SEGMENT_NAMES}
    segment_offsets["hand"] = np.array([0.0, -l_fa, 0.0])
    return ScaledGeometry(segments, joint_translations, segment_offsets)
