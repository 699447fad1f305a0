"""Rheology of segmented protocols: imposed stress, shear reversal, rate and stress sequences.

A stress, reversal or sequence run writes a ``segment`` column in ``stress.csv`` (0-based
index of the segment each row belongs to; the boundary time has two rows, the end of one
segment under its flow and the start of the next under the new one) and describes its
segments in ``run.json`` (``schedule.segments``: control ``rate`` or ``stress``, the imposed
value in code units, the clock and length). Conventions as everywhere (MODEL.md): Sigma_xy
symmetrised, mu_f = 1, so ``sxy / rate`` is the relative viscosity.

- :class:`SegmentStatistics` -- per segment: times, strains (Lees–Edwards and accumulated),
  the mean rate over the segment (its strain over its duration), and for a segment with a
  nonzero imposed rate or stress the steady-shear analysis of its samples
  (:class:`~rheodem.analysis.rheology.SteadyShearRheology`: eta_r = Sxy / gamma_dot with
  block errors after its transient). Under imposed stress the samples of a strain-limited
  segment are uniform in strain, so their mean of sigma / gamma_dot is
  sigma Delta t / Delta gamma = sigma / <gamma_dot>_t, the viscosity a stress rheometer
  reports; a duration-limited stress segment (samples uniform in time) gives
  sigma / <gamma_dot>_t from the block average of its rates after the transient; the rate is
  then sigma / eta_r (error propagated).
- :class:`ReversalTransient` -- after a reversal (a segment whose rate or stress has the
  opposite sign of the one before): eta_r(gamma) against the strain since the reversal, its
  value just after the reversal, its minimum and where, and the strains at which it has
  recovered 50 % and 90 % of the way from the minimum back to the new plateau.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.rheology import SteadyShearRheology

__all__ = ["SegmentResult", "SegmentStatistics", "ReversalTransient", "segment_slices"]


def segment_slices(segment: np.ndarray) -> list[tuple[int, slice]]:
    """``(index, rows)`` of each segment of a ``segment`` column (rows in time order)."""
    seg = np.asarray(segment)
    out = []
    if seg.size == 0:
        return out
    edges = np.nonzero(np.diff(seg) != 0)[0] + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [seg.size]])
    for a, b in zip(starts, ends):
        out.append((int(round(seg[a])), slice(int(a), int(b))))
    return out


@dataclass(frozen=True)
class SegmentResult:
    """Statistics of one segment.

    Attributes:
        index, label, control (``"rate"`` or ``"stress"``), imposed: the imposed rate
            [1/time] or stress [mu_f/time].
        t0, t1: its start and end [time]; strain0, strain1: Lees–Edwards strain there;
            strain_total0, strain_total1: accumulated strain there; n_samples: its rows.
        complete: it reached its end (the run went past it).
        mean_rate: (strain1 - strain0) / (t1 - t0) [1/time].
        mean_stress: time average of Sxy over the segment (trapezoid) [mu_f/time].
        rheology: the steady-shear analysis of its samples (None for a zero rate / stress, or
            with fewer than 8 rows).
        eta_r, eta_r_err: its viscosity and error (None without ``rheology``).
        rate, rate_err: under imposed stress sigma / eta_r (None otherwise).
    """

    index: int
    label: str
    control: str
    imposed: float
    t0: float
    t1: float
    strain0: float
    strain1: float
    strain_total0: float
    strain_total1: float
    n_samples: int
    complete: bool
    mean_rate: float
    mean_stress: float
    rheology: SteadyShearRheology | None
    eta_r: float | None
    eta_r_err: float | None
    rate: float | None
    rate_err: float | None

    def to_dict(self) -> dict[str, Any]:
        def f(x):
            return None if x is None or not math.isfinite(float(x)) else float(x)

        d = {"index": self.index, "label": self.label, "control": self.control,
             ("shear_stress" if self.control == "stress" else "shear_rate"): f(self.imposed),
             "t0": f(self.t0), "t1": f(self.t1), "strain0": f(self.strain0), "strain1": f(self.strain1),
             "strain_total0": f(self.strain_total0), "strain_total1": f(self.strain_total1),
             "n_samples": self.n_samples, "complete": self.complete, "mean_rate": f(self.mean_rate),
             "mean_stress": f(self.mean_stress), "eta_r": f(self.eta_r), "eta_r_err": f(self.eta_r_err),
             "rate": f(self.rate), "rate_err": f(self.rate_err)}
        if self.rheology is not None:
            d["discarded_strain"] = f(self.rheology.discarded_strain - self.strain_total0)
            d["steady"] = bool(self.rheology.steady)
        return d


def _trapezoid_mean(t: np.ndarray, y: np.ndarray) -> float:
    if t.size < 2 or t[-1] <= t[0]:
        return float(y.mean()) if y.size else math.nan
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / (t[-1] - t[0]))


class SegmentStatistics(Compute):
    """Per-segment statistics of a segmented run (module docstring).

    Args:
        segments: ``run.json``'s ``schedule.segments`` (dicts with ``index``, ``label``,
            ``control``, ``shear_rate`` or ``shear_stress``).
        discard_strain: accumulated strain discarded at the start of every segment (None:
            the automatic transient of each segment).
        min_samples: fewest rows for a viscosity (8).
    """

    def __init__(self, segments: Sequence[Mapping[str, Any]], discard_strain: float | None = None,
                 min_samples: int = 8):
        self.segments = [dict(s) for s in segments]
        self.discard_strain = discard_strain
        self.min_samples = int(min_samples)

    def _settings(self):
        return {"segments": self.segments, "discard_strain": self.discard_strain, "min_samples": self.min_samples}

    def compute(self, stress: Mapping[str, np.ndarray]) -> "SegmentStatistics":
        """Analyse the columns of ``stress.csv`` (``segment, t, strain, strain_total, rate, sxy``)."""
        if "segment" not in stress:
            raise KeyError("stress log has no column 'segment' (not a stress, reversal or sequence run)")
        seg_col = np.asarray(stress["segment"])
        t = np.asarray(stress["t"], float)
        results = []
        slices = segment_slices(seg_col)
        for pos, (k, sl) in enumerate(slices):
            meta = self.segments[k] if k < len(self.segments) else {"index": k, "label": f"segment {k}",
                                                                    "control": "rate", "shear_rate": math.nan}
            control = meta.get("control", "rate")
            imposed = float(meta.get("shear_stress" if control == "stress" else "shear_rate") or 0.0)
            part = {c: np.asarray(v)[sl] for c, v in stress.items()}
            tt = part["t"]
            n = tt.size
            complete = pos < len(slices) - 1 or self._complete_last(meta, part)
            mean_rate = ((part["strain"][-1] - part["strain"][0]) / (tt[-1] - tt[0])) if n > 1 and tt[-1] > tt[0] \
                else float(part["rate"][0]) if n else math.nan
            rh = None
            eta = err = rate = rate_err = None
            if imposed != 0.0 and n >= self.min_samples and np.all(part["rate"] != 0):
                local = dict(part)
                rh = SteadyShearRheology(
                    discard_strain=None if self.discard_strain is None
                    else float(part["strain_total"][0]) + self.discard_strain).compute(local)
                eta, err = rh.eta_r.mean, rh.eta_r.err
                if control == "stress" and meta.get("clock") == "time":
                    # samples uniform in time (a duration-limited stress segment): the viscosity of
                    # the time-averaged rate, sigma / <gamma_dot>_t, not the time average of sigma / gamma_dot
                    from rheodem.analysis.statistics import block_average

                    br = block_average(np.asarray(part["rate"], float)[rh.start:])
                    if br.mean != 0:
                        eta = imposed / br.mean
                        err = abs(imposed) * br.err / br.mean ** 2 if math.isfinite(br.err) else math.nan
                if control == "stress" and eta:
                    rate = imposed / eta
                    rate_err = abs(imposed) * err / eta ** 2 if err is not None and math.isfinite(err) else None
            results.append(SegmentResult(
                index=k, label=str(meta.get("label") or f"segment {k}"), control=control, imposed=imposed,
                t0=float(tt[0]), t1=float(tt[-1]), strain0=float(part["strain"][0]),
                strain1=float(part["strain"][-1]), strain_total0=float(part["strain_total"][0]),
                strain_total1=float(part["strain_total"][-1]), n_samples=int(n), complete=bool(complete),
                mean_rate=float(mean_rate), mean_stress=_trapezoid_mean(tt, np.asarray(part["sxy"], float)),
                rheology=rh, eta_r=eta, eta_r_err=err, rate=rate, rate_err=rate_err))
        self._results = results
        self._t = t
        self._mark_computed()
        return self

    @staticmethod
    def _complete_last(meta: Mapping[str, Any], part: Mapping[str, np.ndarray]) -> bool:
        length = meta.get("length")
        if length is None:
            return False
        if meta.get("clock") == "strain":
            done = part["strain_total"][-1] - part["strain_total"][0]
        else:
            done = part["t"][-1] - part["t"][0]
        return bool(done >= float(length) * (1.0 - 1e-9))

    @computed_property
    def results(self) -> list[SegmentResult]:
        """One :class:`SegmentResult` per segment reached, in order."""
        return self._results

    def reversal(self, min_samples: int = 8) -> "ReversalTransient | None":
        """The transient after the first reversal of the sign of the imposed rate or stress
        (None without one)."""
        res = self.results
        for a, b in zip(res[:-1], res[1:]):
            if a.control == b.control and a.imposed * b.imposed < 0 and b.n_samples >= min_samples:
                return ReversalTransient().compute_segments(a, b)
        return None


class ReversalTransient(Compute):
    """eta_r against the strain since a reversal (module docstring).

    ``compute(stress, reversal_index)`` takes the rows of the segment after the reversal
    (``segment == reversal_index``) and of the one before; :meth:`compute_segments` takes two
    :class:`SegmentResult` objects with their rows (as :class:`SegmentStatistics` builds).

    Attributes (after compute):
        strain: strain since the reversal of every row of the reversed segment.
        eta: Sxy / rate of those rows (relative viscosity).
        eta_before: the plateau eta_r before the reversal (and its error).
        eta_after: the plateau eta_r of the reversed segment (its last half when shorter than
            its transient detection needs).
        eta_jump: eta_r of the first solve after the reversal (the contact stress still on).
        eta_min, strain_min: the minimum of the transient after that first solve, and where.
        recovery_50, recovery_90: strain since the reversal where eta_r has recovered 50 %
            and 90 % of the way from eta_min to eta_after (None if it does not).
    """

    def _settings(self):
        return {}

    def compute(self, stress: Mapping[str, np.ndarray], reversal_index: int,
                segments: Sequence[Mapping[str, Any]] | None = None) -> "ReversalTransient":
        seg = SegmentStatistics(segments or [], None).compute(stress) if segments is not None else None
        if seg is None:
            raise ValueError("ReversalTransient.compute needs the run's segments")
        by_index = {r.index: r for r in seg.results}
        return self.compute_segments(by_index[reversal_index - 1], by_index[reversal_index])

    def compute_segments(self, before: SegmentResult, after: SegmentResult) -> "ReversalTransient":
        rh = after.rheology
        if rh is None:
            raise ValueError(f"segment {after.index}: no viscosity series (zero rate or too few rows)")
        x = rh.strain - after.strain_total0
        eta = rh.eta_series
        self._x, self._eta = x, eta
        self._before = (before.eta_r, before.eta_r_err)
        tail = eta[max(rh.start, eta.size // 2):]
        from rheodem.analysis.statistics import block_average

        ba = block_average(tail) if tail.size >= 2 else None
        self._after = (float(ba.mean), float(ba.err)) if ba is not None else (float(eta[-1]), math.nan)
        self._jump = float(eta[0])
        # the first solve still carries the contact springs of the forward shear (their stress
        # over the reversed rate is negative): it is the jump, the transient's minimum comes after
        k = 1 + int(np.argmin(eta[1:])) if eta.size > 1 else 0
        self._min = (float(eta[k]), float(x[k]))
        rec = {}
        for frac in (0.5, 0.9):
            level = self._min[0] + frac * (self._after[0] - self._min[0])
            above = np.nonzero((np.arange(eta.size) > k) & (eta >= level))[0]
            rec[frac] = float(x[above[0]]) if above.size else None
        self._rec = rec
        self._mark_computed()
        return self

    @computed_property
    def strain(self) -> np.ndarray:
        return self._x

    @computed_property
    def eta(self) -> np.ndarray:
        return self._eta

    @computed_property
    def eta_before(self) -> tuple[float | None, float | None]:
        return self._before

    @computed_property
    def eta_after(self) -> tuple[float, float]:
        return self._after

    @computed_property
    def eta_jump(self) -> float:
        return self._jump

    @computed_property
    def eta_min(self) -> float:
        return self._min[0]

    @computed_property
    def strain_min(self) -> float:
        return self._min[1]

    @computed_property
    def recovery_50(self) -> float | None:
        return self._rec[0.5]

    @computed_property
    def recovery_90(self) -> float | None:
        return self._rec[0.9]

    def to_dict(self) -> dict[str, Any]:
        def f(v):
            return None if v is None or not math.isfinite(float(v)) else float(v)

        return {"eta_before": f(self._before[0]), "eta_before_err": f(self._before[1]),
                "eta_after": f(self._after[0]), "eta_after_err": f(self._after[1]), "eta_jump": f(self._jump),
                "eta_min": f(self._min[0]), "strain_min": f(self._min[1]),
                "recovery_strain_50": f(self._rec[0.5]), "recovery_strain_90": f(self._rec[0.9]),
                "strain": [float(v) for v in self._x], "eta": [float(v) for v in self._eta]}
