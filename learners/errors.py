"""The one exception tree of `learners`."""

from __future__ import annotations


class LearnerError(Exception):
    """Root of every error `learners` raises on purpose."""


class DemonstrationError(LearnerError):
    """Demonstrations or inputs with the wrong shape, NaNs, or none at all."""


class NotFittedError(LearnerError):
    """A learner was asked to reproduce or save before `fit`."""


class ModelFileError(LearnerError):
    """A model file that cannot be loaded: unknown learner, newer format, wrong array shape."""


class PluginError(LearnerError):
    """A learner plugin that cannot be found or created."""


class DatasetError(LearnerError):
    """Session files that cannot be turned into demonstrations."""
