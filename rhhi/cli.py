"""The one `rhhi` console script: each package contributes its subcommands from its own cli.py."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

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


def build_parser() -> tuple[argparse.ArgumentParser, tuple[type[BaseException], ...]]:
    parser = argparse.ArgumentParser(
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
        return int(func(args) or 0)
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
