"""`rhhi learners`, `rhhi train`, `rhhi evaluate` subcommands."""

from __future__ import annotations

import argparse

from learners.errors import LearnerError

USER_ERRORS: tuple[type[BaseException], ...] = (LearnerError,)


def register(subparsers: argparse._SubParsersAction) -> None:
    del subparsers  # filled in by the learners work
