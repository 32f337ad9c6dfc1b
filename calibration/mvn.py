"""`rhhi calibrate mvn SESSION.mcap`: MVN's joint-angle signs and offsets estimated from a recorded session.

A session whose MVN stream carried both segment poses (type 02) and joint angles (type 20) holds q
twice: through geometry from the segments, and through the sign/offset table from the joint
angles. `estimate_mvn_convention` fits, per checked joint (shoulder, elbow, forearm), the sign and
offset that make the second agree with the first (daq.mvn_check), for the calibration file's [mvn]
table, which the daemon then applies to MVN's joint angles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration.errors import CalibrationError


@dataclass(frozen=True)
class MvnEstimate:
    """What a session says about MVN's convention: the new signs/offsets by joint name, and the comparisons."""

    samples: int
    signs: dict[str, int]
    offsets_deg: dict[str, float]
    comparisons: list[Any]  # daq.mvn_check.JointComparison, against the table in use when estimated

    def lines(self) -> list[str]:
        out = []
        for c in self.comparisons:
            corr = "n/a" if c.correlation is None else f"{c.correlation:+.3f}"
            new = ""
            if c.joint in self.signs:
                new = f" -> sign {self.signs[c.joint]:+d}, offset {self.offsets_deg[c.joint]:+.2f} deg"
            out.append(f"{c.joint}: {c.verdict} (correlation {corr}, offset {c.offset_deg:+.2f} deg){new}")
        return out


def estimate_mvn_convention(session_path: str | Path, current: Any = None) -> MvnEstimate:
    """Estimate from the /xsens/mvn/pose of a session file; `current`: the table in use (default MVN_TO_Q)."""
    from daq.body import JOINT_NAMES
    from daq.body.mvn import (
        MVN_GROUP_JOINTS,
        MVN_GROUP_SEGMENTS,
        MVN_JOINTS,
        MVN_TO_Q,
        q_from_mvn_joint_angles,
        q_from_mvn_segments,
    )
    from daq.mvn_check import MIN_SAMPLES, estimate_convention
    from daq.recording import read_session

    table = current or MVN_TO_Q
    pose = read_session(session_path).pose
    where = f"{session_path}: /xsens/mvn/pose"
    if pose is None or pose["t_ns"].shape[0] == 0:
        raise CalibrationError(f"{where}: no MVN samples in the session")
    joints = {tuple(pc): k for k, pc in enumerate(map(tuple, pose["joints"]))}
    segments = {int(sid): k for k, sid in enumerate(pose["segment_ids"])}
    needed_joints = [MVN_JOINTS[j] for names in MVN_GROUP_JOINTS.values() for j in names]
    needed_segments = sorted({s for pair in MVN_GROUP_SEGMENTS.values() for s in pair})
    lacking = [f"joint 0x{p:04X}->0x{c:04X}" for p, c in needed_joints if (p, c) not in joints]
    lacking += [f"segment {s}" for s in needed_segments if s not in segments]
    if lacking:
        raise CalibrationError(
            f"{where}: expected MVN segment poses and joint angles both (stream 'Position + Quaternion' and "
            f"'Joint Angles'); missing {', '.join(lacking[:4])}"
        )
    angles = {pc: pose["joint_angles_deg"][:, joints[pc]] for pc in needed_joints}
    quats = {s: pose["quaternions"][:, segments[s]] for s in needed_segments}
    rows = np.ones(pose["t_ns"].shape[0], dtype=bool)
    for a in (*angles.values(), *quats.values()):
        rows &= np.isfinite(a).all(axis=1)
    rows &= np.all([np.linalg.norm(q, axis=1) > 0.5 for q in quats.values()], axis=0)
    n = int(rows.sum())
    if n == 0:
        raise CalibrationError(f"{where}: no sample carries both the segment poses and the joint angles")
    q_ja = q_from_mvn_joint_angles({pc: a[rows] for pc, a in angles.items()}, table=table)
    q_seg = q_from_mvn_segments({s: q[rows] for s, q in quats.items()})
    signs, offsets, comparisons = estimate_convention(q_ja, q_seg, table)
    if not signs:
        raise CalibrationError(f"{where}: {n} samples with both; at least {MIN_SAMPLES} are needed")
    return MvnEstimate(
        n,
        {JOINT_NAMES[j]: int(s) for j, s in signs.items()},
        {JOINT_NAMES[j]: float(np.degrees(o)) for j, o in offsets.items()},
        comparisons,
    )
