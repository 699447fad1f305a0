"""Base class of the analysis compute objects (the freud pattern).

Settings go to the constructor; ``compute(...)`` fills the results and returns
``self``; results are properties decorated with :func:`computed_property`, which
raise :class:`AttributeError` until ``compute`` has run.
"""

from __future__ import annotations

import functools
from typing import Any, Callable


class Compute:
    """Base of the analysis objects: tracks whether :meth:`compute` has run."""

    _called_compute: bool = False

    def _mark_computed(self) -> None:
        self._called_compute = True

    @property
    def computed(self) -> bool:
        """True once ``compute`` has been called."""
        return self._called_compute

    def _settings(self) -> dict[str, Any]:  # overridden: constructor arguments
        return {}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._settings().items())
        return f"{type(self).__name__}({args})"


def computed_property(func: Callable[[Any], Any]) -> property:
    """A read-only property that raises ``AttributeError`` before ``compute``."""

    @functools.wraps(func)
    def getter(self):
        if not self._called_compute:
            raise AttributeError(f"{type(self).__name__}.{func.__name__}: call compute() first")
        return func(self)

    return property(getter)
