"""Sweep cases in dask workers stop cooperatively on SIGTERM / SIGINT / SIGHUP and on worker shutdown.

What dask.distributed (2026.11) does without help, measured on a ``LocalCluster`` with
nannies (one worker process per nanny, tasks in a thread pool, the event loop in the
process's main thread):

- The worker process installs no signal handlers, so SIGTERM kills it at once like
  SIGKILL: the running task gets no chance to checkpoint. The nanny sees the process
  die ("killed by signal 15") and starts a new one; the scheduler sees the worker
  leave *unexpectedly* and sends its tasks to other workers, counting one failure per
  task (``ts.suspicious``); after ``distributed.scheduler.allowed-failures`` (3)
  deaths more a task fails with ``KilledWorker``.
- A worker that retires itself (``Worker.close_gracefully``) is removed *expected*:
  its tasks go elsewhere without counting a failure. ``Worker.close`` runs the plugins'
  ``teardown`` (awaited) before it shuts the thread pool down, so a teardown can wait
  for a running case to checkpoint.
- ``distributed.Reschedule`` raised by a task is no good here: the scheduler may send
  the task straight back to the same (stopping) worker, and does, in a tight loop.
- Pausing a worker (status ``closing_gracefully``) before retiring it dead-locks:
  tasks queued on it never run and never leave.

So :class:`CaseStopPlugin` (registered by :func:`rheodem.sweep.execute.run_sweep`):

1. ``setup`` runs in the worker's main thread (nanny-spawned processes and
   ``dask worker --no-nanny``) and installs :class:`rheodem.storage.interrupt.StopSignals`
   for SIGTERM, SIGINT and SIGHUP. (In-process clusters run ``setup`` in another
   thread: no handlers, only the shutdown path below.)
2. On the first signal the flag is set: each running case (``run_case`` passes the
   flag as the engine's ``stop`` callback) finishes its chunk, checkpoints, marks
   ``run.json`` interrupted and returns. The worker then retires itself with
   ``close_gracefully(restart=True)``: the scheduler moves its tasks to other workers
   (no failure counted), ``teardown`` waits up to ``grace`` seconds for the cases to
   return, the process exits and its nanny starts a fresh one. The rescheduled cases
   resume from their checkpoints (their ``run.lock`` is released when they return).
3. If a running case cannot stop (an engine without the ``stop`` argument), waiting
   would only let it run on while it is rescheduled elsewhere: the signal is re-raised
   with its default action at once, as if the plugin were not there; the case resumes
   from its last periodic checkpoint.
4. A second signal ends the process at once (the handlers are reset to the default).
5. Any other shutdown of the worker (the nanny closing it -- e.g. SIGTERM to
   ``dask worker`` or a SLURM job ending --, ``--lifetime`` retirement, cluster close)
   goes through ``teardown``, which sets the flag and waits the same way (bounded by
   the nanny's own kill timeout).
"""

from __future__ import annotations

import asyncio
import signal
import threading
import time
from typing import Any

from distributed import WorkerPlugin

from rheodem.storage.interrupt import STOP_SIGNALS, StopSignals

__all__ = ["PLUGIN_NAME", "GRACE", "CaseStopPlugin", "plugin_of_current_worker"]

PLUGIN_NAME = "rheodem-case-stop"
#: Seconds a stopping worker waits for its cases to checkpoint and return.
GRACE = 60.0


class CaseStopPlugin(WorkerPlugin):
    """Turns signals and worker shutdown into a cooperative stop of the running cases.

    Args:
        grace: seconds to wait for running cases to return once a stop is requested.
        signals: signal names handled (default SIGTERM, SIGINT, SIGHUP).

    Attributes (on the worker):
        stop: the :class:`~rheodem.storage.interrupt.StopSignals` flag, polled by the cases.
        active, cooperative: cases running now, and how many of them can stop.
    """

    name = PLUGIN_NAME
    idempotent = True  # registering it again (another sweep on the same cluster) keeps the running one

    def __init__(self, grace: float = GRACE, signals: tuple[str, ...] = STOP_SIGNALS):
        self.grace = float(grace)
        self.signals = tuple(signals)
        self._init_state()

    def _init_state(self) -> None:
        self.stop = StopSignals(self.signals, on_signal=self._on_signal)
        self.active = 0
        self.cooperative = 0
        self.worker: Any = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.handlers_installed = False
        self._count_lock = threading.Lock()
        self._leaving = False

    def __getstate__(self) -> dict[str, Any]:  # sent to the workers before setup: settings only
        return {"grace": self.grace, "signals": self.signals}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.grace = state["grace"]
        self.signals = tuple(state["signals"])
        self._init_state()

    # -------------------------------------------------------------- worker side
    def setup(self, worker: Any) -> None:
        self.worker = worker
        try:
            self.loop = asyncio.get_running_loop()
        except RuntimeError:
            self.loop = None
        self.handlers_installed = self.stop.install()  # False outside the main thread

    async def teardown(self, worker: Any) -> None:
        self.stop.request("worker closing")
        deadline = time.monotonic() + self.grace
        while self.active and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        self.stop.restore()

    def _on_signal(self, name: str) -> None:
        """In the main thread, right after the flag was set (handlers now SIG_DFL)."""
        if self.active > self.cooperative:
            signal.raise_signal(getattr(signal, name))  # a case that cannot stop: the usual effect, now
            return
        if self.loop is not None and not self._leaving:
            self._leaving = True
            self.loop.call_soon_threadsafe(self._schedule_leave, name)

    def _schedule_leave(self, name: str) -> None:
        asyncio.ensure_future(self._leave(name))

    async def _leave(self, name: str) -> None:
        try:
            await self.worker.close_gracefully(restart=True, reason=f"rheodem: {name}")
        except Exception:  # noqa: BLE001 -- the scheduler is gone: close without it
            await self.worker.close(nanny=False, reason=f"rheodem: {name}")

    # -------------------------------------------------------------- used by run_case
    def case_started(self, cooperative: bool) -> None:
        with self._count_lock:
            self.active += 1
            self.cooperative += int(cooperative)

    def case_finished(self, cooperative: bool) -> None:
        with self._count_lock:
            self.active -= 1
            self.cooperative -= int(cooperative)


def plugin_of_current_worker() -> CaseStopPlugin | None:
    """The :class:`CaseStopPlugin` of the worker running the current task (None outside
    a dask worker or when it is not registered)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None
    plugin = getattr(worker, "plugins", {}).get(PLUGIN_NAME)
    return plugin if isinstance(plugin, CaseStopPlugin) else None
