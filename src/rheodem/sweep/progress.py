"""The live progress line of a sweep (:class:`SweepProgress`)."""

from __future__ import annotations

import sys
import time
from typing import IO

__all__ = ["SweepProgress"]


def _hms(seconds: float | None) -> str:
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "--:--:--"
    s = int(seconds + 0.5)
    return f"{s // 3600:d}:{(s % 3600) // 60:02d}:{s % 60:02d}"


class SweepProgress:
    """Live sweep progress: ``cases 12/40 done (3 skipped) | 2 running | 1 failed | ETA 0:41:10``.

    On a terminal the line is redrawn in place; otherwise a line is printed when the
    counts change (at most every ``interval`` seconds, and at every completion).

    Args:
        total: number of cases; skipped: cases not run again (finished, or failed and kept).
        stream: where to write (stderr); quiet: print nothing.
    """

    def __init__(self, total: int, skipped: int = 0, stream: IO[str] | None = None, quiet: bool = False,
                 interval: float = 1.0):
        self.total = total
        self.skipped = skipped
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.interval = interval
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_msg = ""
        self._last_time = 0.0

    @staticmethod
    def eta(elapsed: float, completed: int, remaining: int) -> float | None:
        """Remaining time from the throughput so far (None before the first completion)."""
        if completed <= 0:
            return None
        return elapsed / completed * remaining

    def message(self, done: int, running: int, failed: int, eta: float | None) -> str:
        skipped = f" ({self.skipped} from before)" if self.skipped else ""
        return (f"cases {done}/{self.total} done{skipped} | {running} running | {failed} failed | "
                f"ETA {_hms(eta)}")

    def update(self, done: int, running: int, failed: int, eta: float | None, force: bool = False) -> str:
        """Show the counts (``done`` includes failed and skipped cases); returns the line."""
        msg = self.message(done, running, failed, eta)
        if self.quiet:
            return msg
        now = time.perf_counter()
        if self.tty:
            if force or now - self._last_time >= self.interval:
                self.stream.write("\r" + msg + "   ")
                self.stream.flush()
                self._last_time = now
        else:
            counts = msg.rsplit(" | ETA", 1)[0]
            if force or (counts != self._last_msg and now - self._last_time >= self.interval):
                self.stream.write(msg + "\n")
                self.stream.flush()
                self._last_msg, self._last_time = counts, now
        return msg

    def close(self) -> None:
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()
