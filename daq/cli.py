"""`rhhi model`, `rhhi daq ...`, `rhhi recover` subcommands."""

from __future__ import annotations

import argparse

from daq.errors import DaqError

USER_ERRORS: tuple[type[BaseException], ...] = (DaqError,)


def register(subparsers: argparse._SubParsersAction) -> None:
    del subparsers  # filled in by the body-model and daemon work
