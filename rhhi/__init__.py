"""rhhi: record and learn therapist-patient physical interaction."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rhhi")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"
