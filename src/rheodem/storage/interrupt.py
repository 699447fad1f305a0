"""Cooperative stop on SIGTERM / SIGINT / SIGHUP: finish the chunk, checkpoint, exit 128+signum.

:class:`StopSignals` turns the first of these signals into a *request*: the handler
only records it, the driver polls :attr:`StopSignals.requested` between compiled
chunks (at most about a second apart), writes its checkpoint and ``run.json``
(``"status": "interrupted"``), closes the trajectory and returns; the command then
exits with :func:`exit_code` (128 + signal number: 143 for SIGTERM, 130 for SIGINT,
129 for SIGHUP), as a shell reports a process killed by that signal.

**A second signal ends the process at once.** The first signal resets the handlers
to the system default (``SIG_DFL``), so the next SIGTERM/SIGINT/SIGHUP is acted on
by the kernel immediately -- even in the middle of a compiled chunk, where Python
handlers cannot run. Nothing is lost that the first one would have saved: every
file is replaced atomically or appended and cut back on resume, so the run resumes
from its previous checkpoint. (The shell shows 128+signum; ``subprocess`` shows
``-signum``.) Python-level clean-up (``finally`` blocks, ``atexit``) does not run
on the second signal; that is the point of it.

A signal that is *ignored* when the handlers are installed (``nohup`` ignores SIGHUP;
a shell starts background jobs with SIGINT ignored) stays ignored, as Python itself
does for SIGINT.

Only the main thread may install signal handlers. Elsewhere (a dask worker thread,
a test thread) :class:`StopSignals` installs nothing and is a plain thread-safe
flag set by :meth:`StopSignals.request`; :mod:`rheodem.sweep.worker_signals` sets it
from a worker's signal handler.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any, Callable, Iterable

__all__ = ["STOP_SIGNALS", "StopSignals", "exit_code", "signal_number"]

#: The signals that request a cooperative stop (those this platform has).
STOP_SIGNALS: tuple[str, ...] = tuple(s for s in ("SIGTERM", "SIGINT", "SIGHUP") if hasattr(signal, s))


def signal_number(sig: str | int) -> int:
    """``"SIGTERM"``, ``"TERM"``, ``15`` or ``signal.SIGTERM`` -> 15.

    Raises:
        ValueError: not a signal of this platform.
    """
    if isinstance(sig, int):
        return int(signal.Signals(sig))
    name = sig.upper()
    if not name.startswith("SIG"):
        name = "SIG" + name
    try:
        return int(getattr(signal, name))
    except AttributeError:
        raise ValueError(f"{sig!r} is not a signal on this platform") from None


def exit_code(signal_name: str | int) -> int:
    """Exit status of a run stopped by a signal: 128 + its number (SIGTERM -> 143).

    Raises:
        ValueError: ``signal_name`` is not a signal (a stop requested by
            :meth:`StopSignals.request` has no signal; the caller picks its status).
    """
    return 128 + signal_number(signal_name)


class StopSignals:
    """Record a stop request from a signal (or from code) for the driver to act on.

    Args:
        signals: signal names to handle (default SIGTERM, SIGINT, SIGHUP).
        install: True -- install handlers (must be in the main thread); False -- never
            (a plain flag); None (default) -- install when in the main thread.
        on_signal: called with the signal name from the handler, after the flag is set
            (keep it short; it runs in the main thread between bytecodes).

    Use as a context manager (handlers restored on exit) or call :meth:`install` /
    :meth:`restore`. The object is also the driver's stop callback: ``stop()``
    returns the reason or None.

    Example::

        with StopSignals() as stop:
            sim.run(resume=True, stop=stop)
        if stop.signal:
            sys.exit(exit_code(stop.signal))
    """

    def __init__(self, signals: Iterable[str] = STOP_SIGNALS, *, install: bool | None = None,
                 on_signal: Callable[[str], None] | None = None):
        self.signals = tuple(s for s in (x.upper() for x in signals) if hasattr(signal, s))
        self._want_install = install
        self.on_signal = on_signal
        self._reason: str | None = None
        self._signal: str | None = None
        self._event = threading.Event()
        self._old: dict[int, Any] = {}
        self._ignored: tuple[str, ...] = ()
        self._lock = threading.Lock()

    # -------------------------------------------------------------- the flag
    @property
    def requested(self) -> str | None:
        """The reason of the first stop request (a signal name such as ``"SIGTERM"``,
        or the text given to :meth:`request`), or None."""
        return self._reason

    @property
    def signal(self) -> str | None:
        """The signal that requested the stop (None if none did)."""
        return self._signal

    @property
    def exit_code(self) -> int | None:
        """128 + signum when a signal requested the stop, else None."""
        return None if self._signal is None else exit_code(self._signal)

    def request(self, reason: str = "stop requested") -> None:
        """Request a stop (thread-safe; the first request's reason is kept)."""
        with self._lock:
            if self._reason is None:
                self._reason = reason
        self._event.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a stop is requested (or ``timeout``); True if requested."""
        return self._event.wait(timeout)

    def clear(self) -> None:
        """Forget the request (e.g. between runs sharing one flag)."""
        with self._lock:
            self._reason = None
            self._signal = None
            self._event.clear()

    def __call__(self) -> str | None:
        return self._reason

    # -------------------------------------------------------------- handlers
    @property
    def installed(self) -> bool:
        """Handlers are installed now."""
        return bool(self._old)

    @property
    def ignored(self) -> tuple[str, ...]:
        """Signals left alone by :meth:`install` because they were ignored (``SIG_IGN``)."""
        return self._ignored

    def install(self) -> bool:
        """Install the handlers; returns False (and does nothing) outside the main thread
        or when ``install=False`` was given."""
        if self._old or self._want_install is False:
            return bool(self._old)
        if threading.current_thread() is not threading.main_thread():
            if self._want_install:
                raise RuntimeError("StopSignals(install=True): signal handlers can only be installed "
                                   "in the main thread")
            return False
        for name in self.signals:
            num = getattr(signal, name)
            if signal.getsignal(num) == signal.SIG_IGN:
                continue  # ignored on purpose (nohup, a background job): leave it so
            self._old[num] = signal.signal(num, self._handle)
        self._ignored = tuple(n for n in self.signals if getattr(signal, n) not in self._old)
        return True

    def restore(self) -> None:
        """Put back the handlers that were there before :meth:`install`."""
        if not self._old:
            return
        if threading.current_thread() is threading.main_thread():
            for num, old in self._old.items():
                signal.signal(num, old if old is not None else signal.SIG_DFL)
        self._old = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        # Runs in the main thread between bytecodes. No locks here: the main thread
        # may be inside request() holding self._lock.
        name = signal.Signals(signum).name
        if self._reason is None:
            self._reason = name
        if self._signal is None:
            self._signal = name
        self._event.set()
        for num in self._old:  # the next signal: system default, i.e. at once
            signal.signal(num, signal.SIG_DFL)
        if self.on_signal is not None:
            self.on_signal(name)

    def __enter__(self) -> "StopSignals":
        self.install()
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()

    def __repr__(self) -> str:
        return f"StopSignals(signals={self.signals!r}, requested={self._reason!r})"

