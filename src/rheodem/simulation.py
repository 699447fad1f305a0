"""The driver: one loop for every integrator.

A :class:`Simulation` owns the run: its state, its integrator (a plug-in behind
:class:`rheodem.integrators.base.Integrator`), the outputs, checkpoints, progress and the
decision to stop. Order of one run (:meth:`Simulation.run`):

1. check that the run directory is writable and take its lock (:mod:`rheodem.storage.runlock`:
   refused while a live process holds it, taken over when its holder is gone); a fresh
   run builds the initial state (packing, affine velocities, zero spins, Verlet list) and
   calls ``integrator.start`` (the t = 0 sample), writes the first frame and a checkpoint;
   a resumed run, before any work, loads the newest usable checkpoint generation
   (:mod:`rheodem.storage.checkpoint`) and cuts the appended outputs back to it
   (:func:`rheodem.storage.integrity.repair_outputs`), refusing damage before it with a message
   naming the file and what to do; then ``run.json``;
2. repeat until the end: the next stop is the earliest of the end (of the current segment),
   the next frame and (when ``until_steady``) the next cycle or unit of strain;
   ``integrator.advance`` runs one compiled chunk towards it within a work budget sized to
   about half a second; when a segment of a stress, reversal or sequence protocol has ended,
   the next one is entered where it ended (``Schedule.enter_segment``,
   ``integrator.begin_segment``: its first sample, at the same time as the last one of the
   segment before) in the same iteration, so a checkpoint never falls between the two; its
   stress samples go to the log (with the segment index as a last column for protocols) and
   the steady-state monitor; a frame is written when its time (or strain) is reached and at
   every segment start; the steady test runs at each cycle (unit of strain); a checkpoint every
   ``checkpoint_interval`` wall seconds (after checking that the lock is still ours);
   progress to the callbacks; a stop request (signal, callback) ends the loop after the
   chunk;
3. final checkpoint, ``run.json`` with the status and why the run stopped (the signal,
   step and time of an interruption), lock released.

Output that cannot be written (disk full, read-only, permissions) raises
:class:`rheodem.storage.safeio.OutputError` naming the file; ``run.json`` then says ``"failed"``
with ``"resumable": true`` (when it can still be written) and the run resumes from its last
checkpoint. A lock taken over by another process (:class:`RunLockLost`) stops the run
without writing anything more.

The driver has no branch on the kind of integrator: times come from the
:class:`~rheodem.protocol.schedule.Schedule` (rounded by ``Integrator.quantize``), state from
:class:`~rheodem.model.state.State`, and everything scheme-specific from the integrator.

(Over 500 lines: one concern, the life of a run -- start or resume, the loop, its outputs,
checkpoints and the decision to stop -- kept in one place so that the order of writes, on
which exact restarts and crash safety rest, can be read top to bottom.)
"""

from __future__ import annotations

import json
import math
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from rheodem import __version__
from rheodem.storage.checkpoint import CheckpointError, CheckpointMissing, CheckpointStore, canonical_config_json
from rheodem.config import as_recorded, load_config, resolve_config
from rheodem.sections import as_config
from rheodem.errors import SimulationError
from rheodem.protocol.flow import Flow
from rheodem.protocol.groups import derived_groups, json_safe, regime_warnings
from rheodem.integrators import integrator_class
from rheodem.storage.integrity import OutputDamageError, repair_outputs
from rheodem.observers.progress import ProgressPrinter, ProgressReport, ProgressTimer
from rheodem.observers.steady import SteadyStateMonitor
from rheodem.observers.strobe import StroboscopicRecorder
from rheodem.observers.stress_log import DENSE_FLAG_COLUMN, TENSOR_COLUMNS, StressLog
from rheodem.observers.trajectory import TrajectoryWriter
from rheodem.storage.runlock import RunLock
from rheodem.storage.safeio import OutputError, atomic_write_text, check_writable
from rheodem.protocol.schedule import TIME_EPS, Schedule, make_schedule
from rheodem.model.state import State
from rheodem.model.packing import describe_axes
from rheodem.model.system import System, configuration_axes

__all__ = ["Simulation", "SimulationError", "RunLockLost", "run_config_file"]

#: Wall seconds of work aimed at per compiled chunk (a stop request waits at most ~2x this).
CHUNK_SECONDS = 0.5
#: Keys of run.json that change while a run goes on (not part of the header stored with
#: the trajectory's first frame and the checkpoints).
_VOLATILE_KEYS = ("progress", "status", "stop", "checkpoint", "resumable", "resumes", "lock_takeover")


class _Unrecorded(SimulationError):
    """A resume refused without touching run.json (another configuration, nothing to resume)."""


class RunLockLost(SimulationError):
    """The run directory's lock was taken over (or removed) while this run held it.

    The run stops at once without writing anything more: another process owns the
    directory now (it resumes from the last checkpoint)."""


class Simulation:
    """A run of one configuration into one directory.

    Args:
        config: resolved configuration (:func:`rheodem.config.resolve_config`), a raw dict
            of TOML tables (resolved here), or the path of a TOML file.
        run_dir: output directory (created).
        config_path: where the configuration came from (recorded in run.json).
        quiet: no progress display on stderr.

    Example::

        sim = Simulation("examples/quick.toml", "runs/quick")
        sim.run(progress=lambda r: print(f"{r.value:.1f} {r.label}"))
    """

    def __init__(self, config: dict[str, Any] | str | Path, run_dir: str | Path, config_path: str | None = None,
                 quiet: bool = False):
        if isinstance(config, (str, Path)):
            config_path = config_path or str(Path(config).resolve())
            cfg = load_config(config)
        elif _is_resolved(config):
            cfg = config
        else:
            cfg = resolve_config(config)
        self.cfg = cfg  # the resolved dict (run.json, checkpoints)
        self.config = as_config(cfg)  # its typed sections (what the driver reads)
        self.run_dir = Path(run_dir)
        self.config_path = config_path
        self.quiet = quiet
        self.flow = Flow.from_config(cfg=self.config)
        self.system = System.from_config(self.config)
        cls = integrator_class(cfg)
        self.schedule: Schedule = cls.quantize(cfg, make_schedule(self.config, self.flow))
        self.integrator = cls(cfg, self.system, self.flow, self.schedule)
        self.groups = derived_groups(self.config)
        self.warnings = regime_warnings(self.groups) + self.integrator.warnings() + self._axes_warnings()
        self.state: State | None = None
        self.monitor = self._new_monitor()
        self.stop_reason: str | None = None
        self._strobe: StroboscopicRecorder | None = None
        self._absorbing_row: dict[str, float] | None = None
        self._config_json = canonical_config_json(json.dumps(cfg, default=_json_default))
        self._started = _now()

    def _axes_description(self) -> str | None:
        """The axis mapping applied to a configuration file, as run.json records it (None
        without a file)."""
        if not self.config.system.configuration:
            return None
        axes, given = configuration_axes(self.config)
        return describe_axes(axes) + ("" if given else " (not given: the default)")

    def _axes_warnings(self) -> list[str]:
        if not self.config.system.configuration:
            return []
        axes, given = configuration_axes(self.config)
        if given:
            return []
        return [f"[system] configuration_axes not given: the file's axes were mapped as {describe_axes(axes)}; "
                'set "hlgd", "lfdem" (flow x, gradient z) or a permutation to say how the file is oriented']

    def _new_monitor(self) -> SteadyStateMonitor:
        f = self.config.flow
        return SteadyStateMonitor(self.schedule, f.strain_amplitude, f.angular_frequency,
                                  self.config.analysis.window, floor=1.0 + 2.5 * self.system.phi)

    @property
    def strobing(self) -> bool:
        """An oscillatory run keeps the stroboscopic record (strobe.gsd, activity.csv)."""
        return self.schedule.oscillatory and not self.schedule.segmented

    def _new_strobe(self) -> StroboscopicRecorder | None:
        if not self.strobing:
            return None
        c = self.config
        return StroboscopicRecorder(self.run_dir, self.system, c.flow.strain_amplitude, c.analysis.activity_threshold,
                                    c.lubrication.outer_cutoff)

    # ------------------------------------------------------------------ metadata
    @property
    def until_steady(self) -> bool:
        return bool(self.config.flow.until_steady)

    def metadata(self, status: str, finished: str | None = None, error: str | None = None) -> dict[str, Any]:
        """The content of run.json."""
        sch, s = self.schedule, self.system
        st = self.state
        t_now = st.time if st is not None else 0.0
        unit = "cycle" if sch.oscillatory else "strain"
        counts = np.bincount(s.species)
        if sch.segmented:
            schedule = {"segments": [seg.describe() for seg in sch.segments], "frames_at_segment_starts": True,
                        "progress_unit": sch.progress_label}
            done = sch.progress_of(st) if st is not None else 0.0
            progress = {"step": st.step if st is not None else 0, "t": t_now,
                        "fraction": done / sch.progress_end if sch.progress_end else 1.0,
                        "segment": st.segment if st is not None else 0,
                        "strain": st.strain_total if st is not None else 0.0}
            if sch.progress_label == "segment":
                progress["segments"] = done
        else:
            schedule = {"t_end": sch.t_end, "sample_dt": sch.sample_dt, "frame_dt": sch.frame_dt,
                        ("time_per_cycle" if sch.oscillatory else "time_per_unit_strain"): sch.unit_time,
                        "frames_at_cycle_starts": sch.oscillatory}
            progress = {"step": st.step if st is not None else 0, "t": t_now,
                        "fraction": t_now / sch.t_end if sch.t_end else 1.0,
                        unit + ("s" if sch.oscillatory else ""): sch.progress(t_now)}
        return {
            "rheodem_version": __version__,
            "status": status,
            "error": error,
            "config_path": self.config_path,
            "config": self.cfg,
            "seed": self.config.system.seed,
            "groups": json_safe(self.groups),
            "system": {
                "n_particles": s.n,
                "box": [s.box.lx, s.box.ly, s.box.lz],
                "volume_fraction": s.phi,
                "radii_species": [float(r) for r in s.species_radii],
                "n_per_species": [int(c) for c in counts],
                "packing": s.packing.source,
                "configuration_axes": self._axes_description(),
                "zero_velocity_height": s.y0,
            },
            "integrator": self.integrator.metadata(),
            "schedule": schedule,
            "progress": progress,
            "stop": self._stop_record(status),
            "checkpoint": getattr(self, "_last_checkpoint", None),
            "resumable": self._resumable(status),
            "resumes": getattr(self, "_resumes", []),
            "lock_takeover": getattr(self, "_lock_takeover", None),
            "started": self._started,
            "finished": finished,
            "warnings": self.warnings,
        }

    def _stop_record(self, status: str | None = None) -> dict[str, Any] | None:
        """Why the run stopped: ``reason`` ``"steady"``, ``"absorbing"``, ``"cap"`` or ``"end"``
        (finished; a steady stop with the slow-drift verdict in ``drift``: drift per cycle or
        unit strain, its error, bound and the lower bound on the relaxation time it implies;
        an absorbing stop with the cycle's activity row in ``activity``);
        ``"signal"`` (with ``signal``), ``"request"`` (with ``request``, the stop callback's
        text) or ``"stop_at_step"`` (interrupted / stopped); then ``step``, ``t``, the cycle
        or strain reached, ``until_steady`` and ``window``."""
        if self.state is None:
            return None
        interruption = getattr(self, "_interruption", None)
        if status in ("interrupted", "stopped") and interruption is not None:
            rec = dict(interruption)
        elif self.stop_reason is not None and status != "failed":
            rec = {"reason": self.stop_reason}
        else:
            return None
        sch = self.schedule
        key = "cycle" if sch.oscillatory else ("strain" if not sch.segmented else sch.progress_label)
        rec.update({"step": int(self.state.step), "t": float(self.state.time),
                    key: sch.progress_of(self.state),
                    "until_steady": self.until_steady, "window": self.config.analysis.window})
        if rec.get("reason") == "steady" and self.monitor.verdict is not None:
            rec["drift"] = self.monitor.verdict
        if rec.get("reason") == "absorbing":
            rec["activity"] = self._absorbing_row
        return rec

    def _resumable(self, status: str) -> bool:
        """``--resume`` can continue the run: it has a checkpoint and did not finish or fail
        for a reason a resume would meet again (output errors are resumable)."""
        if getattr(self, "_last_checkpoint", None) is None:
            return False
        if status == "failed":
            return bool(getattr(self, "_failure_resumable", False))
        return status != "finished"

    def _write_json(self, meta: dict[str, Any]) -> None:
        """Replace run.json atomically (temporary file, fsync, rename).

        Raises:
            OutputError: it cannot be written (the old run.json stays).
        """
        atomic_write_text(self.run_dir / "run.json", json.dumps(meta, indent=2, default=_json_default) + "\n")

    def _write_json_quietly(self, meta: dict[str, Any]) -> None:
        """:meth:`_write_json` on an error path: a failure to write is reported, not raised."""
        try:
            self._write_json(meta)
        except Exception as exc:  # noqa: BLE001 -- best effort: the original error is what counts
            self._warn(f"could not record the status {meta.get('status')!r} in {self.run_dir / 'run.json'} "
                       f"({getattr(exc, 'reason', exc)})")

    def _warn(self, msg: str) -> None:
        """A warning about the run directory (resume repairs, lock take-over): always shown, on stderr."""
        print(f"warning: {msg}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ checkpoint
    def _save_checkpoint(self, store: CheckpointStore) -> None:
        """A new checkpoint generation of the current state, recording how many stress rows
        and frames the outputs hold (checked on resume); refused if the lock is lost."""
        self._check_lock(heartbeat=True)
        self._log.sync()  # every row the checkpoint counts is on disk before it
        st = self.state
        arrays = {f"state.{k}": v for k, v in st.to_arrays().items()}
        arrays.update({f"integrator.{k}": v for k, v in self.integrator.checkpoint().items()})
        arrays.update({f"monitor.{k}": v for k, v in self.monitor.checkpoint().items()})
        rows, frames = self._log.rows, self._traj.frames
        meta = {"step": st.step, "time": st.time, "rows": rows, "frames": frames,
                "stop_reason": self.stop_reason, "header": self._header}
        if self._strobe is not None:
            arrays.update({f"strobe.{k}": v for k, v in self._strobe.checkpoint().items()})
            meta.update(strobe_rows=self._strobe.rows, strobe_frames=self._strobe.frames,
                        absorbing_row=self._absorbing_row)
        store.save(arrays, meta)
        self._last_checkpoint = {"step": int(st.step), "t": float(st.time), "rows": rows, "frames": frames,
                                 "written": _now()}

    def _load_checkpoint(self, store: CheckpointStore, expected_config_json: str | None = None):
        """Restore the newest usable checkpoint generation; returns it (its ``meta`` holds
        the row and frame counts of the outputs at that time). ``expected_config_json``: the
        configuration the checkpoints must hold when it is not today's (a run started before
        keys that are at their defaults today, :func:`rheodem.config.as_recorded`).

        Raises:
            SimulationError: no usable generation (the message names each file and what to do).
        """
        try:
            ck = store.load(expected_config_json)
        except CheckpointMissing as exc:
            raise _Unrecorded(f"--resume: {exc}") from None
        except CheckpointError as exc:
            if exc.problems and all(why in ("missing", "holds a run of a different configuration")
                                    for why in exc.problems.values()):
                raise _Unrecorded(
                    f"--resume: the checkpoints in {self.run_dir} hold a run of a different configuration "
                    f"({', '.join(p.name for p, why in exc.problems.items() if why != 'missing')}): resume with "
                    "the configuration the run was started with, or run this one into another --out") from None
            raise SimulationError(f"--resume: {exc}") from None
        for w in ck.warnings:
            self._warn(w)
        a = ck.arrays

        def part(prefix: str) -> dict[str, np.ndarray]:
            return {k[len(prefix):]: v for k, v in a.items() if k.startswith(prefix)}

        if not any(k.startswith("state.") for k in a):
            raise SimulationError(f"--resume: {ck.path} is a checkpoint of an older rheodem (before 0.2); "
                                  "start the run again without --resume")
        self.state = State.from_arrays(part("state."))
        self.integrator.restore(part("integrator."))
        self.monitor.restore(part("monitor."))
        if self._strobe is not None:
            self._strobe.restore(part("strobe."))
            self._absorbing_row = ck.meta.get("absorbing_row")
        self.stop_reason = ck.meta.get("stop_reason")
        self._last_checkpoint = {"step": int(self.state.step), "t": float(self.state.time),
                                 "rows": ck.meta.get("rows"), "frames": ck.meta.get("frames"),
                                 "written": ck.written, "file": ck.path.name, "generation": ck.generation}
        return ck

    # ------------------------------------------------------------------ run
    def initial_state(self) -> State:
        """The t = 0 state (packing, affine velocities, zero spins, Verlet list) after the
        integrator's start (overdamped: the first solve), without writing any file; also
        ``self.state``. For driving the integrator directly (benchmarks, notebooks)."""
        self.state = State.initial(self.system, self.flow.rate(0.0))
        self._start_rows = self.integrator.start(self.state)
        return self.state

    def run(self, resume: bool = False, progress: Callable[[ProgressReport], None] | None = None,
            stop: Callable[[], str | None] | None = None, stop_at_step: int | None = None, *,
            lock: RunLock | None = None) -> State:
        """Run (or resume) to the end; returns the final state.

        Args:
            resume: continue from the run directory's checkpoint (outputs after it are dropped).
            progress: called with a :class:`~rheodem.observers.progress.ProgressReport` after
                every chunk (in addition to the terminal display unless ``quiet``).
            stop: polled after every chunk; a non-None return (the reason) checkpoints and
                ends the run with status ``"interrupted"``. A
                :class:`rheodem.storage.interrupt.StopSignals` (what ``rheodem run`` passes) also
                gives the signal, recorded in run.json's ``stop``.
            stop_at_step: stop (checkpointed, status ``"stopped"``) once this many steps are
                done, as a kill followed by ``--resume`` would; used to test exact restarts.
            lock: the run directory's :class:`~rheodem.storage.runlock.RunLock`, already held by the
                caller (``rheodem run`` takes it before checking the directory); default: the
                run takes (and releases) it itself. It is re-entrant per thread, so a caller
                holding it in this thread (a sweep case) need not pass it.

        After the call :attr:`status` is ``"finished"``, ``"interrupted"`` or ``"stopped"``.

        Raises:
            rheodem.storage.runlock.RunLockError: a live process holds the directory's lock (nothing done).
            OutputError: an output cannot be written (the directory at the start, or a file
                later: the run is left resumable from its last checkpoint).
            SimulationError: the run cannot start or resume (the message says which file
                and what to do; nothing written), or went wrong; :class:`RunLockLost` when
                another process took the lock over.
        """
        check_writable(self.run_dir)
        if lock is None:
            lock = RunLock(self.run_dir, owner="rheodem run")
        acquired = None
        if not lock.held:
            acquired = lock.acquire()
        try:
            return self._run_locked(lock, resume, progress, stop, stop_at_step)
        finally:
            self._lock = None
            if acquired is not None:
                acquired.release()

    def _run_locked(self, lock: RunLock, resume: bool, progress, stop, stop_at_step) -> State:
        self._lock = lock
        self.status = "running"
        self._interruption = None
        self._failure_resumable = False
        self._last_checkpoint = None
        self._resumes = []
        self._lock_takeover = None
        if lock.took_over is not None:
            self._lock_takeover = f"{lock.took_over.describe()}: {lock.took_over.reason}"
            self._warn(f"{self.run_dir}: took over the stale lock of {self._lock_takeover}")
        store = CheckpointStore(self.run_dir, config_json=self._config_json)
        self._log = log = StressLog(self.run_dir, extra_columns=("segment",) if self.schedule.segmented else (),
                                    dense=self._dense_log(resume))
        self.monitor.dense = bool(log.dense_columns) and self.schedule.oscillatory  # the integral columns
        self._strobe = strobe = self._new_strobe()
        self._absorbing_row = None
        callbacks: list[Callable[[ProgressReport], None]] = [] if self.quiet else [ProgressPrinter()]
        if progress is not None:
            callbacks.append(progress)
        rows_kept = 0
        if resume:  # every check and repair before any work
            try:
                rows_kept = self._prepare_resume(store)
            except _Unrecorded:
                raise  # another configuration, or nothing to resume: run.json is not touched
            except SimulationError as exc:  # damage: recorded (run.json "failed", not resumable as it is)
                self.status = "failed"
                self._write_json_quietly(self.metadata("failed", error=str(exc)))
                raise
        else:
            self._prepare_fresh(store)
        header = {k: v for k, v in self.metadata("running").items() if k not in _VOLATILE_KEYS}
        self._header = json.dumps(header, default=_json_default)
        if strobe is not None:
            strobe.header = header
        self._traj = traj = TrajectoryWriter(self.run_dir / "trajectory.gsd", self.system.box, self.system.radius,
                                             self.system.species, header)
        try:
            if resume:
                log.open(resume=True, rows=rows_kept)
                traj.open(resume=True)
                if strobe is not None:
                    strobe.open(resume=True)  # without a record in the checkpoint: it starts at the next cycle
            else:
                self.initial_state()
                log.open()
                traj.open()
                rows = self._start_rows
                log.append(rows, **self._segment_column(rows))
                self._monitor_add(rows)
                self._frame(traj)
                if strobe is not None:
                    strobe.open()
                    strobe.start(self.state, self.flow.strain(0.0))
                self._save_checkpoint(store)
            self._write_json(self.metadata("running"))
            for w in self.warnings:
                self._say(f"warning: {w}")
            status = self._loop(log, traj, store, callbacks, stop, stop_at_step)
            self._check_lock()
            traj.close()
            if strobe is not None:
                strobe.close()
            self._save_checkpoint(store)
            self.status = status
            self._write_json(self.metadata(status, finished=_now() if status == "finished" else None))
        except RunLockLost:
            self._close_quietly(traj)  # nothing more is written: the directory is another process's now
            self._close_quietly(strobe)
            raise
        except OutputError as exc:
            self._close_quietly(traj)
            self._close_quietly(strobe)
            self._failure_resumable = True
            self.status = "failed"
            self._write_json_quietly(self.metadata("failed", error=str(exc)))
            raise
        except KeyboardInterrupt:  # SIGINT without StopSignals (library use): resume from the last checkpoint
            self._close_quietly(traj)
            self._close_quietly(strobe)
            self._interruption = {"reason": "signal", "signal": "SIGINT"}
            self.status = "interrupted"
            self._write_json_quietly(self.metadata("interrupted"))
            raise
        except BaseException as exc:
            self._close_quietly(traj)
            self._close_quietly(strobe)
            self.status = "failed"
            self._write_json_quietly(self.metadata("failed", error=f"{type(exc).__name__}: {exc}"))
            if not isinstance(exc, SimulationError):
                try:
                    atomic_write_text(self.run_dir / "error.txt", traceback.format_exc())
                except OutputError:
                    pass
            raise
        return self.state

    def _prepare_fresh(self, store: CheckpointStore) -> None:
        """A fresh run replaces whatever the directory held: the checkpoints of an earlier run
        (they would not match the new outputs) and its error report go first."""
        for path in (*store.paths, self.run_dir / "error.txt"):
            try:
                path.unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                from rheodem.storage.safeio import output_error

                raise (output_error(exc, path) or exc) from None

    def _dense_log(self, resume: bool) -> str | None:
        """The dense-output columns of stress.csv (:class:`StressLog`'s ``dense``): those of the
        integrator's sampling; a resumed run whose stress.csv was started with exact sample
        times keeps them (``sample_times = "auto"`` resolved so by an earlier version)."""
        integ = self.integrator
        if getattr(integ, "sample_times", "exact") != "interpolated":
            return None
        path = self.run_dir / "stress.csv"
        if resume and path.exists():
            with path.open("rb") as fh:  # (damage is judged later, by the repair: no decoding errors here)
                header = fh.readline().decode("ascii", errors="replace").strip().split(",")
            if DENSE_FLAG_COLUMN not in header:
                if self.config.output.sample_times == "interpolated":
                    raise SimulationError(f'--resume: {path} was written with exact sample times; [output] '
                                          'sample_times = "interpolated" cannot continue it (use "auto" or "exact")')
                integ.use_exact_samples()
                return None
        return "oscillatory" if self.schedule.oscillatory else "steady"

    def _prepare_resume(self, store: CheckpointStore) -> int:
        """Before any work: run.json's configuration, the newest usable checkpoint, and the
        outputs cut back to it. Returns the stress rows kept.

        Raises:
            SimulationError: another configuration, no usable checkpoint, or outputs damaged
                before the checkpoint (the message names the file and what to do).
        """
        old = self._read_run_json()
        expected = None  # the checkpoints' configuration: today's, or today's as the run recorded it
        if old is not None:
            recorded = old.get("config")
            shaped = as_recorded(self.cfg, recorded) if isinstance(recorded, dict) else None
            recorded_json = canonical_config_json(json.dumps(recorded, default=_json_default))
            if recorded_json != self._config_json and shaped is not None and \
                    canonical_config_json(json.dumps(shaped, default=_json_default)) == recorded_json:
                expected = recorded_json  # started before keys that are at their defaults here
            elif recorded_json != self._config_json:
                where = old.get("config_path")
                raise _Unrecorded(
                    f"--resume: {self.run_dir / 'run.json'} holds a run of a different configuration"
                    + (f" (started from {where})" if where else "")
                    + ": resume with the configuration the run was started with, or run this one into "
                      "another --out")
            self._started = old.get("started") or self._started
            self._resumes = [r for r in (old.get("resumes") or []) if isinstance(r, dict)]
        ck = self._load_checkpoint(store, expected)
        if old is None:
            try:
                self._started = json.loads(ck.meta.get("header") or "{}").get("started") or self._started
            except ValueError:
                pass
        st = self.state
        try:
            reports = repair_outputs(self.run_dir, st.time, st.step, expected_rows=ck.meta.get("rows"),
                                     expected_frames=ck.meta.get("frames"), summary_columns=self._log.columns,
                                     tensor_columns=TENSOR_COLUMNS)
        except OutputDamageError as exc:
            raise SimulationError(f"--resume: {exc}") from None
        if self._strobe is not None:
            reports.update(self._repair_strobe(st, ck.meta))
        notes = list(ck.warnings)
        for rep in reports.values():
            for note in rep.notes:
                self._warn(note)
            notes += rep.notes
        self._resumes.append({"at": _now(), "step": int(st.step), "t": float(st.time), "file": ck.path.name,
                              "generation": ck.generation, "notes": notes})
        return reports["stress.csv"].kept

    def _check_lock(self, heartbeat: bool = False) -> None:
        """Raise :class:`RunLockLost` if the run's lock is no longer ours (``heartbeat``: also
        refresh its time stamp, as at each checkpoint)."""
        lock = getattr(self, "_lock", None)
        if lock is None:
            return
        ours = lock.heartbeat() if heartbeat else (not lock.lost and _holds_token(lock))
        if not ours:
            from rheodem.storage.runlock import lock_status

            st = lock_status(self.run_dir)
            who = f"taken over by {st.describe()}" if st.held else "removed"
            raise RunLockLost(f"{lock.path}: the run's lock was {who} while this run held it; stopped at "
                              f"t = {self.state.time:.6g} (step {self.state.step}) without writing anything more "
                              "(the other process owns the directory now; the run continues from its last checkpoint)")

    @staticmethod
    def _close_quietly(traj: TrajectoryWriter | StroboscopicRecorder | None) -> None:
        if traj is None:
            return
        try:
            traj.close()
        except Exception:  # noqa: BLE001 -- on an error path: the file is repaired on resume
            pass

    def _loop(self, log: StressLog, traj: TrajectoryWriter, store: CheckpointStore,
              callbacks: Iterable[Callable[[ProgressReport], None]], stop: Callable[[], str | None] | None,
              stop_at_step: int | None) -> str:
        st, sch, integ = self.state, self.schedule, self.integrator
        timer = ProgressTimer(sch.progress_label, sch.progress_end)
        budget = 16
        last_ckpt = time.perf_counter()
        interval = self.config.output.checkpoint_interval
        while True:
            if self.stop_reason in ("steady", "absorbing", "cap", "end") or sch.finished(st):
                if self.stop_reason is None:
                    self.stop_reason = "cap" if self.until_steady else "end"
                self._final_frame(traj)
                self._report(callbacks, timer, finished=True)
                return "finished"
            if stop_at_step is not None and st.step >= stop_at_step:
                self._interruption = {"reason": "stop_at_step"}
                return "stopped"
            # a time, or a strain on a strain-clocked segment; OS stops at every cycle start (the strobe)
            t_stop = sch.next_stop(st, self.until_steady or self.strobing)
            steps = budget if stop_at_step is None else min(budget, stop_at_step - st.step)
            t0 = time.perf_counter()
            rows = integ.advance(st, t_stop, steps)
            extra = self._segment_column(rows)
            new_segment = sch.segmented and sch.segment_done(st) and st.segment + 1 < sch.n_segments
            if new_segment:  # the next segment starts where this one ended, in the same chunk
                sch.enter_segment(st, st.segment + 1)
                first = integ.begin_segment(st)
                rows = np.concatenate([rows, first])
                extra = {"extra": {"segment": np.concatenate([extra["extra"]["segment"],
                                                               np.full(len(first), float(st.segment))])}}
            wall = time.perf_counter() - t0
            if not (np.isfinite(st.position).all() and np.isfinite(st.velocity).all()):
                raise SimulationError(f"the state became non-finite near t = {st.time:.6g}: "
                                      "reduce the time step ([integrator] dt or the step-control tolerances)")
            self._check_lock()  # never write into a directory another process has taken over
            log.append(rows, **extra)
            self._monitor_add(rows)
            if sch.frame_due(st) or new_segment:
                self._frame(traj)
            if self._strobe is not None and sch.unit_due(st):
                self._cycle_end(st)
            if self.until_steady and sch.unit_due(st) and self.stop_reason is None and self.monitor.is_steady():
                self.stop_reason = "steady"
            now = time.perf_counter()
            if now - last_ckpt >= interval:
                self._save_checkpoint(store)
                self._write_json(self.metadata("running"))
                last_ckpt = now
            self._report(callbacks, timer)
            reason = stop() if stop is not None else None
            if reason:
                signal_name = getattr(stop, "signal", None)
                self._interruption = ({"reason": "signal", "signal": signal_name} if signal_name else
                                      {"reason": "request", "signal": None, "request": str(reason)})
                self._say(f"stopping: {reason} (checkpoint at t = {st.time:.6g}, step {st.step})")
                return "interrupted"
            if wall > 0:  # aim at chunks of about CHUNK_SECONDS of work
                budget = int(min(max(budget * min(4.0, CHUNK_SECONDS / wall), 1), 1_000_000))
            else:
                budget = min(budget * 4, 1_000_000)

    def _cycle_end(self, st: State) -> None:
        """At a cycle start: the strobe frame and the activity row of the cycle just ended,
        the integrator's interaction record reset, and the absorbing stop."""
        rec = self.integrator.interactions()
        cycle = round(self.schedule.progress_of(st))
        if cycle < 1:
            return
        row = self._strobe.cycle_end(st, self.flow.strain(st.time), cycle, rec.summary() if rec is not None else None)
        if rec is not None:
            rec.reset(st.pair_i, st.pair_j)
        if row is not None and row["absorbing"] and self.config.flow.absorbing_stop and self.stop_reason is None:
            self.stop_reason = "absorbing"
            self._absorbing_row = row

    def _repair_strobe(self, st: State, meta: dict[str, Any]) -> dict[str, Any]:
        """Cut activity.csv and strobe.gsd back to the checkpoint (before any work)."""
        from rheodem.analysis.activity import ACTIVITY_COLUMNS
        from rheodem.observers.strobe import upgrade_activity_file
        from rheodem.storage.integrity import repair_csv, repair_trajectory

        d = self.run_dir
        out = {}
        if (d / "activity.csv").exists() or meta.get("strobe_rows") is not None:
            upgrade_activity_file(d / "activity.csv")
            try:
                out["activity.csv"] = repair_csv(d / "activity.csv", st.time, step_ckpt=st.step,
                                                 columns=ACTIVITY_COLUMNS, expected_rows=meta.get("strobe_rows"))
                out["strobe.gsd"] = repair_trajectory(d / "strobe.gsd", st.time, step_ckpt=st.step,
                                                      expected_frames=meta.get("strobe_frames"))
            except OutputDamageError as exc:
                raise SimulationError(f"--resume: {exc}") from None
        return out

    def _report(self, callbacks, timer: ProgressTimer, finished: bool = False) -> None:
        st = self.state
        r = timer.report(self.schedule.progress_of(st), st.time, st.step, finished)
        for cb in callbacks:
            cb(r)

    def _say(self, msg: str) -> None:
        if not self.quiet:
            print(msg, flush=True)

    def _read_run_json(self) -> dict[str, Any] | None:
        """The run.json being resumed, or None (with a warning) when it is missing or damaged:
        the checkpoint holds the configuration and is checked against it instead."""
        path = self.run_dir / "run.json"
        try:
            meta = json.loads(path.read_text())
            if not isinstance(meta, dict):
                raise ValueError("not a JSON object")
            return meta
        except FileNotFoundError:
            why = "is missing"
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            why = f"cannot be read ({type(exc).__name__}: {exc})"
        self._warn(f"{path} {why}; the checkpoint's configuration is checked instead and run.json is written again")
        return None

    def _frame(self, traj: TrajectoryWriter) -> None:
        st = self.state
        t = st.time
        cycle = t / self.schedule.unit_time if self.schedule.oscillatory else 0.0
        if self.schedule.segmented:  # the overdamped integrator keeps the (integrated) strain and the rate
            strain, rate = st.strain, st.rate
        else:
            strain, rate = self.flow.strain(t), self.flow.rate(t)
        traj.write(st.step, st.position, st.velocity, st.omega, st.unwrapped, t, strain, st.strain_total, rate, cycle)

    def _final_frame(self, traj: TrajectoryWriter) -> None:
        """The last frame, unless one was already written at this time."""
        last = traj.last_time
        tol = TIME_EPS * (self.schedule.sample_dt if not self.schedule.segmented else max(abs(self.state.time), 1e-300))
        if last is None or abs(last - self.state.time) > tol:
            self._frame(traj)

    def _monitor_add(self, rows: np.ndarray) -> None:
        """Feed the steady-state monitor (a segmented protocol only with until_steady: its zero-rate
        segments have no viscosity series)."""
        if not self.schedule.segmented or self.until_steady:
            self.monitor.add(rows)

    def _segment_column(self, rows: np.ndarray) -> dict[str, Any]:
        """The ``segment`` column of a protocol's rows (as keyword arguments of ``StressLog.append``)."""
        if not self.schedule.segmented:
            return {}
        return {"extra": {"segment": np.full(len(rows), float(self.state.segment))}}


def run_config_file(path: str | Path, out: str | Path, resume: bool = False, quiet: bool = False) -> Simulation:
    """Load, validate and run a TOML configuration; returns the finished simulation."""
    sim = Simulation(path, out, quiet=quiet)
    sim.run(resume=resume)
    return sim


def _is_resolved(cfg: dict[str, Any]) -> bool:
    """A dict from :func:`resolve_config` has every section, each fully filled."""
    from rheodem.config import OPTIONAL_SECTIONS, SCHEMA

    return all(sec in cfg and set(SCHEMA[sec]) <= set(cfg[sec]) for sec in SCHEMA if sec not in OPTIONAL_SECTIONS)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _holds_token(lock: RunLock) -> bool:
    """The lock file still holds ``lock``'s token (one small read; no time stamp change)."""
    try:
        return json.loads(lock.path.read_text()).get("token") == lock.token
    except (OSError, ValueError, AttributeError):
        return False


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, float) and math.isinf(o):
        return "inf"
    raise TypeError(f"not JSON serialisable: {type(o)}")
