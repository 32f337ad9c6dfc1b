"""The one exception tree of `calibration` (the file format's errors live with the format, in daq.errors)."""

from __future__ import annotations

from daq.errors import CalibrationDataError, CalibrationFileError

__all__ = ["CalibrationError", "CaptureRefused", "CalibrationDataError", "CalibrationFileError"]


class CalibrationError(Exception):
    """Root of every error the calibration procedures raise on purpose."""


class CaptureRefused(CalibrationError):
    """A capture that cannot be trusted: the wearer moved, a pose set is ill-conditioned, ..."""
