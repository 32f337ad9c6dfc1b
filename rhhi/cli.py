"""The one `rhhi` console script: each package contributes its subcommands from its own cli.py."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from rhhi import __version__

# A registry that is data: the modules that contribute subcommands. Each has
# `register(subparsers, **wiring)` (cheap: no heavy imports at module level) and
# `USER_ERRORS`, the exception classes that mean "bad input" (exit status 2).
COMMAND_MODULES: tuple[str, ...] = (
    "daq.cli",
    "calibration.cli",
    "hw_sim.cli",
    "learners.cli",
    "learners.export",
    "rhhi.demo",
)


def _wiring(module: str) -> dict[str, object]:
    """What this package plugs into a room's commands from rooms it must not import (DESIGN.md)."""
    if module == "daq.cli":
        from rhhi.wiring import OnlinePrediction

        return {"daemon_extensions": (OnlinePrediction(),)}
    if module == "hw_sim.cli":
        from rhhi.wiring import CalibrationProcedures

        return {"calibrator": CalibrationProcedures()}
    return {}


# Packages of an optional extra -> the extra. A command that needs one says which extra to install.
EXTRAS: dict[str, str] = {
    "dtaidistance": "study",
    "pingouin": "study",
    "pandas": "study",
    "matplotlib": "study",
    "joblib": "study",
    "threadpoolctl": "study",
    "pylsl": "lsl",
    "distributed": "dask",
    "dask": "dask",
}


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit 2), not a usage block and then the line.

    Sub-parsers are of the same class (argparse makes them of their parent's), so every subcommand's.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> tuple[argparse.ArgumentParser, tuple[type[BaseException], ...]]:
    parser = OneLineParser(
        prog="rhhi",
        description=(
            "Robot-mediated human-human interaction: record a therapist guiding a patient "
            "(three RFT80 force/torque cuffs, Xsens), compute the therapist's joint torques on a "
            "10-DOF body model, and learn them with TP-GMM / LUT learner plugins."
        ),
    )
    parser.add_argument("--version", action="version", version=f"rhhi {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    user_errors: list[type[BaseException]] = []
    for name in COMMAND_MODULES:
        module = importlib.import_module(name)
        module.register(subparsers, **_wiring(name))
        user_errors.extend(getattr(module, "USER_ERRORS", ()))
    return parser, tuple(user_errors)


def main(argv: Sequence[str] | None = None) -> int:
    parser, user_errors = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        status = int(func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below, not at the interpreter's exit
        return status
    except user_errors as exc:
        print(f"rhhi: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        extra = EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        print(
            f"rhhi: error: {args.command} needs the optional extra {extra!r} ({exc.name} is not installed): "
            f"pip install 'rhhi[{extra}]'",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("rhhi: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `rhhi model ... | head`: the reader left; no traceback for that
        _silence_stdout()
        print("rhhi: error: the output pipe was closed before the output ended", file=sys.stderr)
        return 2


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's final flush does not raise again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout without a file descriptor (captured in tests)
        pass
