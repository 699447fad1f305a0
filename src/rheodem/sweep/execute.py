"""Running a sweep's cases on dask.distributed.

The layout of a sweep directory and the state of a case directory are in
:mod:`rheodem.sweep.cases` (see docs/SWEEPS.md); the progress line in
:mod:`rheodem.sweep.progress`. Directories named by rheodem 0.2.0's identity are renamed to
the case identities first (:func:`rheodem.sweep.identity.adopt_legacy_cases`).

What happens to a case (:func:`inspect_case`, decided again by the worker):

- ``run.json`` says ``finished`` -> skipped (not even sent to the cluster);
- a live process holds its ``run.lock`` (another sweep, a worker of an earlier sweep
  still at it) -> ``"running"``: not started twice; the sweep waits until the lock is
  released or stale, then decides again;
- a checkpoint exists (run interrupted, stopped, killed, or failed for want of disk
  space) -> resumed from it;
- it failed before (``run.json`` or ``outcome.json`` say ``failed``) -> kept as failed,
  unless ``retry_failed``, which starts it again from scratch (a case whose worker was
  lost -- killed, preempted -- is not a failure of the case: it is resumed);
- otherwise -> started.

A failing case is recorded (``outcome.json``, ``sweep.json``, and ``run.json``/``error.txt``
written by the engine) and never stops the others: :func:`run_case` catches every
exception, and a worker that dies is recorded by the client. The worker function
:func:`run_case` is module-level (picklable) and imports the engine only when called,
after setting ``NUMBA_NUM_THREADS=1`` unless the worker's environment sets it.

Where: a local cluster (scheduler, workers and dashboard on 127.0.0.1), an existing scheduler
(``scheduler=``; a plain ``tcp://`` address of another host warns:
:func:`rheodem.sweep.cluster.check_scheduler_address`), or SLURM worker jobs started for the
sweep (``slurm=``: :mod:`rheodem.sweep.cluster`, TLS, ended jobs replaced while cases remain).

Faults (see :mod:`rheodem.sweep.worker_signals` for what dask does):

- :func:`run_case` holds the case's :class:`rheodem.storage.runlock.RunLock` while it works, so
  no two processes ever write one case directory; a lock left by a killed worker is
  taken over (this host: at once; another host: when its heartbeat is stale).
- A worker that gets SIGTERM/SIGINT/SIGHUP (or is shut down) asks its running cases to
  stop (the engine's ``stop`` callback, passed when ``Simulation.run`` accepts it):
  they checkpoint and return ``"interrupted"``; the worker retires, dask runs the
  cases elsewhere and they resume from their checkpoints.
- A worker killed outright (SIGKILL, out of memory): dask reruns its cases on other
  workers (up to ``allowed-failures``), which resume from the last periodic checkpoint.
- An ``"interrupted"`` outcome that reaches the client is submitted again (up to
  ``max_attempts``); a ``"busy"`` one (the lock was held by a live process) waits
  until :func:`rheodem.storage.runlock.lock_status` says the holder is gone.

(Over 500 lines, one concern: running the cases of a sweep on dask -- the worker task, its faults
and the client loop.)
"""

from __future__ import annotations

import inspect
import math
import os
import socket
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Callable

from rheodem.storage.checkpoint import CheckpointStore
from rheodem.storage.runlock import RunLock, RunLockError, lock_status
from rheodem.storage.safeio import OutputError, output_error
from rheodem.sweep.identity import LegacyCaseError, adopt_legacy_cases
from rheodem.sweep.cases import (CASE_FILE, OUTCOME_FILE, RUN_FILES, STATUS_FILE, _error_of, _now, _read_json,
                                 _remove_run_files, _write_json, case_directory, inspect_case, prepare_case,
                                 status_files)
from rheodem.sweep.progress import SweepProgress
from rheodem.sweep.spec import Case, SweepError, SweepSpec

if TYPE_CHECKING:
    from rheodem.sweep.cluster import SlurmSettings

__all__ = ["CASE_FILE", "OUTCOME_FILE", "STATUS_FILE", "RUN_FILES", "SweepResult", "SweepProgress",
           "case_directory", "prepare_case", "inspect_case", "run_case", "run_sweep", "start_local_cluster",
           "WORKER_ENV", "LOCK_WAIT", "MAX_ATTEMPTS"]
#: Seconds run_case waits for a live holder of a case's lock (a stopping worker checkpointing it).
LOCK_WAIT = 120.0
#: Times run_sweep submits a case whose outcome came back "interrupted" before recording it so.
MAX_ATTEMPTS = 20
_HISTORY = 20  # earlier outcomes kept in outcome.json["previous"]
#: Environment of the workers of a local cluster: one thread per case.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}


def _engine_accepts(name: str) -> bool:
    """``Simulation.run`` takes keyword ``name`` (``stop``: the driver can stop cooperatively)."""
    from rheodem.simulation import Simulation

    try:
        return name in inspect.signature(Simulation.run).parameters
    except (TypeError, ValueError):
        return False


def _stop_plugin() -> Any:
    """The worker's :class:`~rheodem.sweep.worker_signals.CaseStopPlugin`, or None."""
    try:
        from rheodem.sweep.worker_signals import plugin_of_current_worker
    except ImportError:  # distributed not installed: run_case called directly
        return None
    return plugin_of_current_worker()


def _history(d: Path) -> list[dict[str, Any]]:
    """Earlier attempts (newest last), from the outcome.json being replaced."""
    old = _read_json(d / OUTCOME_FILE)
    if not old:
        return []
    previous = list(old.get("previous") or [])
    previous.append({k: old.get(k) for k in ("status", "action", "error", "started", "finished", "host", "pid",
                                             "resumed_from", "stop_reason")})
    return previous[-_HISTORY:]


def _acquire(d: Path, owner: str, wait: float, stop: Any) -> RunLock:
    """The case's lock; waits up to ``wait`` s for a live holder (a stopping worker
    still checkpointing the case) unless a stop is requested meanwhile."""
    deadline = time.monotonic() + wait
    while True:
        lock = RunLock(d, owner=owner)
        try:
            return lock.acquire()
        except RunLockError:
            if time.monotonic() >= deadline or (stop is not None and stop.requested):
                raise
        time.sleep(0.5)


def run_case(case_dir: str, config: dict[str, Any], retry_failed: bool = False, *,
             lock_wait: float = LOCK_WAIT) -> dict[str, Any]:
    """Run one case in its directory (the dask task); never raises for a failing case.

    Holds the case's ``run.lock`` while it decides and runs. In a dask worker with the
    :class:`~rheodem.sweep.worker_signals.CaseStopPlugin`, the worker's stop flag is
    passed to ``Simulation.run(stop=...)`` (when the engine accepts it): a signal or a
    worker shutdown makes the run checkpoint and return ``"interrupted"``.

    Args:
        case_dir: the case directory (``SWEEP_DIR/cases/<hash>``, with ``case.json``).
        config: the resolved configuration.
        retry_failed: start a failed case again from scratch.
        lock_wait: seconds to wait while a live process holds the case's lock.

    Returns:
        The outcome, also written to ``outcome.json`` (except for ``busy``/``deferred``):
        ``hash``, ``status`` (``"finished"``, ``"failed"``, ``"interrupted"`` -- stopped
        by a signal or shutdown, resumable --, ``"stopped"``, or ``"busy"`` -- another live
        process holds the case's lock, nothing done), ``action`` (``"skipped"``,
        ``"started"``, ``"resumed"``, ``"restarted"``, ``"kept"`` or ``"deferred"``),
        ``error``, ``resumable`` (a failure to write output: resumed on the next sweep),
        ``resumed_from`` (``step``, ``time``, ``generation``, ``file`` of the checkpoint),
        ``stop_reason``, ``lock_takeover`` (the stale lock taken over, if any),
        ``previous`` (earlier attempts), ``compute_seconds`` (wall time inside the
        engine), ``cpu_seconds``, ``started``, ``finished`` (ISO times), ``wall_start``,
        ``wall_end`` (epoch seconds around the engine call), ``host``, ``pid``,
        ``numba_threads``.
    """
    for key, value in WORKER_ENV.items():
        os.environ.setdefault(key, value)
    d = Path(case_dir)
    out: dict[str, Any] = {"hash": d.name, "status": None, "action": None, "error": None,
                           "compute_seconds": 0.0, "cpu_seconds": 0.0, "started": _now(), "finished": None,
                           "host": socket.gethostname(), "pid": os.getpid(),
                           "numba_threads": os.environ.get("NUMBA_NUM_THREADS")}
    plugin = _stop_plugin()
    stop = None if plugin is None else plugin.stop
    if stop is not None and stop.requested:  # this worker is shutting down: do not start
        out.update(status="interrupted", action="deferred", stop_reason=stop.requested, finished=_now(),
                   error=f"not started: the worker is stopping ({stop.requested})")
        return out
    try:
        lock = _acquire(d, f"sweep case (dask worker pid {os.getpid()})", lock_wait, stop)
    except RunLockError as exc:
        out.update(status="busy", action="deferred", error=str(exc), finished=_now())
        return out
    except OutputError as exc:
        out.update(status="failed", action="kept", error=str(exc), resumable=True, finished=_now())
        return out
    with lock:
        if lock.took_over is not None:
            out["lock_takeover"] = f"{lock.took_over.describe()}: {lock.took_over.reason}"
        _run_locked(out, d, config, retry_failed, stop, plugin)
    return out


def _run_locked(out: dict[str, Any], d: Path, config: dict[str, Any], retry_failed: bool, stop: Any,
                plugin: Any) -> None:
    """The body of :func:`run_case`, with the case's lock held; fills ``out``."""
    state = inspect_case(d, config)
    if state == "finished":
        out.update(status="finished", action="skipped", finished=_now())
        return  # outcome.json of the run that finished it stays
    if state == "conflict":
        out.update(status="failed", action="kept", finished=_now(),
                   error=f"{d}/run.json holds a run of a different configuration; not touched")
        _write_json(d / OUTCOME_FILE, out)
        return
    if state == "failed" and not retry_failed:
        out.update(status="failed", action="kept", error=_error_of(d), finished=_now())
        return
    if state == "failed":
        _remove_run_files(d)
        action, resume = "restarted", False
    elif state == "resume":
        action, resume = "resumed", True
        info = CheckpointStore(d).peek()
        if info is not None:
            out["resumed_from"] = {"step": info.step, "time": info.time, "generation": info.generation,
                                   "file": info.path.name}
    else:
        _remove_run_files(d)  # leftovers of an attempt that died before its first checkpoint
        action, resume = "started", False
    out["action"] = action
    out["previous"] = _history(d) or None
    t0, c0 = time.perf_counter(), time.process_time()
    out["wall_start"] = time.time()
    cooperative = False
    try:
        from rheodem.simulation import Simulation

        kwargs: dict[str, Any] = {}
        if stop is not None and _engine_accepts("stop"):
            kwargs["stop"] = stop
            cooperative = True
        sim = Simulation(config, d, config_path=str(d / CASE_FILE), quiet=True)
        if plugin is not None:
            plugin.case_started(cooperative)
        try:
            sim.run(resume=resume, **kwargs)
        finally:
            if plugin is not None:
                plugin.case_finished(cooperative)
        meta = _read_json(d / "run.json") or {}
        out["status"] = "finished" if meta.get("status") == "finished" else str(meta.get("status", "stopped"))
        if out["status"] == "interrupted":
            record = meta.get("stop") if isinstance(meta.get("stop"), dict) else {}
            out["stop_reason"] = (stop.requested if stop is not None else None) or record.get("reason")
    except Exception as exc:  # recorded, never fatal for the sweep
        out["status"] = "failed"
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc()
        if isinstance(exc, OSError) and output_error(exc) is not None:
            out["resumable"] = True  # disk full / read-only: the checkpoint is intact
    out["compute_seconds"] = time.perf_counter() - t0
    out["cpu_seconds"] = time.process_time() - c0
    out["wall_end"] = time.time()
    out["finished"] = _now()
    _write_json(d / OUTCOME_FILE, out)


# ---------------------------------------------------------------------- sweep
@dataclass
class SweepResult:
    """What a sweep run did.

    Attributes:
        sweep_dir: the sweep directory.
        outcomes: case hash -> outcome (:func:`run_case`), in case order.
        wall_seconds: from the start of :func:`run_sweep` to its end.
        startup_seconds: time to import dask and start (or connect to) the cluster.
        shutdown_seconds: from the last case's result to the end (cluster shut down).
        n_workers: workers the cases ran on (0 when nothing had to run).
    """

    sweep_dir: Path
    outcomes: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_seconds: float = 0.0
    startup_seconds: float = 0.0
    shutdown_seconds: float = 0.0
    n_workers: int = 0

    def count(self, status: str | None = None, action: str | None = None) -> int:
        """Number of cases with this status and/or action."""
        return sum(1 for o in self.outcomes.values()
                   if (status is None or o.get("status") == status) and (action is None or o.get("action") == action))

    @property
    def failed(self) -> list[str]:
        """Hashes of the failed cases."""
        return [h for h, o in self.outcomes.items() if o.get("status") == "failed"]

    @property
    def compute_seconds(self) -> float:
        """Sum of the engine time of the cases run in this sweep."""
        return float(sum(o.get("compute_seconds") or 0.0 for o in self.outcomes.values()))

    @property
    def ok(self) -> bool:
        """Every case finished."""
        return all(o.get("status") == "finished" for o in self.outcomes.values())


def start_local_cluster(n_workers: int):
    """A ``LocalCluster`` of ``n_workers`` single-threaded worker processes (one case each).

    The workers get :data:`WORKER_ENV` (``NUMBA_NUM_THREADS=1`` ...); the scheduler's HTTP
    server (dashboard, if bokeh is installed) takes a free port; scheduler and dashboard
    listen on 127.0.0.1 only (plain TCP: nothing outside this machine can reach them). Scripts that call this
    (or :func:`run_sweep`) must guard their main code with ``if __name__ == "__main__":``,
    as the worker processes are spawned.
    """
    import logging

    from distributed import LocalCluster

    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, env=dict(WORKER_ENV),
                        host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)


def _status_doc(spec: SweepSpec, sweep_dir: Path, outcomes: dict[str, dict[str, Any]], started: str,
                finished: str | None, n_workers: int, scheduler: str | None,
                elsewhere: Any = (), files: dict[str, list[str]] | None = None) -> dict[str, Any]:
    """The status of this sweep run. ``files``: the previous document's ``files`` (the case hashes
    of every sweep file run into this directory); this file's entry is replaced by its cases."""
    counts: dict[str, int] = {"total": len(spec.cases), "finished": 0, "failed": 0, "running": 0, "pending": 0}
    cases = []
    for case in spec.cases:
        o = outcomes.get(case.hash)
        if o is None and case.hash in elsewhere:
            status = "running"  # by another process that holds its lock
        else:
            status = "pending" if o is None else (o.get("status") or "running")
        counts[status] = counts.get(status, 0) + 1
        cases.append({"hash": case.hash, "index": case.index, "params": case.params, "status": status,
                      "action": None if o is None else o.get("action"),
                      "error": None if o is None else o.get("error"),
                      "compute_seconds": None if o is None else o.get("compute_seconds")})
    return {"sweep": spec.name, "sweep_file": str(spec.path), "base": str(spec.base_path),
            "description": spec.description, "swept_keys": spec.swept_keys, "sweep_dir": str(sweep_dir),
            "scheduler": scheduler, "n_workers": n_workers, "started": started, "updated": _now(),
            "finished": finished, "counts": counts, "cases": cases,
            "files": {**(files or {}), str(spec.path): [c.hash for c in spec.cases]}}


def _register_stop_plugin(client: Any) -> None:
    """Give every worker (present and future) the cooperative-stop plugin."""
    from rheodem.sweep.worker_signals import CaseStopPlugin

    register = getattr(client, "register_plugin", None) or client.register_worker_plugin
    register(CaseStopPlugin())


def run_sweep(spec: SweepSpec, sweep_dir: str | Path | None = None, *, scheduler: str | None = None,
              workers: int | None = None, retry_failed: bool = False, quiet: bool = False,
              stream: IO[str] | None = None, refresh: float = 1.0, client: Any = None,
              on_update: Callable[[str], None] | None = None, max_attempts: int = MAX_ATTEMPTS,
              slurm: SlurmSettings | None = None, security: Any = None, job_poll: float = 30.0) -> SweepResult:
    """Run every case of a sweep on dask.distributed; returns what happened.

    Args:
        spec: the loaded sweep (:func:`rheodem.sweep.spec.load_sweep`).
        sweep_dir: output directory (default: next to the sweep file, named after it).
        scheduler: address of a running dask scheduler (``tcp://host:8786``); None
            starts a local cluster of ``workers`` single-threaded processes.
        workers: local cluster: number of workers (default: the number of cores, at most
            the number of cases to run). With ``scheduler``: wait until that many
            workers are connected before submitting.
        retry_failed: start failed cases again (default: keep them as failed).
        quiet: no progress display (on ``stream``, default stderr).
        refresh: seconds between progress updates.
        client: an existing ``distributed.Client`` to use (then neither ``scheduler``
            nor ``workers`` start anything).
        on_update: called with each progress line (for tests and GUIs).
        max_attempts: submissions of a case whose outcome comes back ``"interrupted"``
            (its worker was stopped) before it is recorded as interrupted.
        slurm: a :class:`rheodem.sweep.cluster.SlurmSettings`: start a SLURM cluster of
            worker jobs for this sweep (TLS, :func:`rheodem.sweep.cluster.start_slurm_cluster`),
            keep ``ceil(workers / cores)`` jobs while cases remain (ended jobs replaced every
            ``job_poll`` s) and shut it down at the end.
        security: a ``distributed.security.Security`` for ``scheduler`` (a ``tls://`` one).

    Failures of single cases are recorded and counted, never raised. ``sweep.json``
    is rewritten after every completed case. The workers get the
    :class:`~rheodem.sweep.worker_signals.CaseStopPlugin` (cooperative stop on signals
    and shutdown). A case whose ``run.lock`` a live process holds is not submitted
    until that process is gone; one that returns ``"busy"`` waits the same way.
    """
    t_start = time.perf_counter()
    started = _now()
    sweep_dir = Path(sweep_dir) if sweep_dir is not None else spec.default_dir()
    sweep_dir.mkdir(parents=True, exist_ok=True)
    (sweep_dir / "cases").mkdir(exist_ok=True)
    result = SweepResult(sweep_dir=sweep_dir.resolve())
    try:  # directories of an older version's identities: renamed, their runs kept
        adopt_legacy_cases(sweep_dir, spec.cases)
    except LegacyCaseError as exc:
        raise SweepError(str(exc)) from exc
    todo: list[Case] = []
    for case in spec.cases:
        d = prepare_case(sweep_dir, case, spec)
        state = inspect_case(d, case.config)
        if state == "finished":
            result.outcomes[case.hash] = {"hash": case.hash, "status": "finished", "action": "skipped",
                                          "error": None, "compute_seconds": 0.0}
        elif state == "failed" and not retry_failed:
            result.outcomes[case.hash] = {"hash": case.hash, "status": "failed", "action": "kept",
                                          "error": _error_of(d), "compute_seconds": 0.0}
        else:
            todo.append(case)
    status_path = sweep_dir / STATUS_FILE
    files = status_files(_read_json(status_path) or {})
    n_skipped = len(result.outcomes)
    progress = SweepProgress(len(spec.cases), skipped=n_skipped, stream=stream, quiet=quiet, interval=refresh)

    deferred: dict[str, Case] = {}  # a live process elsewhere holds the case's lock

    def save(finished: str | None = None) -> None:
        _write_json(status_path, _status_doc(spec, result.sweep_dir, result.outcomes, started, finished,
                                             result.n_workers, scheduler, elsewhere=set(deferred), files=files))

    def show(running: int, eta: float | None, force: bool = False) -> None:
        n_failed = sum(1 for o in result.outcomes.values() if o.get("status") == "failed")
        line = progress.update(len(result.outcomes), running, n_failed, eta, force=force)
        if on_update is not None:
            on_update(line)

    save()
    if not todo:
        show(0, 0.0, force=True)
        progress.close()
        save(_now())
        result.wall_seconds = time.perf_counter() - t_start
        return result

    t0 = time.perf_counter()
    from distributed import Client, wait

    cluster = None
    own_client = client is None
    t_last = None
    try:
        if client is None:
            if slurm is not None:
                from rheodem.sweep.cluster import start_slurm_cluster

                cluster = start_slurm_cluster(slurm, sweep_dir)
                scheduler = cluster.scheduler_address
                client = Client(cluster, security=cluster.security)
                cluster.scale(jobs=min(slurm.jobs, max(1, math.ceil(len(todo) / slurm.cores))))
            elif scheduler:
                if not scheduler.startswith("tls://"):
                    from rheodem.sweep.cluster import check_scheduler_address

                    check_scheduler_address(scheduler)
                client = Client(scheduler, timeout="30s", security=security)
                if workers:
                    client.wait_for_workers(workers, timeout=600)
            else:
                n = max(1, min(workers or (os.cpu_count() or 1), len(todo)))
                cluster = start_local_cluster(n)
                client = Client(cluster)
        result.n_workers = len(client.nthreads()) if slurm is None else slurm.jobs * slurm.cores
        result.startup_seconds = time.perf_counter() - t0
        _register_stop_plugin(client)
        futures: dict[Any, Case] = {}
        attempts: dict[str, int] = {}

        def submit(case: Case) -> Any:
            n = attempts.get(case.hash, 0) + 1
            attempts[case.hash] = n
            key = f"rheodem-case-{case.hash}" + ("" if n == 1 else f"-{n}")
            fut = client.submit(run_case, str(case_directory(sweep_dir, case.hash).resolve()), case.config,
                                retry_failed, key=key, pure=False)
            futures[fut] = case
            return fut

        polled = time.monotonic()

        def keep_jobs() -> None:  # SLURM: replace the worker jobs that ended while cases remain
            nonlocal polled
            if slurm is None or time.monotonic() - polled < job_poll:
                return
            polled = time.monotonic()
            from rheodem.sweep.cluster import replace_ended_jobs

            left = len(pending) + len(deferred)
            if left:
                try:
                    replace_ended_jobs(cluster, min(slurm.jobs, math.ceil(left / slurm.cores)))
                except Exception as exc:  # a glitch of squeue/sbatch must not end the sweep: tried again later
                    import warnings

                    warnings.warn(f"rheodem sweep: could not replace ended SLURM jobs: {exc}", RuntimeWarning)

        pending = set()
        for case in todo:
            if lock_status(case_directory(sweep_dir, case.hash)).running:
                deferred[case.hash] = case
            else:
                pending.add(submit(case))
        t_submit = time.perf_counter()
        n_run_done = 0
        show(len(deferred), None, force=True)
        while pending or deferred:
            done: set = set()
            if pending:
                try:
                    done, pending = wait(pending, timeout=refresh, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
            else:
                time.sleep(refresh)
            completed = False
            for fut in done:
                case = futures.pop(fut)
                try:
                    outcome = fut.result()
                except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                    outcome = {"hash": case.hash, "status": "failed", "action": "lost",
                               "error": f"{type(exc).__name__}: {exc}", "compute_seconds": 0.0,
                               "finished": _now()}
                    _write_json(case_directory(sweep_dir, case.hash) / OUTCOME_FILE, outcome)
                fut.release()
                if outcome.get("status") == "busy":
                    deferred[case.hash] = case  # wait for the other holder, then decide again
                    continue
                if outcome.get("status") == "interrupted" and attempts[case.hash] < max_attempts:
                    pending.add(submit(case))  # resumes from the checkpoint it just wrote
                    continue
                result.outcomes[case.hash] = outcome
                n_run_done += 1
                completed = True
            for h, case in list(deferred.items()):
                if not lock_status(case_directory(sweep_dir, h)).running:
                    del deferred[h]
                    pending.add(submit(case))
            if not pending and not deferred:
                t_last = time.perf_counter()
            keys = {f.key for f in pending}
            try:
                running = sum(1 for ks in client.processing().values() for k in ks if k in keys)
            except Exception:  # scheduler unreachable for a moment: show what we know
                running = 0
            try:
                slots = sum(client.nthreads().values())
            except Exception:
                slots = len(pending)
            running = min(running, len(pending), slots) + len(deferred)
            keep_jobs()
            eta = progress.eta(time.perf_counter() - t_submit, n_run_done, len(pending) + len(deferred))
            show(running, eta, force=completed)
            if completed:
                save()
        show(0, 0.0, force=True)
    finally:
        progress.close()
        if own_client and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        # order the outcomes as the cases
        result.outcomes = {c.hash: result.outcomes[c.hash] for c in spec.cases if c.hash in result.outcomes}
        save(_now() if len(result.outcomes) == len(spec.cases) else None)
        t_end = time.perf_counter()
        result.wall_seconds = t_end - t_start
        result.shutdown_seconds = t_end - t_last if t_last is not None else 0.0
    return result
