"""Progress of a run: what the driver reports after every chunk, and the terminal display.

The driver builds a :class:`ProgressReport` after each compiled chunk and hands it to the
callbacks (``Simulation.run(progress=...)``); :class:`ProgressPrinter` is the one the
command line uses: ``cycle 12.500/40 (31.2%) | 0.085 s/cycle | 7,421 steps/s | ETA 0:00:41``.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import IO


def _hms(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "--:--:--"
    s = int(seconds + 0.5)
    return f"{s // 3600:d}:{(s % 3600) // 60:02d}:{s % 60:02d}"


@dataclass(frozen=True)
class ProgressReport:
    """Where a run stands.

    Attributes:
        label: ``"cycle"`` (OS) or ``"strain"`` (SS).
        value: cycles or units of strain done; end_value: at the end (or the cap).
        time: simulated time [time]; steps: steps so far (this session).
        wall: wall seconds since this session started; rate: ``value`` per wall second
            over the session (0 before the first chunk).
        eta: wall seconds to the end at that rate (``inf`` when unknown).
        finished: the last report of the run.
    """

    label: str
    value: float
    end_value: float
    time: float
    steps: int
    wall: float
    rate: float
    eta: float
    finished: bool = False

    @property
    def fraction(self) -> float:
        return self.value / self.end_value if self.end_value else 1.0


class ProgressTimer:
    """Turns (value, time, steps) into :class:`ProgressReport` s with rates and an ETA."""

    def __init__(self, label: str, end_value: float):
        self.label = label
        self.end_value = end_value
        self._t0 = time.perf_counter()
        self._v0: float | None = None
        self._s0 = 0

    def report(self, value: float, sim_time: float, steps: int, finished: bool = False) -> ProgressReport:
        now = time.perf_counter()
        if self._v0 is None:
            self._v0, self._s0, self._t0 = value, steps, now
        wall = now - self._t0
        rate = (value - self._v0) / wall if wall > 0 else 0.0
        eta = (self.end_value - value) / rate if rate > 0 else math.inf
        return ProgressReport(self.label, value, self.end_value, sim_time, steps - self._s0, wall, rate, eta, finished)


class ProgressPrinter:
    """Prints a report at most every ``interval`` s (``\\r``-updated on a terminal)."""

    def __init__(self, stream: IO[str] | None = None, interval: float = 1.0):
        self.stream = stream or sys.stderr
        self.interval = interval
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = -math.inf

    def __call__(self, r: ProgressReport) -> None:
        now = time.perf_counter()
        if not r.finished and now - self._last < self.interval:
            return
        self._last = now
        pct = 100.0 * r.fraction
        per_unit = f"{1.0 / r.rate:.3g} s/{r.label}" if r.rate > 0 else f"-- s/{r.label}"
        steps = f"{r.steps / r.wall:,.0f} steps/s" if r.wall > 0 else "-- steps/s"
        msg = (f"{r.label} {r.value:.3f}/{r.end_value:g} ({pct:5.1f}%) | {per_unit} | {steps} | "
               f"ETA {_hms(r.eta)}")
        if self.tty:
            self.stream.write("\r" + msg + "   " + ("\n" if r.finished else ""))
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()
