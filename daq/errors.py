"""The one exception tree of `daq`: every message names the file/field/frame and what was expected."""

from __future__ import annotations


class DaqError(Exception):
    """Root of every error `daq` raises on purpose."""


class ConfigError(DaqError):
    """A lab configuration file (or value) is wrong.

    `str(err)` is one line: ``FILE: KEY: expected ..., got ...``.
    """

    def __init__(self, source: str, key: str, expected: str, got: object = None) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        self.got = got
        got_text = "" if got is None else f", got {got!r}"
        super().__init__(f"{source}: {key}: expected {expected}{got_text}")


class BodyModelError(DaqError):
    """Bad input to the body model (shape, non-finite value, unknown frame)."""


class ProtocolError(DaqError):
    """Bytes from a device that do not follow its protocol."""


class CanFrameError(ProtocolError):
    """An RFT80 CAN frame that cannot be decoded (wrong DLC, wrong command byte, ...)."""


class XbusFormatError(ProtocolError):
    """An Xbus message or MTData2 payload that cannot be decoded."""


class MvnFormatError(ProtocolError):
    """An MVN network-streaming datagram that cannot be decoded."""


class DeviceError(DaqError):
    """A device did not behave: no answer, an error reply, a port that vanished."""


class DeviceTimeout(DeviceError):
    """A device did not answer a request within its timeout."""


class RecordingError(DaqError):
    """A session file cannot be written or read."""


class ControlError(DaqError):
    """A control-socket request is malformed, unknown or out of order."""


class CalibrationDataError(DaqError):
    """Calibration values that cannot be right: wrong shape, out of range, not a rotation."""


class CalibrationFileError(CalibrationDataError):
    """A calibration file that is malformed or out of date; the message names the field."""


class PredictionError(DaqError):
    """On-line prediction cannot start: a model file that does not load, task frames of the wrong shape."""


class OutputError(DaqError):
    """An output file that would overwrite one without --force, or that cannot be written (daq.output)."""
