"""The guided procedures on live streams: prompts, waiting for stillness, progress, then the pure math."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

import numpy as np

from calibration.acquire import LabStreams
from calibration.bias import BiasCapture, stationary_bias
from calibration.errors import CalibrationError, CaptureRefused
from calibration.gravity import MAX_CONDITION, CuffFit, Pose, identify_cuffs, measure_pose
from calibration.stillness import DEFAULT_THRESHOLDS, Stillness, StillnessThresholds, first_movement
from daq import clock
from daq.processing import Compensation

POSE_TOLERANCE_DEG = 25.0
"""A held pose further than this from the prompted one is reported (the fit uses what the tracker saw)."""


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
    measurements = []
    for k, pose in enumerate(poses, 1):
        operator.prompt(f"pose {k}/{len(poses)}: {pose.instruction}")
        if on_pose is not None:
            on_pose(pose)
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
