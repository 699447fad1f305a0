"""The overdamped (inertialess, St -> 0) integrator: force balance on every particle at
every solve, one of three position updates (``[integrator] scheme``):

- ``"heun_events"`` (:mod:`.events`): Heun's predictor–corrector with the set of
  interacting pairs held fixed over each step, the crossings of the interaction cutoffs
  located inside the step and corrected, and the step set by an embedded local-error
  estimate; the default in oscillatory shear;
- ``"heun"``, ``"euler"`` (:mod:`.heun`): rheodem 0.1's displacement-bounded steps.

The solver (operator, preconditioner, CG) is in :mod:`.solver`, the per-step assembly and
the contact update in :mod:`.assembly`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rheodem.integrators.base import Integrator
from rheodem.integrators.overdamped.heun import (C_DISP, C_DT_MAX, C_DT_MIN, C_GAP, C_HEUN, C_MAXITER, C_RTOL,
                                                 C_STRAIN, C_TOL, C_GAPTOL, N_CTL, N_WORK, W_CROSSINGS, W_ITERS, W_REBUILDS,
                                                 W_REJECTED, W_RESID, W_RESOLVES, W_SOLVES, W_STEPS, W_VIOL,
                                                 advance_heun)
from rheodem.integrators.samples import N_SAMPLE_COLS
from rheodem.state import State

_WORK_NAMES = {W_STEPS: "steps", W_SOLVES: "solves", W_ITERS: "cg_iterations", W_RESID: "max_cg_residual",
               W_REBUILDS: "list_builds", W_VIOL: "coulomb_resolves", W_REJECTED: "rejected_steps",
               W_CROSSINGS: "cutoff_crossings", W_RESOLVES: "crossing_resolves"}


class OverdampedIntegrator(Integrator):
    """Inertialess dynamics: sparse SPD solves, adaptive steps (see the module docstring)."""

    kind = "overdamped"

    def __init__(self, cfg, system, flow, schedule):
        super().__init__(cfg, system, flow, schedule)
        integ = cfg["integrator"]
        self.scheme = integ["scheme"]
        self.ctl = self._control(integ)
        self.work_counters = np.zeros(N_WORK)
        rate0 = abs(flow.rate(0.0))
        if integ["adaptive"]:
            self.dt_next = min(self.ctl[C_DT_MAX], integ["max_displacement"] / rate0) if rate0 > 0 \
                else self.ctl[C_DT_MAX]
        else:
            self.dt_next = integ["dt"]
        self.dt_cur = self.dt_next
        if self.scheme == "heun_events":
            from rheodem.integrators.overdamped.events import EventsScheme
            self._events = EventsScheme(system)
        else:
            self._events = None

    def _control(self, integ: dict[str, Any]) -> np.ndarray:
        """The kernels' step-control vector (layout ``C_*``)."""
        c = np.zeros(N_CTL)
        sdt = self.schedule.sample_dt
        if integ["adaptive"]:
            c[C_DISP] = integ["max_displacement"]
            c[C_GAP] = integ["gap_fraction"]
            c[C_STRAIN] = integ["max_strain_step"]
            c[C_DT_MAX] = sdt
            c[C_DT_MIN] = 1e-9 * sdt
            c[C_TOL] = integ["error_tolerance"]
            c[C_GAPTOL] = integ["gap_tolerance"]
        else:  # fixed step: every bound off, dt_max = dt_min = dt
            c[C_DISP] = c[C_GAP] = c[C_STRAIN] = c[C_TOL] = c[C_GAPTOL] = 1e300
            c[C_DT_MAX] = c[C_DT_MIN] = integ["dt"]
        c[C_RTOL] = integ["cg_tolerance"]
        c[C_MAXITER] = integ["cg_max_iterations"]
        c[C_HEUN] = 0.0 if self.scheme == "euler" else 1.0
        return c

    # ------------------------------------------------------------------ contract
    def start(self, state: State) -> np.ndarray:
        # warm start of the first solve: the undisturbed flow (affine velocities, spin -rate/2)
        state.omega[:, 2] = -0.5 * self.flow.rate(state.time)
        return self._run(state, state.time, 0, initial=True)

    def advance(self, state: State, t_stop: float, max_steps: int) -> np.ndarray:
        return self._run(state, t_stop, max_steps, initial=False)

    def _run(self, state: State, t_stop: float, max_steps: int, initial: bool) -> np.ndarray:
        s, sch = self.system, self.schedule
        b = s.box
        U = np.ascontiguousarray(np.concatenate([state.velocity, state.omega], axis=1))
        # at most one sample per solve, and one per sample time up to the stop
        span = (min(t_stop, sch.t_end) - state.time) / sch.sample_dt
        samples = np.zeros((int(min(max_steps, max(span, 0.0) + 2.0)) + 2, N_SAMPLE_COLS))
        args = (state.position, U, state.unwrapped, s.radius, s.species, s.coef, s.prm, self.ctl, s.stokes_diag,
                state.pair_i, state.pair_j, state.xi, state.frictional, state.nonaffine, state.max_nonaffine,
                state.strain_travel, state.strain_total, b.lx, b.ly, b.lz, s.y0, s.phi, self.flow.params(),
                state.time, self.dt_cur, self.dt_next, state.step, t_stop, max_steps, sch.sample_dt,
                sch.frame_dt, sch.t_end, s.reach, s.skin, initial, samples, self.work_counters)
        if self._events is not None:
            res = self._events.advance(*args)
        else:
            res = advance_heun(*args)
        (state.pair_i, state.pair_j, state.xi, state.frictional, state.max_nonaffine, state.strain_travel,
         state.strain_total, state.time, self.dt_cur, self.dt_next, state.step, n_samples) = res
        state.velocity[:] = U[:, :3]
        state.omega[:] = U[:, 3:]
        state.rebuilds = int(self.work_counters[W_REBUILDS])
        return samples[:n_samples]

    def checkpoint(self) -> dict[str, np.ndarray]:
        out = {"dt_cur": np.asarray(self.dt_cur), "dt_next": np.asarray(self.dt_next),
               "work": self.work_counters.copy()}
        if self._events is not None:
            out.update(self._events.checkpoint())
        return out

    def restore(self, fields: dict[str, np.ndarray]) -> None:
        self.dt_cur = float(fields["dt_cur"])
        self.dt_next = float(fields["dt_next"])
        self.work_counters[:] = fields["work"]
        if self._events is not None:
            self._events.restore(fields)

    def work(self) -> dict[str, float]:
        return {name: float(self.work_counters[k]) for k, name in _WORK_NAMES.items()}

    def metadata(self) -> dict[str, Any]:
        integ = self.cfg["integrator"]
        w = self.work()
        solves = max(w["solves"], 1.0)
        meta: dict[str, Any] = {"type": self.kind, "scheme": self.scheme, "adaptive": integ["adaptive"],
                                "cg_tolerance": integ["cg_tolerance"]}
        if integ["adaptive"]:
            keys = ("error_tolerance", "gap_fraction", "max_strain_step") if self.scheme == "heun_events" \
                else ("max_displacement", "gap_fraction", "max_strain_step")
            meta["step_control"] = {k: integ[k] for k in keys}
        else:
            meta["dt"] = integ["dt"]
        meta.update({k: (int(v) if k != "max_cg_residual" else v) for k, v in w.items()})
        meta["cg_iterations_per_solve"] = w["cg_iterations"] / solves
        meta["solves_per_step"] = w["solves"] / max(w["steps"], 1.0)
        return meta

    def warnings(self) -> list[str]:
        out = []
        if not math.isfinite(self.dt_next):
            out.append("the first overdamped step is undefined (zero rate at t = 0)")
        return out


def force_balanced_velocities(system, state: State, rate: float, strain: float, rtol: float = 1e-12) -> None:
    """Set ``state``'s velocities and spins to the inertialess solution at its time (one tight
    solve with the contact springs acting through their current forces only, dt -> 0); used to
    start an inertial run without the affine start-up transient."""
    from rheodem.integrators.overdamped.assembly import pair_scratch, prepare_step, right_hand_side
    from rheodem.integrators.overdamped.solver import active_pairs, block_preconditioner, pcg

    s, b = system, system.box
    n = state.n
    no_status = np.zeros(0, np.int8)
    geo, mode, ft, _, _, _ = pair_scratch(len(state.pair_i))
    prepare_step(state.position, s.radius, s.species, s.coef, state.pair_i, state.pair_j, state.xi,
                 state.frictional, b.lx, b.ly, b.lz, b.offset(strain), 0.0, s.prm, geo, mode, ft, no_status, False,
                 False)
    rhs = np.zeros((n, 6))
    right_hand_side(state.position, s.radius, state.pair_i, state.pair_j, geo, ft, s.prm, b.ly, rate, s.y0,
                    s.stokes_diag, rhs, no_status, False)
    inv = np.zeros((n, 6, 6))
    block_preconditioner(geo, state.pair_i, state.pair_j, s.stokes_diag, inv)
    U = np.concatenate([state.velocity, state.omega], axis=1)
    pcg(U, rhs, geo, active_pairs(geo, state.pair_i, state.pair_j), s.stokes_diag, inv, rtol, 100000)
    state.velocity[:] = U[:, :3]
    state.omega[:] = U[:, 3:]
