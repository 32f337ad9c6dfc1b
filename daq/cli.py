"""`rhhi model`, `rhhi daq ...`, `rhhi recover` subcommands."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from daq.commands import acquisition, config, model, recover
from daq.commands.acquisition import DaemonExtension
from daq.errors import DaqError

USER_ERRORS: tuple[type[BaseException], ...] = (DaqError,)


def register(subparsers: argparse._SubParsersAction, daemon_extensions: Sequence[DaemonExtension] = ()) -> None:
    """Add daq's subcommands; `daemon_extensions` plug other rooms into `rhhi daq run` (see rhhi.cli)."""
    # each module's register() is cheap: the heavy imports are inside its handlers
    model.register(subparsers)
    config.register(subparsers)
    recover.register(subparsers)
    acquisition.register(subparsers, daemon_extensions)
