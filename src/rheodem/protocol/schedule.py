"""The run's clock: when stress samples and trajectory frames are due, and when it ends.

One time base for every integrator: physical time (in the unit of the configured rate
or frequency). Steps are a count, never the clock. Samples fall on multiples of
``sample_dt``, frames on multiples of ``frame_dt`` (in OS also at every cycle start),
and the run ends at ``t_end``; the driver only ever asks an integrator to stop at one of
these times, so every sample and frame lands exactly on its time. An integrator with a
fixed step (inertial) rounds the schedule to its step first
(:meth:`rheodem.integrators.base.Integrator.quantize`).

Segments (stress, reversal and sequence flows). A protocol is a sequence of
:class:`Segment` objects, each with its own flow (a rate, or an imposed stress) and its own
*clock*: time, or the accumulated strain ``State.strain_total`` for a segment whose length
is a strain under imposed stress (its duration is known only once it is run). Within a
segment, samples fall on multiples of ``sample_step`` of its clock counted from the segment
start, frames on multiples of ``frame_step``, and it ends at ``length``; each segment also
has a sample at its start and at its end (two rows at the boundary time: the end of one
segment under its flow, the start of the next under the new one). Where a segment starts
(time, strain, clock value) is known only when the previous one ends, so it is part of the
state (``State.segment``, ``segment_t0``, ``segment_strain0``, ``segment_clock0``). A steady
or oscillatory run is one time segment starting at 0, and every time below is then the one
of the scalar fields (``t_end``, ``sample_dt``, ``frame_dt``, ``unit_time``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from rheodem.protocol.flow import STEADY, STRESS, Flow
from rheodem.sections import Config, as_config, imposed_stress_unit

if TYPE_CHECKING:  # pragma: no cover
    from rheodem.model.state import State

#: Relative tolerance when comparing a time with a multiple of a period.
TIME_EPS = 1e-9
#: Segment clocks: physical time, or the accumulated strain (strain-limited imposed stress).
CLOCK_TIME, CLOCK_STRAIN = 0, 1
#: Stress rows of a duration-limited segment under imposed stress without ``samples``.
DEFAULT_SEGMENT_SAMPLES = 100


@dataclass(frozen=True)
class Segment:
    """One segment of a protocol.

    Attributes:
        flow: its flow (code, amplitude = rate [1/time] or target stress [mu_f/time],
            omega), starting at t0 = 0, strain0 = 0 (:meth:`Flow.starting` places it).
        clock: ``CLOCK_TIME`` (its length, samples and frames in time) or ``CLOCK_STRAIN``
            (in accumulated strain).
        length: its length [clock units].
        sample_step, frame_step: spacing of samples and frames [clock units] (frames 0: none
            besides the segment start).
        unit: clock units of one unit of progress (a cycle in OS, a unit of strain
            otherwise; the until_steady test and progress use it).
        label: its name (run.json, ``rheodem analyze``).
        index: its position in the protocol.
        strain: its length in strain when known beforehand (a rate or strain-limited
            segment), else None.
    """

    flow: Flow
    clock: int
    length: float
    sample_step: float
    frame_step: float
    unit: float
    label: str = ""
    index: int = 0
    strain: float | None = None

    @property
    def clock_name(self) -> str:
        return "strain" if self.clock == CLOCK_STRAIN else "time"

    def describe(self) -> dict[str, Any]:
        """What run.json records of it."""
        f = self.flow
        return {"index": self.index, "label": self.label,
                "control": "stress" if f.is_stress else "rate",
                ("shear_stress" if f.is_stress else "shear_rate"): f.amplitude,
                "clock": self.clock_name, "length": self.length, "strain": self.strain,
                "sample_step": self.sample_step, "frame_step": self.frame_step}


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
    flow: Flow | None = None
    protocol: tuple[Segment, ...] | None = field(default=None, compare=False)

    def with_times(self, **kw: float) -> "Schedule":
        return replace(self, **kw)

    # ------------------------------------------------------------------ segments
    @property
    def segments(self) -> tuple[Segment, ...]:
        """The protocol's segments; a steady or oscillatory run is one time segment of the
        scalar fields."""
        if self.protocol is not None:
            return self.protocol
        flow = self.flow if self.flow is not None else Flow(STEADY, 1.0 / self.unit_time)
        return (Segment(flow, CLOCK_TIME, self.t_end, self.sample_dt, self.frame_dt, self.unit_time),)

    @property
    def segmented(self) -> bool:
        """A stress, reversal or sequence protocol (segments, a state strain, a segment column)."""
        return self.protocol is not None

    @property
    def n_segments(self) -> int:
        return len(self.segments)

    def segment(self, state: "State") -> Segment:
        return self.segments[state.segment]

    def clock(self, state: "State") -> float:
        """The value of the current segment's clock: time or accumulated strain."""
        return state.strain_total if self.segment(state).clock == CLOCK_STRAIN else state.time

    def segment_end(self, state: "State") -> float:
        """Where the current segment ends [its clock units]."""
        return state.segment_clock0 + self.segment(state).length

    def segment_done(self, state: "State") -> bool:
        seg = self.segment(state)
        return self.clock(state) >= state.segment_clock0 + seg.length - TIME_EPS * seg.sample_step

    def finished(self, state: "State") -> bool:
        """The last segment has reached its end (a steady or oscillatory run: :meth:`is_done`)."""
        if self.protocol is None:
            return self.is_done(state.time)
        return state.segment >= len(self.protocol) - 1 and self.segment_done(state)

    def next_stop(self, state: "State", until_steady: bool) -> float:
        """The next time (or strain, on a strain clock) the driver stops at: the segment's end,
        its next frame and, with until_steady, its next unit of progress."""
        seg = self.segment(state)
        c0 = state.segment_clock0
        c = self.clock(state) - c0
        stop = c0 + seg.length
        if seg.frame_step > 0:
            stop = min(stop, c0 + self.next_on_grid(c, seg.frame_step))
        if until_steady:
            stop = min(stop, c0 + self.next_on_grid(c, seg.unit))
        return stop

    def frame_due(self, state: "State") -> bool:
        """A periodic frame falls on the current clock value (not at the segment's end)."""
        seg = self.segment(state)
        return seg.frame_step > 0 and self.on_grid(self.clock(state) - state.segment_clock0, seg.frame_step) \
            and not self.segment_done(state)

    def unit_due(self, state: "State") -> bool:
        seg = self.segment(state)
        return self.on_grid(self.clock(state) - state.segment_clock0, seg.unit)

    def enter_segment(self, state: "State", index: int) -> Segment:
        """Start segment ``index`` where the state is (time, strain, clock value)."""
        state.segment = int(index)
        state.segment_t0 = state.time
        state.segment_strain0 = state.strain
        seg = self.segments[index]
        state.segment_clock0 = state.strain_total if seg.clock == CLOCK_STRAIN else state.time
        return seg

    def segment_flow(self, state: "State") -> Flow:
        """The current segment's flow, placed where the segment started."""
        seg = self.segment(state)
        if self.protocol is None:
            return seg.flow
        return seg.flow.starting(state.segment_t0, state.segment_strain0)

    # ------------------------------------------------------------------ progress
    @property
    def progress_label(self) -> str:
        """``cycle`` (OS), ``strain`` (SS, and protocols of strain-limited segments) or
        ``segment`` (protocols with a duration-limited segment)."""
        if self.protocol is None:
            return "cycle" if self.oscillatory else "strain"
        return "strain" if all(s.strain is not None for s in self.protocol) else "segment"

    @property
    def progress_end(self) -> float:
        if self.protocol is None:
            return self.progress(self.t_end)
        if self.progress_label == "strain":
            return float(sum(s.strain for s in self.protocol))
        return float(len(self.protocol))

    def progress_of(self, state: "State") -> float:
        """Cycles (OS), units of strain, or segments (with fractions) done."""
        if self.protocol is None:
            return self.progress(state.time)
        if self.progress_label == "strain":
            return state.strain_total
        seg = self.segment(state)
        frac = (self.clock(state) - state.segment_clock0) / seg.length
        return state.segment + min(max(frac, 0.0), 1.0)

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


def make_schedule(cfg: Config | dict[str, Any], flow: Flow) -> Schedule:
    """The schedule of a resolved configuration: OS frames at every cycle start plus
    ``frames_per_cycle`` per cycle; SS frames ``frames_per_unit_strain`` per unit strain;
    stress, reversal and sequence flows: :func:`protocol_segments`. Reads ``[flow]`` (type,
    cycles, strain) and ``[output]`` (the sample and frame spacings)."""
    config = as_config(cfg)
    out = config.output
    if config.flow.type not in ("steady", "oscillatory"):
        segs = tuple(protocol_segments(config))
        first = segs[0]
        return Schedule(t_end=math.inf, sample_dt=first.sample_step, frame_dt=first.frame_step, unit_time=first.unit,
                        oscillatory=False, flow=first.flow, protocol=segs)
    if flow.is_oscillatory:
        period = flow.period
        fpc = out.frames_per_cycle
        return Schedule(t_end=config.flow.cycles * period, sample_dt=period / out.stress_samples_per_cycle,
                        frame_dt=period / fpc if fpc > 0 else period, unit_time=period, oscillatory=True, flow=flow)
    unit = 1.0 / flow.reference_rate
    fpu = out.frames_per_unit_strain
    return Schedule(t_end=config.flow.strain * unit, sample_dt=unit / out.stress_samples_per_unit_strain,
                    frame_dt=unit / fpu if fpu > 0 else 0.0, unit_time=unit, oscillatory=False, flow=flow)


def _segment(config: Config, index: int, rate: float | None, stress: float | None, strain: float | None,
             duration: float | None, samples: int | None, label: str) -> Segment:
    """One segment: a rate or a stress (code units), a strain or a duration."""
    out = config.output
    per_unit = out.stress_samples_per_unit_strain
    fpu = out.frames_per_unit_strain
    if stress is None:  # rate-controlled: a time clock, as steady shear
        flow = Flow(STEADY, float(rate))
        r = abs(rate)
        unit = 1.0 / r if r > 0 else float(duration)
        length = float(duration) if duration is not None else float(strain) / r
        step = length / samples if samples else unit / per_unit
        frames = (unit / fpu if fpu > 0 else 0.0) if r > 0 else 0.0
        known = float(strain) if strain is not None else float(duration) * r
        return Segment(flow, CLOCK_TIME, length, step, frames, unit, label, index, known)
    flow = Flow(STRESS, float(stress))
    if strain is not None:  # the end is a strain: the accumulated strain is the clock
        step = float(strain) / samples if samples else 1.0 / per_unit
        return Segment(flow, CLOCK_STRAIN, float(strain), step, 1.0 / fpu if fpu > 0 else 0.0, 1.0, label, index,
                       float(strain))
    n = samples or DEFAULT_SEGMENT_SAMPLES
    step = float(duration) / n
    frames = step * max(1, round(per_unit / fpu)) if fpu > 0 else 0.0
    return Segment(flow, CLOCK_TIME, float(duration), step, frames, float(duration), label, index, None)


def protocol_segments(cfg: Config | dict[str, Any]) -> list[Segment]:
    """The segments of a stress, reversal or sequence ``[flow]`` of a resolved configuration
    (stresses in code units, :func:`rheodem.sections.imposed_stress_unit`; spacings from
    ``[output]``)."""
    config = as_config(cfg)
    f = config.flow
    kind = f.type
    unit = imposed_stress_unit(config)
    if kind == "stress":
        return [_segment(config, 0, None, f.shear_stress * unit, f.strain, None, None, "stress")]
    if kind == "reversal":
        if f.shear_stress is not None:
            s = f.shear_stress * unit
            return [_segment(config, 0, None, s, f.pre_strain, None, None, "forward"),
                    _segment(config, 1, None, -s, f.strain, None, None, "reversed")]
        r = f.shear_rate
        return [_segment(config, 0, r, None, f.pre_strain, None, None, "forward"),
                _segment(config, 1, -r, None, f.strain, None, None, "reversed")]
    if kind == "sequence":
        out = []
        for k, s in enumerate(f.segments):
            stress = None if s.shear_stress is None else s.shear_stress * unit
            out.append(_segment(config, k, s.shear_rate, stress, s.strain, s.duration, s.samples,
                                s.label or f"segment {k}"))
        return out
    raise ValueError(f"protocol_segments: [flow] type {kind!r} is not a segmented protocol")
