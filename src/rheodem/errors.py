"""Exceptions of the engine (configuration errors are :class:`rheodem.config.ConfigError`)."""

from __future__ import annotations


class SimulationError(RuntimeError):
    """The run cannot start, cannot resume, or went wrong (the message says what to do)."""
