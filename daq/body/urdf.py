"""URDF export of a scaled `UpperBodyModel` (for viewers and for checking the model against Pinocchio's URDF parser)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from daq.body.anthropometry import Segment
from daq.body.joints import AXIS_INDEX, JOINT_AXES, JOINT_NAMES, PELVIS_ROTATION, SEGMENT_JOINT, SENSOR_FRAMES
from daq.rotations import rotation_taking

if TYPE_CHECKING:
    from daq.body.model import UpperBodyModel

# radii of the URDF's display cylinders, fractions of stature (display only, no physics)
_VISUAL_RADIUS_FRACTION = {
    "pelvis": 0.06,
    "trunk": 0.07,
    "shoulder": 0.012,
    "upper_arm": 0.022,
    "forearm": 0.018,
    "hand": 0.015,
}


def model_to_urdf(body: UpperBodyModel) -> str:
    """The scaled model as URDF (links per segment, massless links between the axes of a
    multi-DOF joint, and one fixed child link per sensor frame)."""
    import pinocchio as pin

    geometry = body.geometry

    def fmt(values: Any) -> str:
        return " ".join(repr(float(v)) for v in np.ravel(values))

    def rpy(R: np.ndarray) -> str:
        return fmt(pin.rpy.matrixToRpy(np.asarray(R)))

    lines = ['<?xml version="1.0"?>', f'<robot name="{body.model.name}">', '  <link name="world"/>']
    segment_of_joint = {j: name for name, j in SEGMENT_JOINT.items() if name not in ("pelvis", "hand")}

    def visual(segment: str) -> list[str]:
        """A cylinder from the segment origin to its distal end (a sphere for the pelvis), for viewers."""
        radius = body.height * _VISUAL_RADIUS_FRACTION[segment]
        if segment == "pelvis":
            return [f'    <visual><geometry><sphere radius="{fmt(radius)}"/></geometry></visual>']
        d = geometry.segment_tip(segment)
        length = float(np.linalg.norm(d))
        R = rotation_taking([0.0, 0.0, 1.0], d)  # a URDF cylinder lies along its z
        return [
            "    <visual>",
            f'      <origin xyz="{fmt(d / 2)}" rpy="{rpy(R)}"/>',
            f'      <geometry><cylinder radius="{fmt(radius)}" length="{fmt(length)}"/></geometry>',
            "    </visual>",
        ]

    def link(name: str, seg: Segment | None) -> None:
        shapes = visual(seg.name) if seg is not None else []
        if seg is None or seg.mass <= 0.0:
            lines.extend([f'  <link name="{name}">', *shapes, "  </link>"] if shapes else [f'  <link name="{name}"/>'])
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

    link("pelvis_link", body.segments["pelvis"])
    lines += [
        '  <joint name="pelvis_fixed" type="fixed">',
        '    <parent link="world"/>',
        '    <child link="pelvis_link"/>',
        f'    <origin xyz="0 0 0" rpy="{rpy(PELVIS_ROTATION)}"/>',
        "  </joint>",
    ]
    parent_link = "pelvis_link"
    for j, name in enumerate(JOINT_NAMES):
        child = f"{segment_of_joint[j]}_link" if j in segment_of_joint else f"{name}_link"
        link(child, body.segments.get(segment_of_joint.get(j, "")))
        axis = np.zeros(3)
        axis[AXIS_INDEX[JOINT_AXES[j]]] = 1.0
        lines += [
            f'  <joint name="{name}" type="revolute">',
            f'    <parent link="{parent_link}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{fmt(geometry.joint_translations[j])}" rpy="0 0 0"/>',
            f'    <axis xyz="{fmt(axis)}"/>',
            f'    <limit lower="{fmt(body.lower_limits[j])}" upper="{fmt(body.upper_limits[j])}"'
            ' effort="300" velocity="10"/>',
            "  </joint>",
        ]
        parent_link = child
    link("hand_link", body.segments["hand"])
    lines += [
        '  <joint name="wrist_fixed" type="fixed">',
        '    <parent link="forearm_link"/>',
        '    <child link="hand_link"/>',
        f'    <origin xyz="{fmt(geometry.segment_offsets["hand"])}" rpy="0 0 0"/>',
        "  </joint>",
    ]
    for name in SENSOR_FRAMES:
        mount = body.mounts[name]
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
