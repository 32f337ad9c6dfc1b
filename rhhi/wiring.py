"""The wiring of rooms that must not know each other: on-line prediction into `rhhi daq run`.

daq's daemon knows consumers, not learners (DESIGN.md). This module is where the console script plugs
learners.online's Predictor (and its LSL outlets, `--lsl`) into the daemon: every `rhhi daq run` has one,
idle (τ̂ = 0 flagged ``no_model``, the robot controller still gets its heartbeat) until ``--model`` or
``model.load`` gives it a model, so the control socket can load, unload and re-enable a model at any time.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from daq.daemon import Daemon


class OnlinePrediction:
    """A daq.commands.acquisition.DaemonExtension: the --model flag and the daemon's Predictor."""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--model",
            metavar="FILE",
            help="a learner model file to predict with on-line (also `rhhi daq ctl model.load`)",
        )
        parser.add_argument(
            "--lsl",
            action="store_true",
            help="publish /interaction (q, q-dot, tau: 30 channels), each predictor's tau-hat and the session's "
            "events as Lab Streaming Layer streams for LabRecorder (also [outputs.lsl] enabled = true; needs "
            "the extra: pip install 'rhhi[lsl]')",
        )

    def prepare(self, daemon: Daemon, args: argparse.Namespace) -> None:
        from learners.online import install_predictor

        install_predictor(daemon, getattr(args, "model", None), lsl=bool(getattr(args, "lsl", False)))


class CalibrationProcedures:
    """hw_sim.measurement.Calibrator with the calibration package's own procedures, for `rhhi sim cohort`.

    hw_sim may not import `calibration` (DESIGN.md): the simulated cohort is calibrated by the same
    code as the lab — the gravity identification's static poses and least squares
    (calibration.gravity) and the stationary bias capture with its stillness check (calibration.bias).
    Stateless, so it can be handed to worker processes.
    """

    def gravity_poses(self):  # -> (K, 3, 3)
        import numpy as np

        from calibration.gravity import default_poses

        return np.stack([pose.rotation() for pose in default_poses()])

    def identify(self, wrenches, quats, sensors):  # -> daq.calibration_file.Calibration
        from calibration.gravity import identify_cuffs, measure_pose
        from daq.calibration_file import NO_CALIBRATION

        measurements = [measure_pose(w, q) for w, q in zip(wrenches, quats, strict=True)]
        calibration = NO_CALIBRATION
        for fit in identify_cuffs(measurements, sensors).values():
            calibration = fit.apply_to(calibration)
        return calibration

    def capture_bias(self, calibration, variation, wrenches, quats, sensors, rate_hz):
        from calibration.bias import stationary_bias
        from daq.processing import Compensation

        compensation = Compensation.from_calibration(calibration, sensors, biases=False)
        capture = stationary_bias(wrenches, quats, sensors, rate_hz, compensation)
        return capture.apply_to(calibration, variation), capture.bias
