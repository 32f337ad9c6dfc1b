"""Subcommand modules of `daq`, each with `register(subparsers)`; daq/cli.py lists them."""
