"""The overdamped (inertialess, St -> 0) integrator: force balance on every particle at
every solve, one of three position updates (``[integrator] scheme``):

- ``"heun_events"`` (:mod:`.events`): Heun's predictor–corrector with the set of
  interacting pairs held fixed over each step, the crossings of the interaction cutoffs
  located inside the step and corrected, and the step set by an embedded local-error
  estimate; the default in oscillatory and steady shear and under imposed shear stress (the
  rate solved at both stages, LF_DEM's two-solve decomposition; segments and strain clocks as
  below);
- ``"heun"``, ``"euler"`` (:mod:`.heun`): rheodem 0.1's displacement-bounded steps; Euler is
  the default in rate-controlled reversal and sequence flows, and runs imposed shear stress
  too (the rate solved at every step, :mod:`.heun`).

Stress, reversal and sequence flows run segment by segment (:mod:`rheodem.protocol.schedule`): the
driver enters each segment (:meth:`OverdampedIntegrator.begin_segment`) where the previous one
ended; the kernel follows the segment's flow vector and clock.

The solver (operator, preconditioner, CG) is in :mod:`.solver`, the per-step assembly and
the contact update in :mod:`.assembly`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rheodem.config import dense_output_supported
from rheodem.integrators.base import Integrator
from rheodem.integrators.overdamped.control import (C_DISP, C_DT_MAX, C_DT_MIN, C_GAP, C_GAPTOL, C_HEUN,
                                                    C_LAND, C_MAXITER, C_RTOL, C_STRAIN, C_THREADS, C_TOL, N_CTL,
                                                    N_SEG, N_WORK, SEG_C0, SEG_CLOCK, SEG_END_SAMPLE, W_CROSSINGS,
                                                    W_ITERS, W_LAND_MISMATCH,
                                                    W_LAND_SOLVES, W_LANDINGS, W_REBUILDS, W_REJECTED, W_RESID,
                                                    W_RESOLVES, W_SOLVES, W_STEPS, W_VIOL)
from rheodem.integrators.overdamped.activity import InteractionRecord
from rheodem.integrators.overdamped.heun import advance_heun
from rheodem.integrators.samples import N_SAMPLE_COLS
from rheodem.protocol.schedule import CLOCK_STRAIN, Segment
from rheodem.model.forces.pairs import non_hydrodynamic_reach
from rheodem.model.state import State
from rheodem.sections import IntegratorSection

_WORK_NAMES = {W_STEPS: "steps", W_SOLVES: "solves", W_ITERS: "cg_iterations", W_RESID: "max_cg_residual",
               W_REBUILDS: "list_builds", W_VIOL: "coulomb_resolves", W_REJECTED: "rejected_steps",
               W_CROSSINGS: "cutoff_crossings", W_RESOLVES: "crossing_resolves"}
#: Counters of imposed stress on a strain clock (reported only for such runs).
_STRESS_WORK_NAMES = {W_LANDINGS: "landing_steps", W_LAND_SOLVES: "landing_resolves",
                      W_LAND_MISMATCH: "max_landing_step_mismatch"}
#: A strain-limited stress segment: the largest step is that of a sample strain at
#: eta_r = DT_MAX_VISCOSITY (the landing on the sample strains bounds it in practice).
DT_MAX_VISCOSITY = 1e4
#: Dense output: the longest step, in sample intervals. It bounds the linear interpolation
#: between two solves and the trapezoid error of the affine motion (which the error estimate,
#: on non-affine velocities, does not see: with 10 intervals two spheres out of range drifted
#: 9e-6 a per cycle from the affine path, with 2 intervals 4e-7); on the paper's OS case it
#: never binds (steps per cycle the same for 1, 2 and 10).
DENSE_MAX_SAMPLES = 2


def on_sample_grid(t_stop: float, c0: float, sample_dt: float) -> float:
    """``t_stop`` as the kernels compute their sample times, ``c0 + k sample_dt`` (``k sample_dt``
    when c0 = 0), when it is one of them to 1e-9 of a sample interval.

    The driver's stops (cycle starts ``k T``, units of strain) are on the sample grid, but the
    two products round differently: ``k T`` and ``(100 k) (T / 100)`` differ by an ulp for many
    k. The kernels land a step exactly on their own sample time and stop within 1e-12 sample
    intervals of ``t_stop``; at t ~ 1e5 (ω = 0.01) an ulp is larger than that, and the kernel
    ran on past the cycle start, so the cycle's activity row was merged with the next one's.
    """
    if not math.isfinite(t_stop) or sample_dt <= 0.0:
        return t_stop
    k = round((t_stop - c0) / sample_dt)
    if abs((t_stop - c0) - k * sample_dt) > 1e-9 * sample_dt:
        return t_stop
    return k * sample_dt if c0 == 0.0 else c0 + k * sample_dt


class OverdampedIntegrator(Integrator):
    """Inertialess dynamics: sparse SPD solves, adaptive steps (see the module docstring)."""

    kind = "overdamped"

    def __init__(self, cfg, system, flow, schedule):
        super().__init__(cfg, system, flow, schedule)
        integ = self.config.integrator
        self.scheme = integ.scheme
        self.work_counters = np.zeros(N_WORK)
        segs = schedule.segments
        self._segmented = schedule.segmented
        self._stressed = any(sg.flow.is_stress for sg in segs)
        mode = self.config.output.sample_times
        if mode == "auto":  # oscillatory shear only: in steady shear the samples force few steps
            mode = "interpolated" if schedule.oscillatory and dense_output_supported(
                self.kind, self.scheme, integ.adaptive, self.config.flow.type) else "exact"
        self.sample_times = mode
        self._ctls = [self._control(integ, sg) for sg in segs] if self._segmented else [self._control(integ)]
        self.ctl = self._ctls[0]
        # imposed stress: the two velocity parts of the solve (warm starts, exact restarts)
        n = system.n
        self.U0 = np.zeros((n, 6) if self._stressed else (0, 6))
        self.Uh = np.zeros((n, 6) if self._stressed else (0, 6))
        self._uh_ready = False
        rate0 = abs(flow.rate(0.0)) if not flow.is_stress else self._rate_estimate(segs[0])
        if integ.adaptive:
            self.dt_next = min(self.ctl[C_DT_MAX], integ.max_displacement / rate0) if rate0 > 0 \
                else self.ctl[C_DT_MAX]
        else:
            self.dt_next = integ.dt
        self.dt_cur = self.dt_next
        self.record = InteractionRecord(n, non_hydrodynamic_reach(system.prm))
        if self.scheme == "heun_events":
            from rheodem.integrators.overdamped.events import EventsScheme
            self._events = EventsScheme(system, self._stressed)
        else:
            self._events = None

    def _rate_estimate(self, seg: Segment) -> float:
        """|rate| guess of an imposed-stress segment: sigma / (mu_f (1 + 2.5 phi)), the rate of a
        suspension without pair stresses (an upper bound of the real one)."""
        return abs(seg.flow.amplitude) / (1.0 + 2.5 * self.system.phi)

    def _control(self, integ: IntegratorSection, seg: Segment | None = None) -> np.ndarray:
        """The kernels' step-control vector (layout ``C_*``) of the run or of one segment."""
        c = np.zeros(N_CTL)
        sdt = self.schedule.sample_dt if seg is None else seg.sample_step
        if seg is not None and seg.clock == CLOCK_STRAIN:  # sample_step is a strain: a time from the rate
            rate = self._rate_estimate(seg)
            sdt = seg.sample_step / rate if rate > 0 else seg.sample_step
        if integ.adaptive:
            c[C_DISP] = integ.max_displacement
            c[C_GAP] = integ.gap_fraction
            c[C_STRAIN] = integ.max_strain_step
            c[C_DT_MAX] = sdt if seg is None or seg.clock != CLOCK_STRAIN else DT_MAX_VISCOSITY * sdt
            c[C_DT_MIN] = 1e-9 * sdt
            c[C_TOL] = integ.error_tolerance
            c[C_GAPTOL] = integ.gap_tolerance
        else:  # fixed step: every bound off, dt_max = dt_min = dt
            c[C_DISP] = c[C_GAP] = c[C_STRAIN] = c[C_TOL] = c[C_GAPTOL] = 1e300
            c[C_DT_MAX] = c[C_DT_MIN] = integ.dt
        c[C_RTOL] = integ.cg_tolerance
        c[C_MAXITER] = integ.cg_max_iterations
        c[C_HEUN] = 0.0 if self.scheme == "euler" else 1.0
        c[C_THREADS] = self.threads
        if seg is None and self.sample_times == "interpolated":
            c[C_LAND] = self.schedule.unit_time
            if integ.adaptive:
                c[C_DT_MAX] = DENSE_MAX_SAMPLES * sdt
        return c

    def use_exact_samples(self) -> None:
        """Sample at exact times (every sample a landed step), as a run started without dense
        output did: a resumed run keeps the sampling its stress.csv was started with."""
        if self.sample_times != "exact":
            self.sample_times = "exact"
            self.ctl = self._control(self.config.integrator)
            self._ctls = [self.ctl]

    # ------------------------------------------------------------------ contract
    def start(self, state: State) -> np.ndarray:
        # warm start of the first solve: the undisturbed flow (affine velocities, spin -rate/2)
        state.omega[:, 2] = -0.5 * self.flow.rate(state.time)
        self._prepare_segment(state)
        return self._run(state, state.time, 0, initial=True)

    def begin_segment(self, state: State) -> np.ndarray:
        """The first solve of the segment the driver has just entered (``state.segment``,
        placed by :meth:`rheodem.protocol.schedule.Schedule.enter_segment`): its first sample."""
        self._prepare_segment(state)
        return self._run(state, self.schedule.clock(state), 0, initial=True)

    def _prepare_segment(self, state: State) -> None:
        """Warm starts of a segment under imposed stress: the unit-rate part starts from the
        undisturbed unit-rate flow the first time (then it carries over, as it does not depend
        on the stress), the rate-independent part from zero."""
        if not (self._segmented and self.schedule.segment(state).flow.is_stress) or self._uh_ready:
            return
        self.Uh[:] = 0.0
        self.Uh[:, 0] = state.position[:, 1] - self.system.y0
        self.Uh[:, 5] = -0.5
        self.U0[:] = 0.0
        self._uh_ready = True

    def advance(self, state: State, t_stop: float, max_steps: int) -> np.ndarray:
        return self._run(state, t_stop, max_steps, initial=False)

    def _run(self, state: State, t_stop: float, max_steps: int, initial: bool) -> np.ndarray:
        s, sch = self.system, self.schedule
        b = s.box
        U = np.ascontiguousarray(np.concatenate([state.velocity, state.omega], axis=1))
        if self._segmented:
            seg = sch.segment(state)
            ctl = self._ctls[state.segment]
            fp = sch.segment_flow(state).params()
            sample_dt, frame_dt = seg.sample_step, seg.frame_step
            t_end = state.segment_clock0 + seg.length
            clock = sch.clock(state)
            segv = np.zeros(N_SEG)
            segv[SEG_CLOCK] = float(seg.clock)
            segv[SEG_C0] = state.segment_clock0
            segv[SEG_END_SAMPLE] = 1.0
        else:
            ctl, fp = self.ctl, self.flow.params()
            sample_dt, frame_dt, t_end, clock = sch.sample_dt, sch.frame_dt, sch.t_end, state.time
            segv = np.zeros(N_SEG)
        t_stop = on_sample_grid(t_stop, segv[SEG_C0], sample_dt)
        # at most one sample per solve, and one per sample time up to the stop
        span = (min(t_stop, t_end) - clock) / sample_dt
        per_step = DENSE_MAX_SAMPLES + 1 if ctl[C_LAND] > 0.0 else 1
        samples = np.zeros((int(min(per_step * max_steps, max(span, 0.0) + 2.0)) + 2, N_SAMPLE_COLS))
        args = (state.position, U, state.unwrapped, s.radius, s.species, s.coef, s.prm, ctl, s.stokes_diag,
                state.pair_i, state.pair_j, state.xi, state.frictional, state.nonaffine, state.max_nonaffine,
                state.strain_travel, state.strain_total, b.lx, b.ly, b.lz, s.y0, s.phi, fp,
                state.time, self.dt_cur, self.dt_next, state.step, t_stop, max_steps, sample_dt,
                frame_dt, t_end, s.reach, s.skin, initial, samples, self.work_counters)
        if self._events is not None:
            res = self._events.advance(*args, segv, state.strain, state.rate, self.U0, self.Uh, record=self.record)
            strain, rate = res[12], res[13]
            res = res[:12]
        else:
            rec = self.record
            res = advance_heun(*args, segv, state.strain, state.rate, self.U0, self.Uh, rec.acc,
                               rec.sized(len(state.pair_i)), rec.seen_part)
            strain, rate, rec.seen_pair = res[12], res[13], res[14]
            res = res[:12]
        (state.pair_i, state.pair_j, state.xi, state.frictional, state.max_nonaffine, state.strain_travel,
         state.strain_total, state.time, self.dt_cur, self.dt_next, state.step, n_samples) = res
        state.strain, state.rate = float(strain), float(rate)
        state.velocity[:] = U[:, :3]
        state.omega[:] = U[:, 3:]
        state.rebuilds = int(self.work_counters[W_REBUILDS])
        return samples[:n_samples]

    def checkpoint(self) -> dict[str, np.ndarray]:
        out = {"dt_cur": np.asarray(self.dt_cur), "dt_next": np.asarray(self.dt_next),
               "work": self.work_counters.copy()}
        if self._stressed:
            out.update(U0=self.U0.copy(), Uh=self.Uh.copy(), uh_ready=np.asarray(self._uh_ready))
        if self._events is not None:
            out.update(self._events.checkpoint())
        out.update(self.record.checkpoint())
        return out

    def restore(self, fields: dict[str, np.ndarray]) -> None:
        self.dt_cur = float(fields["dt_cur"])
        self.dt_next = float(fields["dt_next"])
        w = np.asarray(fields["work"])
        self.work_counters[:] = 0.0
        self.work_counters[:w.size] = w[:N_WORK]  # a checkpoint of 0.2 has fewer counters
        if self._stressed:
            self.U0[:] = fields["U0"]
            self.Uh[:] = fields["Uh"]
            self._uh_ready = bool(fields["uh_ready"])
        if self._events is not None:
            self._events.restore(fields)
        self.record.restore(fields)

    def interactions(self) -> InteractionRecord:
        return self.record

    def work(self) -> dict[str, float]:
        names = dict(_WORK_NAMES)
        if self._stressed:
            names.update(_STRESS_WORK_NAMES)
        return {name: float(self.work_counters[k]) for k, name in names.items()}

    def metadata(self) -> dict[str, Any]:
        integ = self.config.integrator
        w = self.work()
        solves = max(w["solves"], 1.0)
        meta: dict[str, Any] = {"type": self.kind, "scheme": self.scheme, "adaptive": integ.adaptive,
                                "sample_times": self.sample_times,
                                "cg_tolerance": integ.cg_tolerance, **self.thread_metadata()}
        if integ.adaptive:
            keys = ("error_tolerance", "gap_fraction", "max_strain_step") if self.scheme == "heun_events" \
                else ("max_displacement", "gap_fraction", "max_strain_step")
            meta["step_control"] = {k: getattr(integ, k) for k in keys}
        else:
            meta["dt"] = integ.dt
        meta.update({k: (int(v) if k not in ("max_cg_residual", "max_landing_step_mismatch") else v)
                     for k, v in w.items()})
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
