"""`rhhi recover IN OUT`: rewrite a truncated session file (recorder killed) into a valid MCAP file."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "recover",
        help="rewrite a truncated session MCAP file into a valid one",
        description=(
            "Rewrite a session file whose recorder was killed (no summary or footer, maybe a torn "
            "last chunk) into a valid MCAP file holding every complete chunk, its metadata and "
            "attachments. The input is only read. Prints what was kept and dropped."
        ),
    )
    parser.add_argument("input", metavar="IN", help="the damaged .mcap session file")
    parser.add_argument("output", metavar="OUT", help="the repaired file to write (must differ from IN)")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from daq.output import check_output
    from daq.recording import recover

    check_output(args.output, force=args.force)  # before reading the whole input
    report = recover(args.input, args.output, force=args.force)
    print(
        f"{args.output}: kept {report['messages']} messages in {report['chunks']} chunks; "
        f"dropped {report['chunks_dropped']} corrupt chunks and {report['bytes_dropped']} trailing bytes"
    )
    return 0
