"""The overdamped (St -> 0) integrator: :class:`OverdampedIntegrator` and its kernels.

- :mod:`.solver` -- resistance operator, block-Jacobi preconditioner, conjugate gradient;
- :mod:`.assembly` -- per-step geometry, resistances, contact modes, right-hand side,
  contact history and stresses after a solve;
- :mod:`.heun` -- the displacement-bounded Euler / Heun schemes (rheodem 0.1);
- :mod:`.events` -- Heun with the pair set held over each step, cutoff crossings
  located and corrected, local error control (``scheme = "heun_events"``);
- :mod:`.integrator` -- the :class:`~rheodem.integrators.base.Integrator` that drives them.
"""

from rheodem.integrators.overdamped.integrator import OverdampedIntegrator

__all__ = ["OverdampedIntegrator"]
