"""The simulation: owns the state and the compiled integrator, drives observers.

Order of one run (``Simulation.run``):

1. resolve the schedule (time step, steps, sampling) and write ``run.json``;
2. fresh run: build the packing, set affine velocities ``u = U_inf(r)`` and zero
   spins, build the Verlet list, evaluate the forces at t = 0 (first accelerations
   and the t = 0 stress sample; no contact history is committed); resume: load
   the checkpoint and drop output written after it;
3. repeat until done: advance a compiled chunk of steps (no Python per step),
   append its stress samples, write a trajectory frame where one is due,
   checkpoint every ``checkpoint_interval`` wall seconds, show progress;
4. final checkpoint, ``run.json`` marked finished.
"""

from __future__ import annotations

import json
import math
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from rheodem import __version__
from rheodem.box import Box
from rheodem.config import load_config, repulsion_force
from rheodem.flow import Flow
from rheodem.forces.lubrication import coefficient_table
from rheodem.forces.pairs import (N_PARAMS, N_STATS, P_A1, P_ATT_CUT, P_EPS, P_F_CL, P_F_R, P_FRICTIONAL,
                                  P_GAMMA_N, P_H_IN, P_H_OUT, P_HAMAKER, P_KAPPA, P_KN, P_KT, P_MU_C,
                                  P_REACH, P_REP_CUT)
from rheodem.groups import derived_groups, json_safe, regime_warnings
from rheodem.integrators.inertial import N_SAMPLE_COLS, advance_inertial, evaluate, sample_row
from rheodem.integrators.overdamped import (A_DISP, A_DT_MAX, A_DT_MIN, A_GAP, A_HEUN, A_MAXITER, A_RTOL,
                                            A_STRAIN, N_ADAPT, N_DIAG, advance_overdamped)
from rheodem.neighbors import build_pairs
from rheodem.observers.progress import Progress
from rheodem.observers.stress_log import StressLog
from rheodem.observers.trajectory import TrajectoryWriter
from rheodem.packing import Packing, random_packing, read_configuration
from rheodem.state import State


class SimulationError(RuntimeError):
    """The run cannot start or went wrong."""


@dataclass(frozen=True)
class Schedule:
    """Time step and step counts of a run."""

    dt: float
    total_steps: int
    sample_every: int
    frame_every: int  # 0: no periodic frames
    steps_per_unit: float  # per unit strain (SS) or per cycle (OS)


def make_schedule(cfg: dict[str, Any], flow: Flow) -> Schedule:
    """Steps and sampling. OS shortens dt (never lengthens it) so that a cycle is a whole
    number of steps divisible by the samples and frames per cycle: phases line up."""
    dt = cfg["integrator"]["dt"]
    out = cfg["output"]
    if flow.is_oscillatory:
        samples = out["stress_samples_per_cycle"]
        frames = out["frames_per_cycle"]
        unit = math.lcm(samples, frames) if frames > 0 else samples
        n_cycle = unit * math.ceil(flow.period / (dt * unit) - 1e-9)
        dt_eff = flow.period / n_cycle
        total = int(round(cfg["flow"]["cycles"] * n_cycle))
        frame_every = n_cycle // frames if frames > 0 else n_cycle
        return Schedule(dt_eff, total, n_cycle // samples, frame_every, float(n_cycle))
    per_unit = 1.0 / (flow.amplitude * dt)
    total = int(round(cfg["flow"]["strain"] * per_unit))
    sample_every = max(1, int(round(per_unit / out["stress_samples_per_unit_strain"])))
    fpu = out["frames_per_unit_strain"]
    frame_every = max(1, int(round(per_unit / fpu))) if fpu > 0 else 0
    return Schedule(dt, total, sample_every, frame_every, per_unit)


@dataclass(frozen=True)
class TimeSchedule:
    """Times of an overdamped run (its steps adapt, so they are counted, not planned)."""

    t_end: float
    sample_dt: float
    frame_dt: float  # 0: no periodic frames
    unit_time: float  # time of a unit strain (SS) or of a cycle (OS)


def make_time_schedule(cfg: dict[str, Any], flow: Flow) -> TimeSchedule:
    out = cfg["output"]
    if flow.is_oscillatory:
        period = flow.period
        fpc = out["frames_per_cycle"]
        return TimeSchedule(cfg["flow"]["cycles"] * period, period / out["stress_samples_per_cycle"],
                            period / fpc if fpc > 0 else period, period)
    unit = 1.0 / flow.amplitude
    fpu = out["frames_per_unit_strain"]
    return TimeSchedule(cfg["flow"]["strain"] * unit, unit / out["stress_samples_per_unit_strain"],
                        unit / fpu if fpu > 0 else 0.0, unit)


def adaptive_parameters(cfg: dict[str, Any], ts: TimeSchedule) -> np.ndarray:
    """The overdamped kernel's step-control vector (layout ``A_*``)."""
    integ = cfg["integrator"]
    a = np.zeros(N_ADAPT)
    if integ["adaptive"]:
        a[A_DISP] = integ["max_displacement"]
        a[A_GAP] = integ["gap_fraction"]
        a[A_STRAIN] = integ["max_strain_step"]
        a[A_DT_MAX] = ts.sample_dt
        a[A_DT_MIN] = 1e-9 * ts.sample_dt
    else:  # fixed step: every bound off, dt_max = dt_min = dt
        a[A_DISP] = 1e300
        a[A_GAP] = 1e300
        a[A_STRAIN] = 1e300
        a[A_DT_MAX] = integ["dt"]
        a[A_DT_MIN] = integ["dt"]
    a[A_RTOL] = integ["cg_tolerance"]
    a[A_MAXITER] = integ["cg_max_iterations"]
    scheme = integ["scheme"]
    if scheme == "auto":
        scheme = "heun" if cfg["flow"]["type"] == "oscillatory" else "euler"
    a[A_HEUN] = 1.0 if scheme == "heun" else 0.0
    return a


def pair_parameters(cfg: dict[str, Any]) -> np.ndarray:
    """The kernels' parameter vector (layout ``rheodem.forces.pairs.P_*``)."""
    prm = np.zeros(N_PARAMS)
    lub, con = cfg["lubrication"], cfg["contact"]
    prm[P_H_IN] = lub["inner_cutoff"]
    prm[P_H_OUT] = lub["outer_cutoff"]
    prm[P_KN] = con["kn"]
    prm[P_KT] = con["kt"]
    prm[P_MU_C] = con["friction"]
    prm[P_F_CL] = con["critical_load"]
    prm[P_GAMMA_N] = con["normal_damping"]
    prm[P_FRICTIONAL] = 1.0 if (con["kt"] > 0 and con["friction"] > 0) else 0.0
    reach = lub["outer_cutoff"]
    if "repulsion" in cfg:
        prm[P_F_R] = repulsion_force(cfg)
        prm[P_KAPPA] = 1.0 / cfg["repulsion"]["debye_length"]
        prm[P_REP_CUT] = cfg["repulsion"]["cutoff"]
        reach = max(reach, cfg["repulsion"]["cutoff"])
    if "attraction" in cfg:
        prm[P_HAMAKER] = cfg["attraction"]["hamaker"]
        prm[P_EPS] = cfg["attraction"]["epsilon"]
        prm[P_ATT_CUT] = cfg["attraction"]["cutoff"]
        reach = max(reach, cfg["attraction"]["cutoff"])
    prm[P_REACH] = reach
    prm[P_A1] = 1.0
    return prm


class Simulation:
    """A run of one configuration into one directory.

    Args:
        cfg: resolved configuration (:func:`rheodem.config.resolve_config`).
        run_dir: output directory (created).
        config_path: where the configuration came from (recorded in run.json).
        quiet: no progress display.
    """

    def __init__(self, cfg: dict[str, Any], run_dir: str | Path, config_path: str | None = None,
                 quiet: bool = False):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.config_path = config_path
        self.quiet = quiet
        self.flow = Flow.from_config(cfg["flow"])
        self.overdamped = cfg["integrator"]["type"] == "overdamped"
        self.schedule = make_schedule(cfg, self.flow)
        self.times = make_time_schedule(cfg, self.flow)
        self.adapt = adaptive_parameters(cfg, self.times)
        self.diagnostics = np.zeros(N_DIAG)
        self.packing = self._packing()
        self.box: Box = self.packing.box
        radii = self.packing.radii
        self.radius = np.ascontiguousarray(radii, dtype=np.float64)
        self.species_radii, species = np.unique(np.round(radii, 12), return_inverse=True)
        self.species = species.astype(np.int64)
        rho = cfg["integrator"]["density"]
        mass = rho * (4.0 / 3.0) * np.pi * radii**3
        self.inv_mass = 1.0 / mass
        self.inv_inertia = 1.0 / (0.4 * mass * radii**2)
        self.coef = coefficient_table(self.species_radii)
        self.prm = pair_parameters(cfg)
        self.reach = float(self.prm[P_REACH])
        self.skin = float(cfg["neighbors"]["skin"])
        self.phi = self.packing.volume_fraction
        self.y0 = 0.5 * self.box.ly if cfg["flow"]["zero_velocity_plane"] == "center" else 0.0
        self.groups = derived_groups(cfg)
        self.warnings = regime_warnings(self.groups) + ([] if self.overdamped else self._stability_warnings())
        self.stokes_diag = np.empty((len(radii), 6))
        self.stokes_diag[:, :3] = (6.0 * np.pi * radii)[:, None]
        self.stokes_diag[:, 3:] = (8.0 * np.pi * radii**3)[:, None]
        self._check_box()
        self.state: State | None = None

    # ------------------------------------------------------------------ setup
    def _packing(self) -> Packing:
        sysc = self.cfg["system"]
        if sysc["configuration"]:
            return read_configuration(sysc["configuration"], sysc["configuration_axes"])
        return random_packing(sysc["n_particles"], sysc["volume_fraction"], sysc["size_ratio"],
                              sysc["large_volume_share"], sysc["seed"])

    def _check_box(self) -> None:
        r_list = 2.0 * self.radius.max() + self.reach + self.skin
        tilt = self.box.lx / (2.0 * self.box.ly)
        need = 2.0 * r_list * math.sqrt(1.0 + tilt * tilt)
        if min(self.box.lx, self.box.ly, self.box.lz) <= need:
            raise SimulationError(
                f"system: box edge {min(self.box.lx, self.box.ly, self.box.lz):.3g} must exceed {need:.3g} "
                f"(twice the neighbour-list radius {r_list:.3g} at the largest tilt): use more particles "
                "or a smaller [neighbors] skin")

    def _stability_warnings(self) -> list[str]:
        """Explicit-integration bound: dt below about m / (2 X_A(h_in)) of the stiffest pair."""
        h_in = self.cfg["lubrication"]["inner_cutoff"]
        worst = math.inf
        rho = self.cfg["integrator"]["density"]
        for a, ai in enumerate(self.species_radii):
            for b, aj in enumerate(self.species_radii):
                delta = 2.0 * h_in / (ai + aj)
                xa = self.coef[a, b, 0] / delta + self.coef[a, b, 1] * math.log(1.0 / delta)
                m_red = 1.0 / (1.0 / (rho * 4.0 / 3.0 * math.pi * ai**3) + 1.0 / (rho * 4.0 / 3.0 * math.pi * aj**3))
                worst = min(worst, m_red / xa)
        if self.schedule.dt > worst:
            return [f"[integrator] dt = {self.schedule.dt:.3g} exceeds the lubrication relaxation time "
                    f"~ m/(2 X_A(h_in)) = {worst:.3g}: the explicit scheme may be unstable"]
        return []

    def initial_state(self) -> tuple[State, np.ndarray]:
        """Affine velocities, zero spins, fresh list, forces at t = 0 (nothing committed)."""
        pos = self.packing.positions.copy()
        n = len(pos)
        vel = np.zeros((n, 3))
        rate0 = self.flow.rate(0.0)
        vel[:, 0] = rate0 * (pos[:, 1] - self.y0)
        omg = np.zeros((n, 3))
        pi, pj = build_pairs(pos, self.radius, self.box.lx, self.box.ly, self.box.lz, 0.0, self.reach + self.skin)
        st = State(step=0, position=pos, velocity=vel, omega=omg, acceleration=np.zeros((n, 3)),
                   angular_acceleration=np.zeros((n, 3)), unwrapped=pos.copy(), pair_i=pi, pair_j=pj,
                   xi=np.zeros((len(pi), 3)), frictional=np.zeros(len(pi), np.int8),
                   nonaffine=np.zeros((n, 3)))
        if self.overdamped:
            # warm start of the first solve: the undisturbed flow; first step: a small strain
            st.omega[:, 2] = -0.5 * rate0
            st.dt_next = min(self.adapt[A_DT_MAX], self.cfg["integrator"]["max_displacement"] / abs(rate0))
            if not self.cfg["integrator"]["adaptive"]:
                st.dt_next = self.cfg["integrator"]["dt"]
            return st, None  # the first solve (t = 0) gives the first sample
        if self.cfg["integrator"]["initial_velocities"] == "force_balanced":
            self._force_balanced_velocities(st)
        row = self._evaluate_now(st)
        return st, row

    def _force_balanced_velocities(self, st: State) -> None:
        """Set velocities and spins to the inertialess solution at t = 0 (one tight solve)."""
        from rheodem.integrators.overdamped import (N_GEO, active_pairs, block_preconditioner, pcg,
                                                    prepare_step, right_hand_side)
        P, n = len(st.pair_i), st.n
        geo = np.zeros((P, N_GEO))
        mode = np.zeros(P, np.int8)
        ft = np.zeros((P, 3))
        rate = self.flow.rate(0.0)
        b = self.box
        # dt -> 0: contact springs act only through their current forces
        prepare_step(st.position, self.radius, self.species, self.coef, st.pair_i, st.pair_j, st.xi,
                     st.frictional, b.lx, b.ly, b.lz, b.offset(0.0), 0.0, self.prm, geo, mode, ft)
        rhs = np.zeros((n, 6))
        right_hand_side(st.position, self.radius, st.pair_i, st.pair_j, geo, ft, self.prm, b.ly, rate, self.y0,
                        self.stokes_diag, rhs)
        inv = np.zeros((n, 6, 6))
        block_preconditioner(geo, st.pair_i, st.pair_j, self.stokes_diag, inv)
        U = np.concatenate([st.velocity, st.omega], axis=1)
        pcg(U, rhs, geo, active_pairs(geo, st.pair_i, st.pair_j), self.stokes_diag, inv, 1e-12, 100000)
        st.velocity[:] = U[:, :3]
        st.omega[:] = U[:, 3:]

    def _evaluate_now(self, st: State) -> np.ndarray:
        """Forces at the state's time without committing history; returns a stress row."""
        n = st.n
        force = np.zeros((n, 3))
        torque = np.zeros((n, 3))
        stress = np.zeros((6, 3, 3))
        stats = np.zeros(N_STATS)
        t = st.step * self.schedule.dt
        strain = self.flow.strain(t)
        rate = self.flow.rate(t)
        evaluate(st.position, st.velocity, st.omega, self.radius, self.species, self.coef, st.pair_i, st.pair_j,
                 st.xi, st.frictional, np.zeros_like(st.xi), np.zeros_like(st.frictional),
                 self.box.lx, self.box.ly, self.box.lz, self.box.offset(strain), rate, rate, self.schedule.dt,
                 self.y0, self.prm, force, torque, True, stress, stats)
        st.acceleration[:] = force * self.inv_mass[:, None]
        st.angular_acceleration[:] = torque * self.inv_inertia[:, None]
        row = np.zeros((1, N_SAMPLE_COLS))
        sample_row(row[0], st.step, t, strain, st.strain_total, rate, stress, stats, self.box.volume, self.phi)
        return row

    # ------------------------------------------------------------------ stepping
    def advance(self, st: State, n_steps: int, samples: np.ndarray) -> int:
        """Advance the state by ``n_steps`` in one compiled call; returns samples written."""
        f = self.flow
        res = advance_inertial(
            st.position, st.velocity, st.omega, st.acceleration, st.angular_acceleration, st.unwrapped,
            self.radius, self.species, self.inv_mass, self.inv_inertia, self.coef, self.prm,
            st.pair_i, st.pair_j, st.xi, st.frictional, st.nonaffine, st.max_nonaffine, st.strain_travel,
            st.strain_total, self.box.lx, self.box.ly, self.box.lz, self.y0, self.phi,
            f.code, f.amplitude, f.omega, self.schedule.dt, st.step, n_steps,
            self.schedule.sample_every, self.reach, self.skin, self.cfg["integrator"]["offset_lag"], samples)
        (st.pair_i, st.pair_j, st.xi, st.frictional, st.max_nonaffine, st.strain_travel,
         st.strain_total, n_samples, n_rebuilds) = res
        st.step += n_steps
        st.time = st.step * self.schedule.dt
        st.rebuilds += n_rebuilds
        return n_samples

    def advance_to(self, st: State, t_stop: float, max_steps: int, samples: np.ndarray,
                   final_sample: bool = False) -> int:
        """Overdamped: advance to time ``t_stop`` (at most ``max_steps`` steps) in one compiled call."""
        f = self.flow
        U = np.ascontiguousarray(np.concatenate([st.velocity, st.omega], axis=1))
        res = advance_overdamped(
            st.position, U, st.unwrapped, self.radius, self.species, self.coef, self.prm, self.adapt,
            self.stokes_diag, st.pair_i, st.pair_j, st.xi, st.frictional, st.nonaffine, st.max_nonaffine,
            st.strain_travel, st.strain_total, self.box.lx, self.box.ly, self.box.lz, self.y0, self.phi,
            f.code, f.amplitude, f.omega, st.time, st.dt_next, st.step, t_stop, max_steps,
            self.times.sample_dt, self.reach, self.skin, final_sample, samples, self.diagnostics)
        (st.pair_i, st.pair_j, st.xi, st.frictional, st.max_nonaffine, st.strain_travel, st.strain_total,
         st.time, st.dt_next, st.step, n_samples) = res
        st.velocity[:] = U[:, :3]
        st.omega[:] = U[:, 3:]
        return n_samples

    # ------------------------------------------------------------------ metadata
    def metadata(self, status: str, started: str, finished: str | None = None, error: str | None = None,
                 step: int = 0) -> dict[str, Any]:
        sched = self.schedule
        unit_key = "steps_per_cycle" if self.flow.is_oscillatory else "steps_per_unit_strain"
        counts = np.bincount(self.species)
        if self.overdamped:
            ts = self.times
            integ = {"type": "overdamped", "adaptive": self.cfg["integrator"]["adaptive"],
                     "t_end": ts.t_end, "sample_dt": ts.sample_dt,
                     ("time_per_cycle" if self.flow.is_oscillatory else "time_per_unit_strain"): ts.unit_time,
                     "zero_velocity_height": self.y0,
                     "steps": int(self.diagnostics[0]), "solves": int(self.diagnostics[1]),
                     "cg_iterations": int(self.diagnostics[2]), "max_cg_residual": float(self.diagnostics[3])}
            t_now = self.state.time if self.state is not None else 0.0
            progress = {"step": step, "t": t_now, "fraction": t_now / ts.t_end if ts.t_end else 1.0}
        else:
            integ = {"type": self.cfg["integrator"]["type"], "dt": sched.dt, unit_key: sched.steps_per_unit,
                     "total_steps": sched.total_steps, "zero_velocity_height": self.y0}
            progress = {"step": step, "t": step * sched.dt,
                        "fraction": step / sched.total_steps if sched.total_steps else 1.0}
        return {
            "rheodem_version": __version__,
            "status": status,
            "error": error,
            "config_path": self.config_path,
            "config": self.cfg,
            "seed": self.cfg["system"]["seed"],
            "groups": json_safe(self.groups),
            "system": {
                "n_particles": int(len(self.radius)),
                "box": [self.box.lx, self.box.ly, self.box.lz],
                "volume_fraction": self.phi,
                "radii_species": [float(r) for r in self.species_radii],
                "n_per_species": [int(c) for c in counts],
                "packing": self.packing.source,
            },
            "integrator": integ,
            "sampling": {"stress_every_steps": None if self.overdamped else sched.sample_every,
                         "stress_every_time": self.times.sample_dt,
                         "frame_every_steps": None if self.overdamped else sched.frame_every,
                         "frame_every_time": self.times.frame_dt,
                         "frames_at_cycle_starts": self.flow.is_oscillatory},
            "progress": progress,
            "started": started,
            "finished": finished,
            "warnings": self.warnings,
        }

    def _write_json(self, meta: dict[str, Any]) -> None:
        path = self.run_dir / "run.json"
        tmp = path.with_name("run.json.tmp")
        tmp.write_text(json.dumps(meta, indent=2, default=_json_default) + "\n")
        tmp.replace(path)

    # ------------------------------------------------------------------ run
    def run(self, resume: bool = False, stop_at_step: int | None = None) -> State:
        """Run (or resume) to the end; returns the final state.

        ``stop_at_step`` stops early at that step (after checkpointing), as a kill
        followed by ``--resume`` would; used to test exact restarts.
        """
        self.run_dir.mkdir(parents=True, exist_ok=True)
        ckpt = self.run_dir / "checkpoint.npz"
        started = _now()
        log = StressLog(self.run_dir)
        header = {k: v for k, v in self.metadata("running", started).items() if k not in ("progress", "status")}
        self._header_json = json.dumps(header, default=_json_default)
        traj = TrajectoryWriter(self.run_dir / "trajectory.gsd", self.box, self.radius, self.species, header)
        if resume:
            if not ckpt.exists():
                raise SimulationError(f"--resume: no checkpoint in {self.run_dir}")
            old = json.loads((self.run_dir / "run.json").read_text())
            if _canonical(old.get("config")) != _canonical(self.cfg):
                raise SimulationError(f"--resume: {self.run_dir} holds a run of a different configuration")
            started = old.get("started") or started
            st, _ = State.load(ckpt)
            log.open(resume_step=st.step)
            traj.open(resume_step=st.step)
        else:
            st, row0 = self.initial_state()
            log.open(resume_step=None)
            traj.open(resume_step=None)
            if row0 is not None:
                log.append(row0)
            self._frame(traj, st)
            st.save(ckpt, run_json=self._header_json)
        self.state = st
        self._write_json(self.metadata("running", started, step=st.step))
        sched = self.schedule
        if self.flow.is_oscillatory:
            prog = Progress(sched.total_steps, "cycle", 1.0 / sched.steps_per_unit, self.cfg["flow"]["cycles"],
                            quiet=self.quiet)
        else:
            prog = Progress(sched.total_steps, "strain", 1.0 / sched.steps_per_unit, self.cfg["flow"]["strain"],
                            quiet=self.quiet)
        for w in self.warnings:
            if not self.quiet:
                print(f"warning: {w}", flush=True)
        try:
            self._loop(st, log, traj, ckpt, prog, stop_at_step)
        except BaseException as exc:
            traj.close()
            msg = f"{type(exc).__name__}: {exc}"
            self._write_json(self.metadata("failed" if not isinstance(exc, KeyboardInterrupt) else "interrupted",
                                           started, error=msg, step=st.step))
            if not isinstance(exc, (SimulationError, KeyboardInterrupt)):
                (self.run_dir / "error.txt").write_text(traceback.format_exc())
            raise
        traj.close()
        st.save(ckpt, run_json=self._header_json)
        prog.finish(st.step, value=self._progress_value(st))
        done = self._done(st)
        self._write_json(self.metadata("finished" if done else "stopped", started,
                                       finished=_now() if done else None, step=st.step))
        return st

    def _done(self, st: State) -> bool:
        if self.overdamped:
            return st.time >= self.times.t_end * (1.0 - 1e-12)
        return st.step >= self.schedule.total_steps

    def _progress_value(self, st: State) -> float:
        if self.overdamped:
            return st.time / self.times.unit_time
        return st.step / self.schedule.steps_per_unit

    def _loop_overdamped(self, st: State, log: StressLog, traj: TrajectoryWriter, ckpt: Path, prog: Progress,
                         stop_at_step: int | None = None) -> None:
        ts = self.times
        chunk = 64
        last_ckpt = time.perf_counter()
        interval = self.cfg["output"]["checkpoint_interval"]
        eps = 1e-12 * ts.sample_dt
        while True:
            finished = st.time >= ts.t_end - eps
            if stop_at_step is not None and st.step >= stop_at_step:
                break
            t_stop = ts.t_end
            if ts.frame_dt > 0:
                k = np.floor(st.time / ts.frame_dt + 1e-9) + 1
                t_stop = min(t_stop, k * ts.frame_dt)
            max_steps = chunk if stop_at_step is None else min(chunk, stop_at_step - st.step)
            samples = np.zeros((max_steps + 2, N_SAMPLE_COLS))
            t0 = time.perf_counter()
            ns = self.advance_to(st, t_stop, max_steps, samples, final_sample=finished)
            dt_wall = time.perf_counter() - t0
            if not (np.isfinite(st.position).all() and np.isfinite(st.velocity).all()):
                raise SimulationError(f"the state became non-finite near t = {st.time:.6g}")
            log.append(samples[:ns])
            if finished:
                break
            at_frame = ts.frame_dt > 0 and abs(st.time / ts.frame_dt - round(st.time / ts.frame_dt)) < 1e-9
            if at_frame and st.time < ts.t_end - eps:
                self._frame(traj, st)
            now = time.perf_counter()
            if now - last_ckpt >= interval:
                st.save(ckpt, run_json=self._header_json)
                self._write_json(self.metadata("running", self._started_from_json(), step=st.step))
                last_ckpt = now
            prog.update(st.step, value=self._progress_value(st))
            if dt_wall > 0:
                chunk = int(min(max(chunk * min(4.0, 0.5 / dt_wall), 4), 1_000_000))
        if self._done(st):
            self._frame(traj, st)

    def _loop(self, st: State, log: StressLog, traj: TrajectoryWriter, ckpt: Path, prog: Progress,
              stop_at_step: int | None = None) -> None:
        if self.overdamped:
            return self._loop_overdamped(st, log, traj, ckpt, prog, stop_at_step)
        sched = self.schedule
        end = sched.total_steps if stop_at_step is None else min(stop_at_step, sched.total_steps)
        chunk = 256
        last_ckpt = time.perf_counter()
        interval = self.cfg["output"]["checkpoint_interval"]
        frame_every = sched.frame_every
        while st.step < end:
            target = min(end, st.step + chunk)
            if frame_every:
                next_frame = (st.step // frame_every + 1) * frame_every
                target = min(target, next_frame)
            n = target - st.step
            samples = np.zeros((n // sched.sample_every + 1, N_SAMPLE_COLS))
            t0 = time.perf_counter()
            ns = self.advance(st, n, samples)
            dt_wall = time.perf_counter() - t0
            if not (np.isfinite(st.position).all() and np.isfinite(st.velocity).all()):
                raise SimulationError(f"the state became non-finite near step {st.step} "
                                      f"(t = {st.step * sched.dt:.6g}): reduce [integrator] dt")
            log.append(samples[:ns])
            if (frame_every and st.step % frame_every == 0) or st.step == sched.total_steps:
                self._frame(traj, st)
            now = time.perf_counter()
            if now - last_ckpt >= interval:
                st.save(ckpt, run_json=self._header_json)
                self._write_json(self.metadata("running", self._started_from_json(), step=st.step))
                last_ckpt = now
            prog.update(st.step)
            # aim at chunks of about half a second of work
            if dt_wall > 0:
                chunk = int(min(max(chunk * min(4.0, 0.5 / dt_wall), 16), 1_000_000))

    def _started_from_json(self) -> str:
        try:
            return json.loads((self.run_dir / "run.json").read_text())["started"]
        except (OSError, KeyError, ValueError):
            return _now()

    def _frame(self, traj: TrajectoryWriter, st: State) -> None:
        t = st.time if self.overdamped else st.step * self.schedule.dt
        cycle = t / self.flow.period if self.flow.is_oscillatory else 0.0
        traj.write(st.step, st.position, st.velocity, st.omega, st.unwrapped, t, self.flow.strain(t),
                   st.strain_total, self.flow.rate(t), cycle)


def run_config_file(path: str | Path, out: str | Path, resume: bool = False, quiet: bool = False) -> Simulation:
    """Load, validate and run a TOML configuration; returns the finished simulation."""
    cfg = load_config(path)
    sim = Simulation(cfg, out, config_path=str(Path(path).resolve()), quiet=quiet)
    sim.run(resume=resume)
    return sim


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, float) and math.isinf(o):
        return "inf"
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _canonical(cfg: Any) -> str:
    return json.dumps(cfg, sort_keys=True, default=_json_default)
