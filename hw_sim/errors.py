"""The one exception tree of `hw_sim`."""

from __future__ import annotations


class SimError(Exception):
    """Root of every error `hw_sim` raises on purpose (bad scenario parameters, ...)."""
