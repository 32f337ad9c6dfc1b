"""`rhhi sim ...` subcommands."""

from __future__ import annotations

import argparse

from hw_sim.errors import SimError

USER_ERRORS: tuple[type[BaseException], ...] = (SimError,)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="simulated hardware and synthetic cohort",
        description="Simulated RFT80 / Xsens hardware and a synthetic therapist-patient cohort.",
    )
    parser.add_subparsers(dest="sim_command", metavar="ACTION")
