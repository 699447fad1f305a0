"""Time integrators behind one contract (:class:`~rheodem.integrators.base.Integrator`).

- ``"inertial"`` -- :class:`~rheodem.integrators.inertial.InertialIntegrator`, the authors'
  modified velocity-Verlet with particle inertia;
- ``"overdamped"`` -- :class:`~rheodem.integrators.overdamped.OverdampedIntegrator`, the
  St -> 0 limit with one sparse SPD solve per stage.
"""

from __future__ import annotations

from typing import Any

from rheodem.integrators.base import Integrator
from rheodem.sections import Config, as_config


def integrator_class(cfg: Config | dict[str, Any]) -> type[Integrator]:
    """The integrator class of ``[integrator] type``."""
    kind = as_config(cfg).integrator.type
    if kind == "inertial":
        from rheodem.integrators.inertial import InertialIntegrator
        return InertialIntegrator
    if kind == "overdamped":
        from rheodem.integrators.overdamped import OverdampedIntegrator
        return OverdampedIntegrator
    raise ValueError(f"[integrator] type: unknown integrator {kind!r}")


__all__ = ["Integrator", "integrator_class"]
