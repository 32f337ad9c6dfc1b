"""`rhhi model`, `rhhi daq ...`, `rhhi recover` subcommands."""

from __future__ import annotations

import argparse
import importlib

from daq.errors import DaqError

USER_ERRORS: tuple[type[BaseException], ...] = (DaqError,)

# Each module has register(subparsers) and keeps heavy imports inside its handlers.
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "daq.commands.model",
    "daq.commands.config",
    "daq.commands.recover",
    "daq.commands.daemon",
)


def register(subparsers: argparse._SubParsersAction) -> None:
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # not written yet
        module.register(subparsers)
