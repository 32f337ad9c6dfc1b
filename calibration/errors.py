"""The one exception tree of `calibration`."""

from __future__ import annotations


class CalibrationError(Exception):
    """Root of every error `calibration` raises on purpose."""


class CalibrationFileError(CalibrationError):
    """A calibration file that is malformed or out of date; the message names the field."""


class CaptureRefused(CalibrationError):
    """A capture that cannot be trusted: the wearer moved, a pose set is ill-conditioned, ..."""
