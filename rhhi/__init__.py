"""rhhi: record and learn therapist-patient physical interaction.

This package is the house's front door and its wiring: the one ``rhhi`` console script (``cli``: each
room contributes its subcommands), ``rhhi demo`` and the simulated-daemon harness it shares with
bench/, and ``wiring``, which plugs rooms that must not know each other together (on-line prediction
from learners into daq's daemon). It is the only package that may import every room.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rhhi")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"
