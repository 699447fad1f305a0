"""The run's clock: when stress samples and trajectory frames are due, and when it ends.

One time base for every integrator: physical time (in the unit of the configured rate
or frequency). Steps are a count, never the clock. Samples fall on multiples of
``sample_dt``, frames on multiples of ``frame_dt`` (in OS also at every cycle start),
and the run ends at ``t_end``; the driver only ever asks an integrator to stop at one of
these times, so every sample and frame lands exactly on its time. An integrator with a
fixed step (inertial) rounds the schedule to its step first
(:meth:`rheodem.integrators.base.Integrator.quantize`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from rheodem.flow import Flow

#: Relative tolerance when comparing a time with a multiple of a period.
TIME_EPS = 1e-9


@dataclass(frozen=True)
class Schedule:
    """Times of a run [time].

    Attributes:
        t_end: end of the run (or its cap, with until_steady).
        sample_dt: spacing of the stress samples (the first is at t = 0).
        frame_dt: spacing of the trajectory frames (0: only the first and last; in OS at
            least one per cycle).
        unit_time: time of one cycle (OS) or of a unit of strain (SS): progress is
            ``t / unit_time`` cycles or units of strain.
        oscillatory: OS (cycles) or SS (strain).
    """

    t_end: float
    sample_dt: float
    frame_dt: float
    unit_time: float
    oscillatory: bool

    def with_times(self, **kw: float) -> "Schedule":
        return replace(self, **kw)

    @staticmethod
    def on_grid(t: float, period: float) -> bool:
        """True when ``t`` is a multiple of ``period`` (within rounding)."""
        if period <= 0.0:
            return False
        k = round(t / period)
        return abs(t - k * period) <= TIME_EPS * period

    @staticmethod
    def next_on_grid(t: float, period: float) -> float:
        """The first multiple of ``period`` after ``t`` (a time on the grid is not its own next)."""
        k = math.floor(t / period + TIME_EPS) + 1
        return k * period

    def next_frame(self, t: float) -> float:
        """Time of the next periodic frame after ``t`` (``inf`` without periodic frames)."""
        return self.next_on_grid(t, self.frame_dt) if self.frame_dt > 0 else math.inf

    def next_unit(self, t: float) -> float:
        """Time of the next cycle start (OS) or unit of strain (SS) after ``t``."""
        return self.next_on_grid(t, self.unit_time)

    def progress(self, t: float) -> float:
        """Cycles (OS) or units of strain (SS) done at time ``t``."""
        return t / self.unit_time

    def is_done(self, t: float) -> bool:
        return t >= self.t_end - TIME_EPS * self.sample_dt


def make_schedule(cfg: dict[str, Any], flow: Flow) -> Schedule:
    """The schedule of a resolved configuration: OS frames at every cycle start plus
    ``frames_per_cycle`` per cycle; SS frames ``frames_per_unit_strain`` per unit strain."""
    out = cfg["output"]
    if flow.is_oscillatory:
        period = flow.period
        fpc = out["frames_per_cycle"]
        return Schedule(t_end=cfg["flow"]["cycles"] * period, sample_dt=period / out["stress_samples_per_cycle"],
                        frame_dt=period / fpc if fpc > 0 else period, unit_time=period, oscillatory=True)
    unit = 1.0 / flow.reference_rate
    fpu = out["frames_per_unit_strain"]
    return Schedule(t_end=cfg["flow"]["strain"] * unit, sample_dt=unit / out["stress_samples_per_unit_strain"],
                    frame_dt=unit / fpu if fpu > 0 else 0.0, unit_time=unit, oscillatory=False)
