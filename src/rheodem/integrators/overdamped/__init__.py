"""The overdamped (St -> 0) integrator: :class:`OverdampedIntegrator` and its kernels.

- :mod:`.solver` -- resistance operator, block-Jacobi preconditioner, conjugate gradient;
- :mod:`.assembly` -- per-step geometry, resistances, contact modes, right-hand side,
  contact history and stresses after a solve;
  (and :func:`~.assembly.coulomb_switch`, sticking to sliding);
- :mod:`.control` -- the layouts the kernels share (step control, work counters, segment)
  and the landing of steps on sample, frame and end times;
- :mod:`.heun` -- the displacement-bounded Euler / Heun schemes (rheodem 0.1), Euler also
  under imposed shear stress;
- :mod:`.imposed_stress` -- the stress-controlled solve (two solves, rate from the target);
- :mod:`.events` (+ :mod:`.crossings`) -- Heun with the pair set held over each step, cutoff
  crossings located and corrected, local error control (``scheme = "heun_events"``);
- :mod:`.integrator` -- the :class:`~rheodem.integrators.base.Integrator` that drives them.
"""

from rheodem.integrators.overdamped.integrator import OverdampedIntegrator

__all__ = ["OverdampedIntegrator"]
