"""The guided procedures on live streams: prompts, waiting for stillness, progress, then the pure math."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

import numpy as np

from calibration.acquire import LabStreams
from calibration.bias import BiasCapture, stationary_bias
from calibration.errors import CalibrationError, CaptureRefused
from calibration.gravity import MAX_CONDITION, CuffFit, Pose, PoseMeasurement, identify_cuffs, measure_pose
from calibration.stillness import DEFAULT_THRESHOLDS, Stillness, StillnessThresholds, first_movement
from daq import clock
from daq.processing import Compensation

POSE_TOLERANCE_DEG = 25.0
"""A held pose further than this from the prompted one is reported (the fit uses what the tracker saw)."""
NEW_POSE_DEG = 20.0
"""A cuff counts as moved on to the next pose once its up direction turned this far from the last pose."""


class Operator:
    """Talks to whoever runs the procedure. Interactive: waits for Enter at each prompt. The live
    readout redraws one line on a terminal (`live`, default: when `out` is a terminal or the operator
    is interactive); otherwise it is printed at most once a second."""

    def __init__(
        self,
        interactive: bool,
        out: TextIO | None = None,
        read_line: Callable[[], str] | None = None,
        live: bool | None = None,
    ) -> None:
        self.interactive = interactive
        self.out = out if out is not None else sys.stdout
        self.read_line = read_line if read_line is not None else sys.stdin.readline
        if live is None:
            isatty = getattr(self.out, "isatty", None)
            live = interactive or bool(isatty is not None and isatty())
        self.live = live
        self._live = False
        self._last_readout_ns = 0

    def say(self, text: str) -> None:
        self._end_live()
        print(text, file=self.out, flush=True)

    def prompt(self, text: str) -> None:
        """Show `text`; interactive: wait for Enter."""
        self._end_live()
        if self.interactive:
            print(f"{text} — press Enter when ready", file=self.out, flush=True)
            line = self.read_line()
            if line == "":
                raise CalibrationError("input closed before the procedure ended (use --non-interactive in scripts)")
        else:
            print(text, file=self.out, flush=True)

    def readout(self, verdict: Stillness) -> None:
        if self.live:
            self.out.write("\r" + verdict.readout() + "   ")
            self.out.flush()
            self._live = True
            return
        now = clock.monotonic_ns()
        if verdict.still or now - self._last_readout_ns >= 1_000_000_000:
            self._last_readout_ns = now
            print(verdict.readout(), file=self.out, flush=True)

    def _end_live(self) -> None:
        if self._live:
            self.out.write("\n")
            self._live = False


def capture_bias(
    streams: LabStreams,
    operator: Operator,
    *,
    seconds: float,
    compensation: Compensation | None,
    thresholds: StillnessThresholds = DEFAULT_THRESHOLDS,
    still_timeout_s: float = 60.0,
    attempts: int = 3,
) -> BiasCapture:
    """Wait until the wearer is still, record `seconds`, and average it (refused if they moved).

    A recording with a stream gap is taken again (up to `attempts`); movement is never retried: the
    refusal goes to the operator, who decides."""
    operator.prompt("Bias capture: the wearer relaxes and holds still, cuffs on, nobody touching them")
    operator.say(f"waiting for stillness (windows of {thresholds.window_s:g} s)...")
    streams.wait_until_still(thresholds, still_timeout_s, operator.readout)
    for attempt in range(1, attempts + 1):
        operator.say(f"still: recording {seconds:g} s")
        try:
            w, q = streams.record(seconds)
            break
        except CalibrationError as exc:  # a stream paused during the recording: wait and record again
            if attempt == attempts:
                raise
            operator.say(f"{exc}; again ({attempt}/{attempts})")
            streams.wait_until_still(thresholds, still_timeout_s, operator.readout)
    return stationary_bias(w, q, streams.sensors, streams.rate_hz, compensation, thresholds)


def _bar(done: int, total: int, width: int = 20) -> str:
    filled = int(round(width * done / total))
    return "[" + "#" * filled + "." * (width - filled) + f"] {done}/{total}"


def held_angle_deg(pose: Pose, gravity_sensor: np.ndarray) -> float:
    """Angle (deg) between the prompted up direction and the up direction the tracker measured."""
    up = -np.asarray(gravity_sensor, dtype=np.float64)
    up /= np.linalg.norm(up)
    return float(np.degrees(np.arccos(np.clip(np.dot(up, pose.up), -1.0, 1.0))))


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (deg) between matching rows of two (S, 3) arrays of vectors."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def wait_for_new_pose(
    streams: LabStreams,
    operator: Operator,
    pose: Pose,
    previous_gravity: np.ndarray,
    timeout_s: float,
    poll_s: float = 0.2,
) -> None:
    """Block until every cuff has left the previous pose (up direction turned by NEW_POSE_DEG or more)
    or is near the prompted one, so a pose is never recorded twice; CalibrationError after timeout_s.

    previous_gravity: (S, 3) mean gravity in each sensor frame at the previous pose."""
    deadline = clock.monotonic_ns() + int(timeout_s * 1e9)
    target = -np.asarray(pose.up, dtype=np.float64)
    last_note = 0
    while True:
        try:
            _, q = streams.window(0.05)
        except CalibrationError:  # a stream paused: keep waiting
            q = None
        if q is not None:
            g = measure_pose(np.zeros(q.shape[:2] + (6,)), q[-1:]).gravity_sensor  # (S, 3)
            turned = _angles_deg(g, previous_gravity)
            near = _angles_deg(g, np.broadcast_to(target, g.shape))
            waiting = [
                name
                for i, name in enumerate(streams.sensors)
                if turned[i] < NEW_POSE_DEG and near[i] > POSE_TOLERANCE_DEG
            ]
            if not waiting:
                return
            now = clock.monotonic_ns()
            if now - last_note >= 2_000_000_000:
                last_note = now
                operator.say(f"waiting for {', '.join(waiting)} to be turned to the new pose ({pose.name} up)")
            if now > deadline:
                raise CalibrationError(
                    f"pose {pose.name} up: {', '.join(waiting)} still in the previous pose after {timeout_s:g} s"
                )
        elif clock.monotonic_ns() > deadline:
            raise CalibrationError(f"pose {pose.name} up: no orientation data for {timeout_s:g} s")
        clock.sleep(poll_s)


def identify_gravity(
    streams: LabStreams,
    operator: Operator,
    poses: Sequence[Pose],
    *,
    seconds_per_pose: float = 2.0,
    thresholds: StillnessThresholds = DEFAULT_THRESHOLDS,
    still_timeout_s: float = 60.0,
    attempts: int = 3,
    on_pose: Callable[[Pose], Any] | None = None,
    max_condition: float = MAX_CONDITION,
) -> dict[str, CuffFit]:
    """Prompt each pose, wait for stillness, record it (again if the cuffs moved), then fit every cuff.

    on_pose(pose) is called after each prompt (a simulated lab uses it to hold the pose).
    """
    operator.say(
        "Cuff gravity identification: take the cuffs off the arm; for each pose, rest every cuff with the "
        "named sensor axis pointing straight up (a jig or a block), nothing touching the cuffs."
    )
    measurements: list[PoseMeasurement] = []
    for k, pose in enumerate(poses, 1):
        operator.prompt(f"pose {k}/{len(poses)}: {pose.instruction}")
        if on_pose is not None:
            on_pose(pose)
        if measurements:
            wait_for_new_pose(streams, operator, pose, measurements[-1].gravity_sensor, still_timeout_s)
        for attempt in range(1, attempts + 1):
            streams.wait_until_still(thresholds, still_timeout_s, operator.readout)
            try:
                w, q = streams.record(seconds_per_pose)
            except CalibrationError as exc:  # a stream paused during the recording: record the pose again
                operator.say(f"{exc}; again ({attempt}/{attempts})")
                continue
            moved = first_movement(w, q, streams.sensors, streams.rate_hz, thresholds)
            if moved is None:
                break
            operator.say(f"moved during the recording ({'; '.join(moved[1].reasons)}); again ({attempt}/{attempts})")
        else:
            raise CaptureRefused(f"pose {k} ({pose.name} up): the cuffs did not stay still in {attempts} attempts")
        m = measure_pose(w, q)
        measurements.append(m)
        off = [
            f"{name} {held_angle_deg(pose, m.gravity_sensor[i]):.0f}°"
            for i, name in enumerate(streams.sensors)
            if held_angle_deg(pose, m.gravity_sensor[i]) > POSE_TOLERANCE_DEG
        ]
        note = f" (held away from the prompted pose: {', '.join(off)}; kept as measured)" if off else ""
        operator.say(f"{_bar(k, len(poses))} pose {k} recorded{note}")
    return identify_cuffs(measurements, streams.sensors, max_condition)
