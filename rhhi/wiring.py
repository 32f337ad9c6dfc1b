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
