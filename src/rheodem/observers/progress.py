"""Progress display: strain or cycle, steps per second, ETA; silent when quiet."""

from __future__ import annotations

import sys
import time


def _hms(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "--:--:--"
    s = int(seconds + 0.5)
    return f"{s // 3600:d}:{(s % 3600) // 60:02d}:{s % 60:02d}"


class Progress:
    """Prints ``strain 1.20/10 (12%) | 8421 steps/s | ETA 0:00:41`` at most every ``interval`` s."""

    def __init__(self, total_steps: int, label: str, scale: float, end_value: float,
                 quiet: bool = False, interval: float = 1.0, stream=None):
        self.total = total_steps
        self.label = label  # "strain" or "cycle"
        self.scale = scale  # progress value per step
        self.end_value = end_value
        self.quiet = quiet
        self.interval = interval
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._t0 = time.perf_counter()
        self._step0: int | None = None
        self._last = 0.0

    def update(self, step: int, force: bool = False, value: float | None = None) -> None:
        """Show progress at ``step``; ``value`` (strain or cycle) defaults to step * scale."""
        if self.quiet:
            return
        now = time.perf_counter()
        value = step * self.scale if value is None else value
        if self._step0 is None:
            self._step0 = step
            self._value0 = value
            self._t0 = now
        if not force and now - self._last < self.interval:
            return
        self._last = now
        elapsed = now - self._t0
        rate = (step - self._step0) / elapsed if elapsed > 0 else 0.0
        speed = (value - self._value0) / elapsed if elapsed > 0 else 0.0
        eta = (self.end_value - value) / speed if speed > 0 else float("inf")
        pct = 100.0 * value / self.end_value if self.end_value else 100.0
        msg = (f"{self.label} {value:.3f}/{self.end_value:g} ({pct:5.1f}%) | "
               f"{rate:,.0f} steps/s | ETA {_hms(eta)}")
        if self.tty:
            self.stream.write("\r" + msg + "   ")
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()

    def finish(self, step: int, value: float | None = None) -> None:
        if self.quiet:
            return
        self.update(step, force=True, value=value)
        if self.tty:
            self.stream.write("\n")
        self.stream.flush()
