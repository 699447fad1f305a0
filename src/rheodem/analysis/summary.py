"""Whole-run analysis: rheology + microstructure of a run directory in one call.

:class:`RunAnalysis` reads a run directory (:class:`~rheodem.analysis.rundir.RunDir`),
analyses the stress log (:mod:`rheodem.analysis.rheology`) and the trajectory frames of
the plateau window (:mod:`rheodem.analysis.microstructure`,
:mod:`rheodem.analysis.clusters`) with one pair search per frame, and offers the
result as a JSON-ready dict (:meth:`RunAnalysis.to_dict`) and as readable text
(:meth:`RunAnalysis.format`). :func:`analyze_run` is the one-line entry point used
by ``rheodem analyze``; :func:`summarize_run` the one line ``rheodem run`` prints at the end
(stress log only).

(Over 500 lines: one concern, the summary of one run, in its two forms.)

Plateau window: OS -- the last ``window`` whole cycles (default 10) of the stress log,
and the frames written from the start of that window on; SS -- the samples after the
transient (found automatically, or ``discard_strain``), and the frames from that
accumulated strain on.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rheodem.analysis.activity import read_activity
from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.clusters import Hydroclusters
from rheodem.analysis.drift import SlowDrift, slow_drift
from rheodem.analysis.microstructure import (
    ContactStatistics, Fabric, GapDistribution, MeanSquareDisplacement, adhesive_force_scale,
    pairs_of, relative_shear_rate,
)
from rheodem.analysis.protocol import SegmentStatistics
from rheodem.analysis.rheology import OscillatoryShearRheology, SteadyShearRheology
from rheodem.analysis.rundir import RunDir, RunDirError, Snapshot

__all__ = ["RunAnalysis", "analyze_run", "summarize_run"]


def _f(x: Any) -> float | None:
    """JSON-safe float (None for nan/inf/None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class RunAnalysis(Compute):
    """Rheology and microstructure of a run directory.

    Args:
        window: plateau window in cycles (OS; default 10). In SS, a number of trailing
            stress samples overriding the automatic transient (None: automatic).
        discard_strain: SS only: accumulated strain discarded as transient (overrides
            the automatic detection and ``window``).
        gap_cutoff: interaction range for gaps, fabric and pair numbers [a] (0.2).
        cluster_gap: hydrocluster adjacency threshold on the gap [a] (0.05).
        min_cluster_size: smallest hydrocluster (2); min_neighbors: DBSCAN core (1).
        max_frames: analyse at most this many window frames (evenly spaced; None: all).
        reversible_threshold: MSD per cycle below which an OS state is reversible [a^2].
    """

    def __init__(self, window: int | None = None, discard_strain: float | None = None,
                 gap_cutoff: float = 0.2, cluster_gap: float = 0.05, min_cluster_size: int = 2,
                 min_neighbors: int = 1, max_frames: int | None = None,
                 reversible_threshold: float = 1e-3):
        if window is not None and window < 1:
            raise ValueError("window must be >= 1")
        if max_frames is not None and max_frames < 1:
            raise ValueError("max_frames must be >= 1")
        self.window = window
        self.discard_strain = discard_strain
        self.gap_cutoff = float(gap_cutoff)
        self.cluster_gap = float(cluster_gap)
        self.min_cluster_size = int(min_cluster_size)
        self.min_neighbors = int(min_neighbors)
        self.max_frames = max_frames
        self.reversible_threshold = float(reversible_threshold)

    def _settings(self):
        return {k: getattr(self, k) for k in ("window", "discard_strain", "gap_cutoff", "cluster_gap",
                                              "min_cluster_size", "min_neighbors", "max_frames",
                                              "reversible_threshold")}

    # ------------------------------------------------------------------ compute
    def compute(self, run: RunDir | str | Path) -> "RunAnalysis":
        """Analyse ``run`` (a :class:`RunDir` or its path)."""
        run = run if isinstance(run, RunDir) else RunDir(run)
        self._run = run
        self._warnings: list[str] = []
        if run.oscillatory:
            g0, w = run.strain_amplitude, run.angular_frequency
            if g0 is None or w is None:
                raise RunDirError(f"{run.path}/run.json: oscillatory flow without strain_amplitude/"
                                  "angular_frequency")
            rh = OscillatoryShearRheology(g0, w, window=self.window or 10).compute(run.budget_stress())
            if rh.window_cycles < (self.window or 10):
                self._warnings.append(f"only {rh.n_cycles} whole cycles: plateau over {rh.window_cycles}")
            t0 = rh.window_start_time
        elif run.segmented:
            stats = SegmentStatistics(run.segment_meta, self.discard_strain).compute(run.budget_stress())
            self._segments = stats
            self._reversal = stats.reversal()
            with_eta = [r for r in stats.results if r.rheology is not None]
            if with_eta:
                last = with_eta[-1]
                self._main_segment = last.index
                rh = last.rheology
                seg_t = run.stress["t"][np.asarray(run.stress["segment"]) == last.index]
                t0 = float(seg_t[rh.start])
            else:
                rh = None
                t0 = float(run.stress["t"][-1])
                self._warnings.append("no segment with an imposed rate or stress to give a viscosity")
        else:
            discard = self.discard_strain
            if discard is None and self.window is not None:
                s = run.stress["strain_total"]
                discard = float(s[max(s.size - int(self.window), 0)])
            rh = SteadyShearRheology(discard_strain=discard).compute(run.budget_stress())
            t0 = float(run.stress["t"][rh.start])
        self._rheology = rh
        if not run.segmented:
            self._segments = self._reversal = None
        self._drift = None if run.segmented else run_slow_drift(run, rh, self.window or 10)
        if rh is not None and not rh.steady:
            self._warnings.append("the plateau drifts significantly (not steady)")
        elif self._drift is not None and not self._drift.steady and math.isfinite(self._drift.drift):
            self._warnings.append("the last window differs from the window ending at half the run: a drift slower "
                                  "than the window (not steady)")
        self._activity = read_activity(run.path) if run.oscillatory else None
        self._frames_used: list[int] = []
        self._gaps = self._fabric = self._contacts = self._msd = None
        self._clusters = None
        self._cluster_frac = np.empty(0)
        self._cluster_spans = np.empty(0, dtype=bool)
        self._cluster_sizes = np.empty(0, dtype=np.int64)
        self._last_snapshot: Snapshot | None = None
        if run.has_trajectory:
            self._analyse_frames(run, t0)
        else:
            self._warnings.append("no trajectory frames: no microstructure")
        self._mark_computed()
        return self

    def _analyse_frames(self, run: RunDir, t0: float) -> None:
        times = run.frame_times()
        idx = np.nonzero(times >= t0 - 1e-9 * max(abs(t0), 1.0))[0]
        if idx.size == 0:
            idx = np.array([times.size - 1])
            self._warnings.append("no frame inside the plateau window: using the last frame")
        if self.max_frames is not None and idx.size > self.max_frames:
            idx = idx[np.unique(np.linspace(0, idx.size - 1, self.max_frames).round().astype(int))]
        cutoff = max(self.gap_cutoff, self.cluster_gap)
        snaps: list[Snapshot] = []
        pairs = []
        hc = Hydroclusters(self.cluster_gap, self.min_cluster_size, self.min_neighbors)
        frac, spans, sizes = [], [], []
        for s in run.snapshots(idx, unwrapped=True):
            p = pairs_of(s, cutoff)
            hc.compute(s, p)
            frac.append(hc.largest_cluster_fraction)
            spans.append(hc.spans)
            sizes.append(hc.cluster_sizes)
            snaps.append(s)
            pairs.append(p)
        self._frames_used = [int(k) for k in idx]
        self._gaps = GapDistribution(self.gap_cutoff).compute(snaps, pairs)
        self._fabric = Fabric(self.gap_cutoff).compute(snaps, pairs)
        self._contacts = ContactStatistics(self.gap_cutoff).compute(snaps, pairs)
        self._clusters = hc  # of the last window frame
        self._last_snapshot = snaps[-1]
        self._cluster_frac = np.array(frac)
        self._cluster_spans = np.array(spans, dtype=bool)
        self._cluster_sizes = np.concatenate(sizes) if sizes else np.empty(0, np.int64)
        # mean-square displacement between frames
        unw = [s.unwrapped for s in snaps]
        if all(u is not None for u in unw):
            if run.oscillatory:
                cyc = np.array([s.cycle for s in snaps])
                strobe = np.nonzero(np.abs(cyc - np.rint(cyc)) < 1e-6)[0]
                if strobe.size >= 2 and np.allclose(np.diff(np.rint(cyc[strobe])), 1.0):
                    self._msd = MeanSquareDisplacement((0, 1, 2), self.reversible_threshold).compute(
                        np.stack([unw[k] for k in strobe]), lag_unit=1.0)
            else:
                st = np.array([s.strain_total for s in snaps])
                if st.size >= 3:
                    d = np.diff(st)
                    if np.all(d > 0) and np.ptp(d) <= 1e-6 * d.mean() + 1e-12:
                        self._msd = MeanSquareDisplacement((1, 2), self.reversible_threshold).compute(
                            np.stack(unw), lag_unit=float(d.mean()))

    # ------------------------------------------------------------------ results
    @computed_property
    def run(self) -> RunDir:
        return self._run

    @computed_property
    def rheology(self) -> SteadyShearRheology | OscillatoryShearRheology | None:
        """The run's rheology; for a segmented run that of its last segment with a viscosity
        (None without one)."""
        return self._rheology

    @computed_property
    def segments(self) -> SegmentStatistics | None:
        """Per-segment statistics of a stress, reversal or sequence run (None otherwise)."""
        return self._segments

    @computed_property
    def reversal(self):
        """The :class:`~rheodem.analysis.protocol.ReversalTransient` after the first reversal of
        a segmented run (None without one)."""
        return self._reversal

    @computed_property
    def gaps(self) -> GapDistribution | None:
        return self._gaps

    @computed_property
    def fabric(self) -> Fabric | None:
        return self._fabric

    @computed_property
    def contacts(self) -> ContactStatistics | None:
        return self._contacts

    @computed_property
    def clusters(self) -> Hydroclusters | None:
        """Hydroclusters of the last analysed frame."""
        return self._clusters

    @computed_property
    def last_snapshot(self) -> Snapshot | None:
        """The last analysed frame (the one :attr:`clusters` refers to)."""
        return self._last_snapshot

    @computed_property
    def msd(self) -> MeanSquareDisplacement | None:
        return self._msd

    @computed_property
    def frames_used(self) -> list[int]:
        return self._frames_used

    @computed_property
    def warnings(self) -> list[str]:
        return self._warnings

    @computed_property
    def sr_repl(self) -> float | None:
        """Sr_repl from run.json (or b rate / F_r from the configuration), None without repulsion."""
        run = self._run
        v = run.meta.get("groups", {}).get("sr_repl")
        if v is not None:
            return float(v)
        rep = run.config.get("repulsion")
        if rep and rep.get("force"):
            return relative_shear_rate(rep["force"], run.reference_rate, self._prefactor())
        return None

    def _prefactor(self) -> float:
        run = self._run
        c = run.meta.get("groups", {}).get("sr_prefactor")
        if c is None:
            c = run.config.get("groups", {}).get("sr_prefactor", 1e-3)
        return float(c)

    @computed_property
    def adhesive_force(self) -> float | None:
        """F_a = A abar/(12 <h>^2 + 12 eps^2) with the measured median gap (None without attraction).

        abar is the median harmonic-mean radius of the pooled interacting pairs (1 for
        a monodisperse suspension); eps = config epsilon x abar.
        """
        att = self._run.config.get("attraction")
        if not att or att.get("hamaker") is None or self._gaps is None or not self._gaps.gaps.size:
            return None
        return adhesive_force_scale(att["hamaker"], self._gaps.median_gap, att.get("epsilon", 0.1),
                                    self._gaps.median_abar)

    @computed_property
    def sr_attr(self) -> float | None:
        """Sr_attr = b rate / F_a, b = 6 pi mu a^2 c (a = 1), rate = gamma_dot or gamma0 omega."""
        fa = self.adhesive_force
        if fa is None:
            return None
        return relative_shear_rate(fa, self._run.reference_rate, self._prefactor())

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (non-finite numbers as None).

        Keys (relative viscosities are stress / (mu rate); lengths in a):

        - always: ``path, flow, n_particles, volume_fraction, reference_rate, strain``
          (accumulated strain reached), ``steady``, ``budget`` (contribution -> share of
          eta_r or eta'), ``budget_values`` (contribution -> {value, err}), ``sr_repl``,
          ``sr_attr``, ``adhesive_force`` (F_a), ``mean_overlap``, ``n_frames_used``,
          ``warnings``.
        - SS: ``eta_r, eta_r_err, eta_r_slope, eta_r_slope_err, n1, n1_err, n2, n2_err,
          pressure, pressure_err, discarded_strain, n_samples``.
        - stress, reversal, sequence: the SS keys of the last segment with a viscosity (a stress
          run: its only one), ``segments`` (one dict per segment: control, imposed value, times,
          strains, ``mean_rate``, ``mean_stress``, ``eta_r``, ``eta_r_err``, under imposed stress
          ``rate``, ``rate_err``), ``reversal`` (the transient after a reversal: ``eta_before``,
          ``eta_jump``, ``eta_min``, ``strain_min``, ``recovery_strain_50``, ``_90``,
          ``eta_after``, the series ``strain``, ``eta``; else None); a stress run also
          ``shear_stress`` (code units) and ``rate``, ``rate_err`` (sigma / eta_r).
        - OS: ``strain_amplitude, angular_frequency, n_cycles, window_cycles``, ``eta_prime,
          eta_double_prime, eta_star`` each with ``_err``, ``_slope``, ``_slope_err``;
          ``i3_i1, i3_i1_err``, ``per_cycle`` (gamma_tot, eta_prime, eta_double_prime,
          eta_star, i3_i1 lists), ``budget_double_prime``.
        - with a trajectory: ``median_gap, median_abar, pairs_per_frame, gap_histogram``
          ({edges, counts}), ``fabric`` (<nn>), ``fabric_rr`` (<rr>), ``fabric_xy_zero_strain``
          (+ ``_err``), ``fabric_rr_xy_zero_strain``, ``max_overlap, contact_number``,
          ``largest_cluster_fraction`` (mean over the window frames),
          ``largest_cluster_fraction_last, n_clusters, spanning_cluster`` (last frame),
          ``spanning_fraction`` (of frames), ``cluster_size_distribution`` ({sizes, counts},
          pooled); with equally spaced frames ``msd_one_lag, msd_lag, msd_lag_unit,
          msd_dims, diffusivity`` and (OS) ``reversible``.
        Without a trajectory ``median_gap`` and ``largest_cluster_fraction`` are None and
        ``mean_overlap`` comes from the stress log.
        """
        if not self._called_compute:
            raise AttributeError("RunAnalysis.to_dict: call compute() first")
        run, rh = self._run, self._rheology
        d: dict[str, Any] = {"path": str(run.path), "flow": run.flow,
                             "n_particles": run.n_particles, "volume_fraction": _f(run.volume_fraction),
                             "reference_rate": _f(run.reference_rate)}
        if isinstance(rh, OscillatoryShearRheology):
            d.update(strain_amplitude=_f(rh.strain_amplitude), angular_frequency=_f(rh.angular_frequency),
                     n_cycles=rh.n_cycles, window_cycles=rh.window_cycles,
                     strain=_f(run.stress["strain_total"][-1]))
            for name, p in (("eta_prime", rh.eta_prime_plateau), ("eta_double_prime", rh.eta_double_prime_plateau),
                            ("eta_star", rh.eta_star_plateau)):
                d[name] = _f(p.mean)
                d[f"{name}_err"] = _f(p.err)
                d[f"{name}_slope"] = _f(p.slope)
                d[f"{name}_slope_err"] = _f(p.slope_err)
            i3 = rh.i3_i1_plateau
            d["i3_i1"] = None if i3 is None else _f(i3.mean)
            d["i3_i1_err"] = None if i3 is None else _f(i3.err)
            d["per_cycle"] = {"gamma_tot": rh.gamma_tot.tolist(), "eta_prime": rh.eta_prime.tolist(),
                              "eta_double_prime": rh.eta_double_prime.tolist(),
                              "eta_star": rh.eta_star.tolist(),
                              "i3_i1": [_f(v) for v in rh.i3_i1]}
            d["budget_double_prime"] = {c: _f(s.share) for c, s in rh.budget_double_prime.items()}
        elif rh is None:
            d.update(strain=_f(run.stress["strain_total"][-1]), eta_r=None, eta_r_err=None)
        else:
            d.update(strain=_f(run.stress["strain_total"][-1]), discarded_strain=_f(rh.discarded_strain),
                     n_samples=int(rh.eta_series.size - rh.start))
            d["eta_r"], d["eta_r_err"] = _f(rh.eta_r.mean), _f(rh.eta_r.err)
            d["eta_r_slope"], d["eta_r_slope_err"] = _f(rh.steady_check.slope), _f(rh.steady_check.slope_err)
            for name in ("n1", "n2", "pressure"):
                b = getattr(rh, name)
                d[name] = None if b is None else _f(b.mean)
                d[f"{name}_err"] = None if b is None else _f(b.err)
        if self._segments is not None:
            d["segments"] = [r.to_dict() for r in self._segments.results]
            d["reversal"] = self._reversal.to_dict() if self._reversal is not None else None
            if run.flow == "stress":
                sig = run.shear_stress
                d["shear_stress"] = _f(sig)
                first = self._segments.results[0] if self._segments.results else None
                d["rate"] = _f(first.rate) if first is not None else None
                d["rate_err"] = _f(first.rate_err) if first is not None else None
        drift = self._drift
        d["steady"] = bool(rh.steady and (drift is None or drift.steady)) if rh is not None else None
        d["window_steady"] = bool(rh.steady) if rh is not None else None
        d["slow_drift"] = drift.as_dict() if drift is not None else None
        d["stop"] = run.meta.get("stop")
        d["activity"] = self._activity_summary()
        budget = rh.budget if rh is not None else {}
        d["budget"] = {c: _f(s.share) for c, s in budget.items()}
        d["budget_values"] = {c: {"value": _f(s.value), "err": _f(s.err)} for c, s in budget.items()}
        d["sr_repl"] = _f(self.sr_repl)
        d["sr_attr"] = _f(self.sr_attr)
        d["adhesive_force"] = _f(self.adhesive_force)
        d["n_frames_used"] = len(self._frames_used)
        if self._gaps is not None:
            g, fab, con = self._gaps, self._fabric, self._contacts
            d["median_gap"] = _f(g.median_gap)
            d["median_abar"] = _f(g.median_abar)
            d["pairs_per_frame"] = _f(g.pairs_per_frame.mean())
            d["gap_histogram"] = {"edges": g.bin_edges.tolist(), "counts": g.histogram.tolist()}
            d["fabric"] = [[_f(v) for v in row] for row in fab.mean_nn]
            d["fabric_rr"] = [[_f(v) for v in row] for row in fab.mean_rr]
            zr = fab.rr_xy_at_zero_strain
            d["fabric_rr_xy_zero_strain"] = None if zr is None else _f(zr.mean)
            z = fab.xy_at_zero_strain
            d["fabric_xy_zero_strain"] = None if z is None else _f(z.mean)
            d["fabric_xy_zero_strain_err"] = None if z is None else _f(z.err)
            d["mean_overlap"] = _f(con.mean_overlap)
            d["max_overlap"] = _f(con.max_overlap)
            d["contact_number"] = _f(con.mean_contact_number)
            d["largest_cluster_fraction"] = _f(self._cluster_frac.mean())
            d["largest_cluster_fraction_last"] = _f(self._clusters.largest_cluster_fraction)
            d["n_clusters"] = int(self._clusters.n_clusters)
            d["spanning_cluster"] = bool(self._clusters.spans)
            d["spanning_fraction"] = _f(self._cluster_spans.mean())
            s, c = np.unique(self._cluster_sizes, return_counts=True)
            d["cluster_size_distribution"] = {"sizes": s.tolist(), "counts": c.tolist()}
        else:
            d.update(median_gap=None, mean_overlap=self._overlap_from_log(), largest_cluster_fraction=None)
        if self._msd is not None:
            d["msd_one_lag"] = _f(self._msd.msd_one_lag)
            d["msd_lag_unit"] = "cycle" if run.oscillatory else "strain"
            d["msd_lag"] = _f(self._msd.lags[1])
            d["msd_dims"] = "xyz" if run.oscillatory else "yz"
            d["reversible"] = bool(self._msd.reversible) if run.oscillatory else None
            d["diffusivity"] = _f(self._msd.diffusivity)
        d["warnings"] = list(self._warnings) + list(run.meta.get("warnings", []))
        return d

    def _activity_summary(self) -> dict[str, Any] | None:
        """The stroboscopic activity of an OS run (activity.csv): its last cycle, and the first
        cycle with no interaction at any step (None when never)."""
        a = self._activity
        if a is None or a["cycle"].size == 0:
            return None
        quiet = np.nonzero(a["absorbing"] > 0)[0]
        last = {k: _f(v[-1]) for k, v in a.items()}
        return {"last": last, "first_quiet_cycle": int(a["cycle"][quiet[0]]) if quiet.size else None,
                "cycles": int(a["cycle"].size)}

    def _overlap_from_log(self) -> float | None:
        """Mean overlap from the stress log (contact-weighted over the window), as a fallback."""
        s = self._run.stress
        if "mean_overlap" not in s or "n_contacts" not in s:
            return None
        rh = self._rheology
        if rh is None:
            return None
        if isinstance(rh, SteadyShearRheology) and self._run.segmented:
            idx = np.nonzero(np.asarray(s["segment"]) == self._main_segment)[0]
            sel = idx[rh.start:]
        elif isinstance(rh, SteadyShearRheology):
            sel = slice(rh.start, None)
        else:
            sel = s["t"] >= rh.window_start_time
        w = s["n_contacts"][sel]
        return _f((s["mean_overlap"][sel] * w).sum() / w.sum()) if w.sum() > 0 else 0.0

    def format(self) -> str:
        """Readable multi-line summary."""
        d = self.to_dict()

        def pm(v, e, fmt="{:.4g}"):
            if v is None:
                return "n/a"
            return fmt.format(v) + ("" if e is None else " ± " + fmt.format(e))

        lines = [f"run: {d['path']}", f"flow: {d['flow']}  N = {d['n_particles']}  phi = {d['volume_fraction']}"]
        if d["flow"] == "oscillatory":
            lines.append(f"gamma0 = {d['strain_amplitude']:g}  omega = {d['angular_frequency']:g}  "
                         f"whole cycles: {d['n_cycles']}  (gamma_tot = {4 * d['strain_amplitude'] * d['n_cycles']:g})")
            lines.append(f"plateau over the last {d['window_cycles']} cycles:")
            lines.append(f"  eta'   = {pm(d['eta_prime'], d['eta_prime_err'])}")
            lines.append(f"  eta''  = {pm(d['eta_double_prime'], d['eta_double_prime_err'])}")
            lines.append(f"  |eta*| = {pm(d['eta_star'], d['eta_star_err'])}")
            lines.append(f"  I3/I1  = {pm(d['i3_i1'], d['i3_i1_err'])}")
        elif d.get("eta_r") is not None:
            where = "" if d["flow"] in ("steady", "stress") else " (last segment with a viscosity)"
            lines.append(f"strain: {d['strain']:.4g}  transient discarded: {d['discarded_strain']:.4g}{where}")
            lines.append(f"  eta_r = {pm(d['eta_r'], d['eta_r_err'])}")
            if d["flow"] == "stress":
                lines.append(f"  imposed sigma_xy = {d['shear_stress']:.6g}   rate = sigma / eta_r = "
                             f"{pm(d['rate'], d['rate_err'])}")
            lines.append(f"  N1/(mu gd) = {pm(d['n1'], d['n1_err'])}   N2/(mu gd) = {pm(d['n2'], d['n2_err'])}   "
                         f"Pi/(mu gd) = {pm(d['pressure'], d['pressure_err'])}")
        if d.get("segments") is not None and d["flow"] != "stress":
            lines.append("segments:")
            for sg in d["segments"]:
                imposed = (f"sigma = {sg['shear_stress']:.4g}" if sg["control"] == "stress"
                           else f"rate = {sg['shear_rate']:.4g}")
                eta = f"eta_r = {pm(sg['eta_r'], sg['eta_r_err'])}" if sg["eta_r"] is not None else "eta_r n/a"
                lines.append(f"  {sg['index']} {sg['label']:<12s} {imposed:<16s} t {sg['t0']:.4g}..{sg['t1']:.4g}  "
                             f"strain {sg['strain0']:+.4g}..{sg['strain1']:+.4g}  mean rate {sg['mean_rate']:.4g}  "
                             f"{eta}" + ("" if sg["complete"] else "  (incomplete)"))
        rev = d.get("reversal")
        if rev is not None:
            lines.append(f"reversal: eta_r before = {pm(rev['eta_before'], rev['eta_before_err'])}, just after = "
                         f"{rev['eta_jump']:.4g}, minimum {rev['eta_min']:.4g} at strain {rev['strain_min']:.3g}, "
                         f"plateau after = {pm(rev['eta_after'], rev['eta_after_err'])}")
            r50, r90 = rev["recovery_strain_50"], rev["recovery_strain_90"]
            lines.append("  recovered 50 % / 90 % of the way back at strain "
                         f"{'n/a' if r50 is None else f'{r50:.3g}'} / {'n/a' if r90 is None else f'{r90:.3g}'}")
        stop = d.get("stop")
        absorbed = bool(stop and stop.get("reason") == "absorbing")
        if d["steady"] is not None:
            sd = d.get("slow_drift")
            if absorbed:
                verdict = ("absorbing state (the last cycle is exact; the window above still holds the approach "
                           "to it)")
            elif d["steady"]:
                verdict = "yes"
            elif not d["window_steady"]:
                verdict = "NO (significant drift over the window)"
            elif sd is not None and sd["drift"] is None:
                verdict = "NO (shorter than twice the window: no earlier window to compare with)"
            else:
                verdict = "NO (drift slower than the window: the last window differs from the one at n/2)"
            lines.append(f"steady: {verdict}")
            if sd is not None and sd["drift"] is not None and not absorbed:
                unit = "cycle" if d["flow"] == "oscillatory" else "unit strain"
                tau = sd["tau_lower_bound"]
                lines.append(f"  drift {sd['drift']:+.3g} ± {sd['drift_err']:.2g} per {unit} (last window against "
                             f"{sd['half_window'][0]:g}..{sd['half_window'][1]:g}); |drift| < {sd['drift_bound']:.3g}: "
                             f"relaxation to 1 + 2.5 phi, if any, takes > "
                             f"{'inf' if tau is None else f'{tau:.3g}'} {unit}s")
        if absorbed:
            lines.append(f"stopped absorbing after cycle {stop.get('cycle', 0):.0f}: no pair in range and no contact at "
                         "any step of the last cycle (eta' = 1 + 2.5 phi exactly)")
        act = d.get("activity")
        if act is not None:
            la = act["last"]
            lines.append(f"stroboscopic activity (cycle {la['cycle']:.0f}): active fraction {la['active_fraction']:.3g} "
                         f"(|dr| > threshold), interacting {la['interacting_fraction']:.3g} of N, "
                         f"{la['interacting_pairs']:.0f} distinct pairs, {la['pairs_h_out_start']:.0f} inside h_out at "
                         f"its start, MSD {la['msd']:.3g} a^2")
            if act["first_quiet_cycle"] is not None:
                lines.append(f"  first cycle with no interaction at any step: {act['first_quiet_cycle']}")
        what = "eta'" if d["flow"] == "oscillatory" else "eta_r"
        lines.append(f"stress budget (share of {what}):")
        for c, sh in d["budget"].items():
            v = d["budget_values"][c]
            lines.append(f"  {c:<20s} {pm(v['value'], v['err']):>24s}   "
                         f"{'n/a' if sh is None else f'{100 * sh:6.1f} %'}")
        if d.get("sr_repl") is not None:
            lines.append(f"Sr_repl = {d['sr_repl']:.4g}")
        if d.get("sr_attr") is not None:
            lines.append(f"Sr_attr = {d['sr_attr']:.4g}  (F_a = {d['adhesive_force']:.4g})")
        if d.get("median_gap") is not None:
            lines.append(f"microstructure ({d['n_frames_used']} frames):")
            lines.append(f"  median gap <h> = {d['median_gap']:.4g} a   pairs/frame = {d['pairs_per_frame']:.1f}")
            lines.append(f"  mean overlap = {d['mean_overlap']:.3g} a   contact number Z = {d['contact_number']:.3g}")
            fab = d["fabric"]
            if fab[0][1] is not None:
                lines.append(f"  fabric <nn>: xx {fab[0][0]:.4f} yy {fab[1][1]:.4f} zz {fab[2][2]:.4f} "
                             f"xy {fab[0][1]:+.4f}")
            if d.get("fabric_xy_zero_strain") is not None:
                lines.append(f"  <nn>_xy at zero strain = {pm(d['fabric_xy_zero_strain'], d['fabric_xy_zero_strain_err'])}")
            lines.append(f"  hydroclusters: largest = {100 * d['largest_cluster_fraction']:.1f} % of N, "
                         f"{d['n_clusters']} clusters in the last frame, "
                         f"spanning in {100 * d['spanning_fraction']:.0f} % of frames")
        elif d.get("mean_overlap") is not None:
            lines.append(f"mean overlap (stress log) = {d['mean_overlap']:.3g} a")
        if d.get("msd_one_lag") is not None:
            if d["flow"] == "oscillatory":
                rev = "reversible" if d["reversible"] else "irreversible"
                lines.append(f"  stroboscopic MSD per cycle = {d['msd_one_lag']:.3g} a^2  -> {rev}")
            else:
                lines.append(f"  MSD in y, z over strain {d['msd_lag']:.3g} = {d['msd_one_lag']:.3g} a^2   "
                             f"D_yz = {d['diffusivity']:.3g} a^2 per unit strain")
        for w in d["warnings"]:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def analyze_run(path: str | Path | RunDir, **settings: Any) -> RunAnalysis:
    """Analyse a run directory; ``settings`` are those of :class:`RunAnalysis`."""
    return RunAnalysis(**settings).compute(path)


def run_slow_drift(run: RunDir, rh, window: int) -> SlowDrift | None:
    """The slow-drift test (:mod:`rheodem.analysis.drift`) of a run's rheology: eta' per cycle
    (OS, at the 97.5 % level of the eta'/eta'' pair) or eta_r against strain (SS), with the
    floor 1 + 2.5 phi; None without a rheology or a whole cycle."""
    if rh is None:
        return None
    floor = 1.0 + 2.5 * float(run.volume_fraction)
    if isinstance(rh, OscillatoryShearRheology):
        if rh.n_cycles == 0:
            return None
        return slow_drift(rh.eta_prime, np.arange(1, rh.n_cycles + 1, dtype=np.float64), window, floor, level=0.975)
    return slow_drift(rh.eta_series, rh.strain, float(window), floor)


def summarize_run(run_dir, window: int = 10) -> str:
    """One-line rheology summary of a run directory from its stress log (no trajectory).

    SS: ``eta_r`` with its block-averaged error after the automatic transient; OS:
    ``eta'``, ``eta''`` and ``|eta*|`` over the last ``window`` cycles. Used by
    ``rheodem run`` at the end of a run; problems (e.g. no whole cycle yet) are
    reported in the returned text rather than raised.
    """
    try:
        run = RunDir(run_dir)
        steady_txt = lambda ok: "steady" if ok else "NOT steady (drifting)"  # noqa: E731
        if run.oscillatory:
            o = OscillatoryShearRheology(run.strain_amplitude, run.angular_frequency, window=window)
            o.compute(run.stress)
            p1, p2, ps = o.eta_prime_plateau, o.eta_double_prime_plateau, o.eta_star_plateau
            stop = (run.meta.get("stop") or {}).get("reason")
            if stop == "absorbing":
                verdict = "absorbing state: the last cycle is exact"
            elif not o.steady:
                verdict = steady_txt(False)
            else:  # the window shows no drift; the slow-drift test asks for more
                d = run_slow_drift(run, o, window)
                verdict = ("no drift over the window; fewer than two windows to test a slower one"
                           if d is None or not math.isfinite(d.drift) else
                           "steady" if d.steady else "NOT steady (drifting slower than the window)")
            return (f"{run.path}: |eta*| = {ps.mean:.4g} ± {ps.err:.2g}, eta' = {p1.mean:.4g} ± {p1.err:.2g}, "
                    f"eta'' = {p2.mean:.4g} ± {p2.err:.2g} (last {o.window_cycles} of {o.n_cycles} cycles, "
                    f"{verdict})")
        if run.segmented:  # one viscosity per segment: the rows of a reversal or a creep do not mix
            res = SegmentStatistics(run.segment_meta).compute(run.stress).results
            parts = [f"{r.label} " + (f"eta_r = {r.eta_r:.4g} ± {r.eta_r_err:.2g}" if r.eta_r is not None
                                      else f"mean rate {r.mean_rate:.4g}") for r in res]
            return f"{run.path}: " + "; ".join(parts)
        s = SteadyShearRheology().compute(run.stress)
        return (f"{run.path}: eta_r = {s.eta_r.mean:.4g} ± {s.eta_r.err:.2g} (strain {s.discarded_strain:.3g} "
                f"to {s.strain[-1]:.3g}, {steady_txt(s.steady)})")
    except (RunDirError, ValueError, KeyError) as exc:
        return f"{run_dir}: no rheology summary ({exc})"
