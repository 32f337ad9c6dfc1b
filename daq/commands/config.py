"""`rhhi config init|show|check`: write a starting lab configuration, print or validate one."""

from __future__ import annotations

import argparse
import sys

from daq.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "config",
        help="write a starting lab configuration (init), show or check one",
        description=(
            "A lab configuration (TOML) describes the CAN bus, the three RFT80 sensors, the Xsens "
            "trackers and MVN stream, the subject, processing, recording, control socket, "
            "calibration file and prediction output. Start from `rhhi config init --out lab.toml`; "
            "every key is documented in docs/lab-config.md and in that file's comments."
        ),
    )
    sub = parser.add_subparsers(dest="config_command", metavar="ACTION")
    sub.required = True

    init = sub.add_parser(
        "init",
        help="write a commented starting configuration for a lab (every key, unit, default)",
        description=(
            "Write a commented lab configuration: every key with its unit and default, and for each "
            "value to check (CAN adapter, sensor IDs, serial ports, MVN address, subject) where to find "
            "it on the hardware. `rhhi config check` accepts it as written; edit the CHECK lines."
        ),
    )
    init.add_argument("--out", metavar="FILE", help="write it to FILE (default: print it)")
    init.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    init.set_defaults(func=_init)

    show = sub.add_parser(
        "show",
        help="print the effective configuration as TOML, defaults filled in, and the resolved CAN bus",
        description=(
            "Print the effective configuration of FILE (or of the embedded simulated-lab default) "
            "as TOML with every default filled in. Without a [can] table the bus python-can's own "
            "configuration resolves to (CAN_INTERFACE, ~/.canrc, can.ini) is printed as a comment. "
            "A wrong value ends with one line naming the file, the key and what was expected (exit 2)."
        ),
    )
    _file_arguments(show, required=False)
    show.add_argument(
        "--commented",
        action="store_true",
        help="print the embedded simulated-lab default itself, with its comments (no FILE)",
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
    _file_arguments(check, required=True)
    check.set_defaults(func=_check)


def _file_arguments(parser: argparse.ArgumentParser, required: bool) -> None:
    what = "lab configuration" if required else "lab configuration (default: the embedded simulated lab)"
    parser.add_argument("file", nargs="?", metavar="FILE", help=f"{what} (or --config FILE)")
    parser.add_argument("--config", metavar="FILE", dest="config_file", help=f"{what}, as for every other command")
    parser.set_defaults(file_required=required)


def _file(args: argparse.Namespace) -> str | None:
    if args.file is not None and args.config_file is not None and args.file != args.config_file:
        raise ConfigError(args.file, "<command line>", "one configuration file (FILE or --config FILE, not both)")
    path = args.file if args.file is not None else args.config_file
    if path is None and args.file_required:
        raise ConfigError("rhhi config check", "FILE", "a configuration file (FILE or --config FILE)")
    return path


def _init(args: argparse.Namespace) -> int:
    from pathlib import Path

    from daq.config import lab_template_text

    text = lab_template_text()
    if args.out is None:
        print(text, end="")
        return 0
    out = Path(args.out)
    if out.exists() and not args.force:
        raise ConfigError(
            str(out), "<file>", "a file that does not exist yet (--force overwrites it)", "an existing file"
        )
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(out), "<file>", "a writable path", exc.strerror or type(exc).__name__) from None
    print(f"wrote {out}: edit its CHECK lines, then `rhhi config check --config {out}`", file=sys.stderr)
    return 0


def _show(args: argparse.Namespace) -> int:
    from daq.can_bus import resolved_bus
    from daq.config import config_to_toml, default_config_text, load_config
    from daq.errors import DeviceError

    path = _file(args)
    if args.commented:
        if path is not None:
            raise ConfigError(path, "--commented", "no FILE (it prints the embedded default)")
        print(default_config_text(), end="")
        return 0
    config = load_config(path, require_devices=path is not None)
    print(config_to_toml(config), end="")
    if config.can.from_python_can:
        try:
            bus = resolved_bus(config)
        except DeviceError as exc:
            print(f"\n# [can]: none in the file; {exc}")
        else:
            shown = ", ".join(f"{k} = {v!r}" for k, v in bus.items())
            print(f"\n# [can]: none in the file; python-can's configuration resolves the bus to: {shown}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from daq.config import load_config

    load_config(_file(args), require_devices=True)
    print("ok")
    return 0
