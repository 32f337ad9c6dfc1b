"""`rhhi config show [FILE]` and `rhhi config check FILE`: print or validate a lab configuration."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "config",
        help="show or check a lab configuration file",
        description=(
            "A lab configuration (TOML) describes the CAN bus, the three RFT80 sensors, the Xsens "
            "trackers and MVN stream, the subject, processing, recording, control socket, "
            "calibration file and prediction output. Every key is documented in docs/lab-config.md "
            "and in the commented embedded default (`rhhi config show --commented`)."
        ),
    )
    sub = parser.add_subparsers(dest="config_command", metavar="ACTION")
    sub.required = True

    show = sub.add_parser(
        "show",
        help="print the effective configuration as TOML, defaults filled in",
        description=(
            "Print the effective configuration of FILE (or of the embedded simulated-lab default) "
            "as TOML with every default filled in. A wrong value ends with one line naming the "
            "file, the key and what was expected (exit status 2)."
        ),
    )
    show.add_argument("file", nargs="?", metavar="FILE", help="lab configuration (default: embedded)")
    show.add_argument(
        "--commented",
        action="store_true",
        help="print the embedded default file itself, with its comments (FILE must be absent)",
    )
    show.set_defaults(func=_show)

    check = sub.add_parser(
        "check",
        help="validate a configuration file: 'ok' (exit 0) or one error line (exit 2)",
        description=(
            "Validate FILE. Prints 'ok' and exits 0, or prints one line "
            "'FILE: KEY: expected ..., got ...' to stderr and exits 2."
        ),
    )
    check.add_argument("file", metavar="FILE", help="lab configuration to check")
    check.set_defaults(func=_check)


def _show(args: argparse.Namespace) -> int:
    from daq.config import config_to_toml, default_config_text, load_config
    from daq.errors import ConfigError

    if args.commented:
        if args.file is not None:
            raise ConfigError(args.file, "--commented", "no FILE (it prints the embedded default)")
        print(default_config_text(), end="")
        return 0
    print(config_to_toml(load_config(args.file)), end="")
    return 0


def _check(args: argparse.Namespace) -> int:
    from daq.config import load_config

    load_config(args.file)
    print("ok")
    return 0
