"""`rhhi calibrate ...` subcommands."""

from __future__ import annotations

import argparse

from calibration.errors import CalibrationError

USER_ERRORS: tuple[type[BaseException], ...] = (CalibrationError,)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate",
        help="stationary bias capture, cuff gravity identification, sensor set-up",
        description="Calibration before and during a session.",
    )
    parser.add_subparsers(dest="calibrate_command", metavar="STEP")
