"""Cross-check of the MVN → q convention: q from MVN's joint angles (type 20) against q from its segment poses (02).

The segment orientations give q through geometry alone (each segment's ISB axes, the model's Euler
sequence); MVN's joint angles give q through the sign and offset table (`daq.body.mvn.MVN_TO_Q`,
assumed +1 / 0). When both are streamed they must agree: a joint whose two q are anti-correlated
has a flipped sign in the table, one whose mean difference is more than a few degrees has a
different zero. `ConventionCheck` accumulates the comparison on-line (the daemon reports it in
/diagnostics and `status`, and warns on stderr); `estimate_convention` fits signs and offsets from
a recording (`rhhi calibrate mvn`). Only the shoulder, elbow and forearm joints are checked: the
trunk is a composition of four spine joints and the clavicle a projection, where the two roads
differ by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.body.joints import JOINT_NAMES

CHECKED_JOINTS: tuple[int, ...] = (5, 6, 7, 8, 9)  # shoulder flexion, abduction, rotation; elbow flexion; pronation
OFFSET_WARN_DEG = 5.0  # "offset by more than a few degrees"
FLIP_CORRELATION = -0.5  # a correlation below this, over enough motion, is a flipped sign
MIN_MOTION_DEG = 3.0  # the SD of the joint's motion below which correlation says nothing
MIN_SAMPLES = 100  # compared samples before a verdict: 10 s of the daemon's 10 Hz comparison
DAEMON_STRIDE = 10  # the daemon compares every 10th MVN sample: two q conversions cost ~0.1-2 ms each


@dataclass(frozen=True)
class JointComparison:
    """One joint's comparison: q from the joint angles (x) against q from the segments (y)."""

    joint: str
    n: int
    offset_deg: float  # mean(y - x)
    correlation: float | None  # None: too little motion to say
    motion_deg: float  # SD of y
    verdict: str  # "ok", "sign_flipped", "offset", "too_little_motion", "too_few_samples"

    @property
    def sign(self) -> int:
        """The sign that maps x onto y (−1 when flipped)."""
        return -1 if self.verdict == "sign_flipped" else 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "offset_deg": round(self.offset_deg, 3),
            "correlation": None if self.correlation is None else round(self.correlation, 4),
            "motion_deg": round(self.motion_deg, 3),
            "verdict": self.verdict,
        }


def _compare(joint: int, n: int, sx: float, sy: float, sxx: float, syy: float, sxy: float) -> JointComparison:
    name = JOINT_NAMES[joint]
    if n < MIN_SAMPLES:
        return JointComparison(name, n, float("nan"), None, float("nan"), "too_few_samples")
    mx, my = sx / n, sy / n
    vx, vy = max(sxx / n - mx * mx, 0.0), max(syy / n - my * my, 0.0)
    motion = float(np.degrees(np.sqrt(vy)))
    correlation = None
    if motion >= MIN_MOTION_DEG and vx > 0.0:
        correlation = float(np.clip((sxy / n - mx * my) / np.sqrt(vx * vy), -1.0, 1.0))
    if correlation is not None and correlation < FLIP_CORRELATION:
        # y ≈ −x + c: the offset is that of the flipped map, c = mean(y + x)
        return JointComparison(name, n, float(np.degrees(my + mx)), correlation, motion, "sign_flipped")
    offset = float(np.degrees(my - mx))
    if abs(offset) > OFFSET_WARN_DEG:
        verdict = "offset"
    elif correlation is None:
        verdict = "too_little_motion"
    else:
        verdict = "ok"
    return JointComparison(name, n, offset, correlation, motion, verdict)


class ConventionCheck:
    """On-line sums of the comparison per checked joint; `report` gives the verdicts, `news` what changed."""

    def __init__(self) -> None:
        k = len(CHECKED_JOINTS)
        self.n = 0
        self._sums = np.zeros((5, k))  # x, y, xx, yy, xy
        self._index = list(CHECKED_JOINTS)
        self._told: dict[str, str] = {}

    def add(self, q_joint_angles: np.ndarray, q_segments: np.ndarray) -> None:
        """One sample: q (10,) rad from MVN's joint angles and from its segment orientations."""
        x = np.asarray(q_joint_angles, dtype=float)[self._index]
        y = np.asarray(q_segments, dtype=float)[self._index]
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            return
        # the difference of two angles wraps: compare y with the x nearest to it
        x = y - (np.mod(y - x + np.pi, 2 * np.pi) - np.pi)
        self._sums += np.stack([x, y, x * x, y * y, x * y])
        self.n += 1

    def comparisons(self) -> list[JointComparison]:
        s = self._sums
        return [_compare(j, self.n, *s[:, i]) for i, j in enumerate(CHECKED_JOINTS)]

    def report(self) -> dict[str, Any]:
        """{joint name: {n, offset_deg, correlation, motion_deg, verdict}} for /diagnostics and status."""
        return {c.joint: c.as_dict() for c in self.comparisons()}

    def news(self) -> list[str]:
        """Warnings not given yet: a joint newly found sign-flipped or offset (each verdict once)."""
        out = []
        for c in self.comparisons():
            if c.verdict in ("sign_flipped", "offset") and self._told.get(c.joint) != c.verdict:
                self._told[c.joint] = c.verdict
                out.append(warning_text(c))
        return out


def warning_text(c: JointComparison) -> str:
    if c.verdict == "sign_flipped":
        return (
            f"MVN cross-check: {c.joint} from MVN's joint angles runs against the one from its segment poses "
            f"(correlation {c.correlation:.2f} over {c.n} samples): the MVN sign of {c.joint} looks flipped; "
            "check it with `rhhi calibrate mvn SESSION.mcap` after this session"
        )
    return (
        f"MVN cross-check: {c.joint} from MVN's joint angles is {c.offset_deg:+.1f} deg off the one from its "
        f"segment poses (over {c.n} samples, more than {OFFSET_WARN_DEG:g} deg): a different zero; check it "
        "with `rhhi calibrate mvn SESSION.mcap` after this session"
    )


def estimate_convention(
    q_joint_angles: np.ndarray, q_segments: np.ndarray, current: Any = None
) -> tuple[dict[int, float], dict[int, float], list[JointComparison]]:
    """Signs and offsets for the table from a recording, given q computed both ways with the table `current`.

    q_joint_angles, q_segments: (N, 10) rad, the first from the joint angles through the table
    `current` (daq.body.mvn rows; default MVN_TO_Q). Returns ({q index: sign}, {q index: offset rad},
    comparisons) for the checked joints, so that `mvn_table(signs, offsets)` maps the same joint
    angles onto the segments' q. A joint with too little motion keeps its sign; its offset is still
    the mean difference.
    """
    from daq.body.mvn import MVN_TO_Q

    table = {row.q_index: row for row in (current or MVN_TO_Q)}
    check = ConventionCheck()
    for x, y in zip(np.asarray(q_joint_angles, float), np.asarray(q_segments, float), strict=True):
        check.add(x, y)
    signs: dict[int, float] = {}
    offsets: dict[int, float] = {}
    for joint, c in zip(CHECKED_JOINTS, check.comparisons(), strict=True):
        if c.verdict == "too_few_samples":
            continue
        row = table[joint]
        # x = q_raw + old_offset (q_raw: the decomposition under the old sign); y ≈ s·q_raw + c
        s = float(c.sign)
        signs[joint] = row.sign * s
        offsets[joint] = float(np.radians(c.offset_deg)) + s * row.offset_rad
    return signs, offsets, check.comparisons()


class PoseCrossCheck:
    """The daemon's side: each whole MVN sample with both segment poses and joint angles goes into the check.

    q_from_joints: the daemon's joint-angle mapping (the calibration file's table, if it has one).
    warn: called once per new finding (the daemon's stderr warning). stride: compare every
    stride-th sample (the statistics need no more, and the conversions are not free).
    """

    def __init__(self, q_from_joints: Any, warn: Any, stride: int = DAEMON_STRIDE) -> None:
        from daq.body import q_from_mvn_segments

        self._q_from_joints = q_from_joints
        self._q_from_segments = q_from_mvn_segments
        self._warn = warn
        self.check = ConventionCheck()
        self.errors = 0
        self.stride = max(1, int(stride))
        self._seen = 0
        self._since_news = 0

    def add(self, sample: Any) -> None:
        """A whole PoseSample (daq.samples); one without both parts is not compared."""
        if not (sample.segments and sample.joints):
            return
        self._seen += 1
        if self._seen % self.stride:
            return
        try:
            self.check.add(self._q_from_joints(sample.joints), self._q_from_segments(sample.segments))
        except Exception:  # a malformed sample is counted (daq.errors.BodyModelError); acquisition goes on
            self.errors += 1
            return
        self._since_news += 1
        if self._since_news >= 10:  # verdicts every 10 comparisons, not per sample
            self._since_news = 0
            for text in self.check.news():
                self._warn(text)

    def report(self) -> dict[str, Any] | None:
        """The comparison for /diagnostics and status; None until both kinds of datagram arrived."""
        if self.check.n == 0:
            return None
        return {"samples": self.check.n, "errors": self.errors, "joints": self.check.report()}
