"""The reversibility threshold of oscillatory shear from sweep tables.

Tables in (``rheodem collect``: the result rows and the per-cycle table of the threshold
sweeps, ``examples/threshold/threshold_*.toml``, or any OS sweep with the stroboscopic
record), numbers out; :mod:`rheodem.figures.threshold` draws them.

- :func:`threshold_cases`: one :class:`ThresholdCase` per OS case: its amplitude, kind
  (repulsive / none / adhesive) and Sr, packing, per-cycle eta' and activity, how it
  stopped, and :func:`rheodem.analysis.threshold.activity_relaxation` (state and tau from
  the gradient diffusivity D_yy, the active fraction), with the last window's eta' and
  contact share;
- :func:`estimate_threshold`: :class:`rheodem.analysis.threshold.ThresholdEstimate` of the
  cases of one kind;
- :func:`relaxation_times`: per amplitude and side of gamma_c, the relaxation time that
  :class:`rheodem.analysis.threshold.RelaxationLaw` fits (below: the packings' time to the
  quiet state; above: the approach of their mean D_yy(n) to the active plateau);
- :func:`relaxation_law`: those times fitted to tau ~ |gamma0 - gamma_c|^-nu on both sides;
- :func:`active_stationarity`: the early window of the active runs against their last 50
  cycles (does a 21-cycle steady stop see the plateau of the diffusive state?);
- :func:`amplitude_table`: per amplitude, the ensemble (mean, standard error over
  packings) of the last-window eta', |eta*|, contact share, active fraction and D_yy, and the states;
- :func:`phase_points`: the runs of the (gamma0, Sr) phase map, from these cases, the
  relaxation law's table and adhesive sweep rows;
- :func:`steady_viscosity`, :func:`steady_fits`: Fig. 2 in the steady state (runs above
  gamma_c that passed the drift test), ensemble points and their power-law and two-regime fits;
- the study's record (``examples/threshold/results/``): :func:`write_cases_csv`
  (``threshold_cases.csv``, a row per run with its state, tau and cost) and
  :func:`write_cycles_csv` (``threshold_cycles.csv``, every cycle of every run) write it;
  :func:`archived_cases` and :func:`archived_costs` read it back, so that a study whose raw
  sweep directories are gone keeps its runs (the same :func:`threshold_cases`, hence the
  same relaxation, state and tau to the tables' printed precision).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from rheodem.analysis.threshold import (D_MIN, REVERSIBLE, STATES, ActivityRelaxation, RelaxationLaw,
                                       ThresholdEstimate, activity_relaxation, plateau_approach)
from rheodem.sweep.relaxation_study import packing_label
from rheodem.sweep.series import _viscosity

__all__ = ["ThresholdCase", "threshold_cases", "active_stationarity", "estimate_threshold", "amplitude_table", "quiet_cycle", "phase_points", "PHASES",
           "relaxation_times", "relaxation_law",
           "steady_viscosity", "steady_fits", "write_cases_csv", "write_cycles_csv", "archived_cases", "archived_costs",
           "cost_per_cycle", "fmt", "CASES_COLUMNS", "CYCLES_COLUMNS", "RECORD_ACTIVITY", "MISSING",
           "STEADY_COLUMNS", "write_steady_csv", "archived_steady_rows"]


@dataclass
class ThresholdCase:
    """One OS case of a threshold sweep (eta values relative, cycles 1-based)."""

    case: str
    kind: str
    sr: float | None
    gamma0: float
    packing: str
    phi: float
    status: str | None
    stop_reason: str | None
    eta_prime: np.ndarray
    eta_star: np.ndarray
    contact_share: np.ndarray
    relaxation: ActivityRelaxation
    activity: dict[str, np.ndarray] = field(default_factory=dict)
    window: int = 10

    def last(self, values: np.ndarray) -> tuple[float, float]:
        """Mean and standard error of ``values`` over the last window."""
        v = np.asarray(values, float)[-self.window:]
        v = v[np.isfinite(v)]
        if v.size == 0:
            return math.nan, math.nan
        return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan


def threshold_cases(rows: list[dict[str, Any]], cycles, window: int = 10, d_min: float = D_MIN) -> list[ThresholdCase]:
    """The OS cases of ``rows`` that have an activity record, with their state and relaxation
    (running cases too: their whole cycles are valid, and they are relaxing unless steady;
    a run not finished with fewer than ``window`` whole cycles is left out: every run from a
    random packing starts diffusive, so its first cycles say nothing of its state).

    ``cycles``: a :class:`rheodem.sweep.tables.CycleTable` (the contact share of eta' from its
    ``eta_prime_contact``, or its ``contact_share`` column where it has one)."""
    by_row = {r.get("case"): r for r in rows}
    out: list[ThresholdCase] = []
    for case, idx in cycles.by_case().items():
        meta = cycles.case_constants(idx)
        row = by_row.get(case) or {}
        if meta.get("flow", "oscillatory") != "oscillatory" or "active_fraction" not in cycles:
            continue
        n = np.asarray(cycles["n"][idx], np.float64)
        order = np.argsort(n, kind="stable")
        n = n[order]
        act = {c: np.asarray(cycles[c][idx], np.float64)[order]
               for c in ("active_fraction", "msd", "msd_y", "msd_z", "interacting_fraction", "max_contacts",
                         "max_forced_pairs", "absorbing") if c in cycles}
        f = act.get("active_fraction")
        if f is None:
            continue
        # a row whose previous cycle has none spans two cycles (the kernels could run past a
        # cycle start at large times before on_sample_grid, rheodem.integrators.overdamped.integrator):
        # not a per-cycle value, left out
        have = np.isfinite(f)
        prev_ok = np.concatenate([[True], have[:-1]]) & np.concatenate([[True], np.diff(n) == 1])
        ok = have & prev_ok
        if not ok.any():
            continue
        e1 = np.asarray(cycles["eta_prime"][idx], np.float64)[order]
        es = np.asarray(cycles["eta_star"][idx], np.float64)[order]
        if "contact_share" in cycles:  # the study's record keeps the share itself (archived_cases)
            share = np.asarray(cycles["contact_share"][idx], np.float64)[order]
        else:
            ec = np.zeros_like(e1)
            if "eta_prime_contact" in cycles:
                ec = np.asarray(cycles["eta_prime_contact"][idx], np.float64)[order]
            share = np.where(e1 > 0, ec / e1, np.nan)
        reason = row.get("stop_reason")
        status = row.get("status")
        my = act.get("msd_y")
        if my is None:
            continue
        ok &= np.isfinite(my)
        if not ok.any() or (status != "finished" and int(ok.sum()) < window):
            continue
        rel = activity_relaxation(n[ok], my[ok], reason, f[ok], window=window, d_min=d_min)
        phi = row.get("volume_fraction")
        kind = meta.get("kind") or "none"
        sr = meta.get("sr_attr") if kind == "adhesive" else meta.get("sr_repl")
        out.append(ThresholdCase(case, kind, None if sr is None else float(sr), float(meta["strain_amplitude"]),
                                 packing_label({**meta, **row}), float(phi) if phi is not None else 0.40, status,
                                 reason, e1, es, share, rel, act, window))
    return out


def estimate_threshold(cases: Sequence[ThresholdCase], kind: str, n_bootstrap: int = 1000) -> ThresholdEstimate | None:
    """gamma_c of the cases of one ``kind`` (None when there are none)."""
    sel = [c for c in cases if c.kind == kind]
    if not sel:
        return None
    r = [c.relaxation for c in sel]
    return ThresholdEstimate(n_bootstrap=n_bootstrap).compute(
        [c.gamma0 for c in sel], np.array([c.packing for c in sel], dtype=object),
        np.array([x.state for x in r], dtype=object), [x.d_yy for x in r])


def _ens(values: list[float]) -> tuple[float | None, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return None, None
    return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else None)


def quiet_cycle(case: ThresholdCase, level: float = D_MIN, span: int = 5) -> int | None:
    """How long a run took to go quiet: the last cycle whose trailing ``span``-cycle mean of
    D_yy = <dy^2>/2 [a^2/cycle] exceeds ``level`` (the activity threshold; 0 when no cycle
    does), or None when the run never went quiet (its final ``span`` cycles are above: censored
    at its length). A first-passage time that sees intermittent bursts (a run that falls below
    ``level`` and bursts again counts from its last burst), unlike tau, which fits the decay of
    the whole series. Cycles are the positions of the run's series (cycles without an activity
    row are left out of the means)."""
    d = 0.5 * np.asarray(case.activity.get("msd_y", ()), np.float64)  # index k: cycle k + 1
    ok = np.isfinite(d)
    if not ok.any():
        return None
    # trailing means over the cycles that have a row (a cycle without one is left out, not zero)
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, d, 0.0))])
    m = np.concatenate([[0], np.cumsum(ok)])
    k = np.arange(1, d.size + 1)
    lo = np.maximum(k - span, 0)
    cnt = m[k] - m[lo]
    mean = np.where(cnt > 0, (c[k] - c[lo]) / np.maximum(cnt, 1), 0.0)
    above = np.flatnonzero(mean > level)
    if above.size and above[-1] == d.size - 1:
        return None
    return int(above[-1] + 1) if above.size else 0


def amplitude_table(cases: Sequence[ThresholdCase], kind: str) -> list[dict[str, Any]]:
    """Per amplitude of one kind: the states and the ensemble over packings of the last
    window's eta', |eta*|, contact share of eta', active fraction, D_yy and tau, and each
    packing's time to the quiet state (:func:`quiet_cycle`)."""
    sel = [c for c in cases if c.kind == kind]
    out = []
    for g in sorted({c.gamma0 for c in sel}):
        cs = [c for c in sel if c.gamma0 == g]
        row: dict[str, Any] = {"gamma0": g, "runs": len(cs), "packings": sorted({c.packing for c in cs}),
                               "states": {s: sum(c.relaxation.state == s for c in cs) for s in STATES},
                               "cycles": [c.relaxation.cycles for c in cs]}
        for name, vals in (("eta_prime", [c.last(c.eta_prime)[0] for c in cs]),
                           ("eta_star", [c.last(c.eta_star)[0] for c in cs]),
                           ("contact_share", [c.last(c.contact_share)[0] for c in cs]),
                           ("f_last", [c.relaxation.f_last for c in cs]),
                           ("d_yy", [c.relaxation.d_yy for c in cs]),
                           ("log10_tau", [math.log10(c.relaxation.tau) if c.relaxation.tau > 0 else None for c in cs])):
            m, e = _ens(vals)
            row[name], row[name + "_err"] = m, e
        row["tau_censored"] = sum(c.relaxation.tau_censored for c in cs)
        # the time to the quiet state per packing (None: not quiet at its end, censored at its length)
        row["quiet_cycle"] = [quiet_cycle(c) for c in cs]
        out.append(row)
    return out


def relaxation_times(cases: Sequence[ThresholdCase], kind: str) -> list[dict[str, Any]]:
    """The relaxation time of each amplitude of one ``kind``, on each side it has runs of.

    - ``"below"``, from the reversible packings (absorbing or quiet): the geometric mean of
      their times to the quiet state (:func:`quiet_cycle`), with the standard error of its
      logarithm over packings. It is a bound (``bound``): a lower one when a packing of the
      amplitude is still relaxing at its end, an upper one when a packing was quiet from the
      first cycles (time 0: faster than the 5-cycle mean resolves; ``tau`` None when all were);
    - ``"above"``, from the active packings: the approach of their mean D_yy(n) (over the
      cycles all of them ran) to its plateau (:func:`rheodem.analysis.threshold.plateau_approach`),
      ``tau`` with its fit error as the log error; a bound when the approach is not resolved
      (``tau`` None: faster than a cycle, or its fit error as large as itself) or when a
      packing of the amplitude is still relaxing.

    A relaxing packing counts on neither side (its state is not known), but makes both sides'
    times bounds. Each row: gamma0, side, tau [cycles], log_tau_err, bound, packings, times (per
    packing, below), undecided (relaxing packings), method; above also the cycles averaged, the
    first cycle's mean D_yy and the fitted plateau [a^2/cycle]."""
    sel = [c for c in cases if c.kind == kind]
    out: list[dict[str, Any]] = []
    for g in sorted({c.gamma0 for c in sel}):
        cs = [c for c in sel if c.gamma0 == g]
        undecided = sum(c.relaxation.state == "relaxing" for c in cs)
        rev = [c for c in cs if c.relaxation.state in REVERSIBLE]
        act = [c for c in cs if c.relaxation.state == "active"]
        if rev:
            q = [quiet_cycle(c) for c in rev]
            known = [float(v) for v in q if v is not None and v > 0]
            tau = err = math.nan
            if known:
                logs = np.log(known)
                tau = float(math.exp(logs.mean()))
                err = float(logs.std(ddof=1) / math.sqrt(logs.size)) if logs.size > 1 else math.nan
            out.append({"gamma0": g, "side": "below", "tau": tau if math.isfinite(tau) else None,
                        "log_tau_err": err if math.isfinite(err) else None,
                        "bound": bool(undecided or len(known) < len(q)), "packings": [c.packing for c in rev],
                        "times": q, "undecided": undecided, "method": "time to the quiet state"})
        if act:
            m = min(c.activity["msd_y"].size for c in act)
            mean = np.mean([0.5 * np.asarray(c.activity["msd_y"][:m], float) for c in act], axis=0)
            ok = np.isfinite(mean)
            tau, err, d_inf = (plateau_approach(np.arange(1, m + 1)[ok], mean[ok]) if ok.sum() >= 4
                               else (math.nan, math.nan, math.nan))
            # resolved: a fitted decay known to better than its own size
            resolved = math.isfinite(tau) and math.isfinite(err) and err < tau
            out.append({"gamma0": g, "side": "above", "tau": tau if resolved else None,
                        "log_tau_err": err / tau if resolved else None,
                        "bound": bool(undecided or not resolved), "packings": [c.packing for c in act], "times": None,
                        "undecided": undecided, "cycles": int(m), "d_first": float(mean[0]),
                        "d_plateau": float(d_inf), "method": "approach of the mean D_yy to the active plateau"})
    return out


def relaxation_law(cases: Sequence[ThresholdCase], kind: str, estimate: ThresholdEstimate | None
                   ) -> dict[str, Any] | None:
    """:func:`relaxation_times` of one ``kind`` and their
    :class:`~rheodem.analysis.threshold.RelaxationLaw` about the estimate's gamma_c and interval
    (``{"times": rows, **law.to_dict()}``); None without cases or gamma_c."""
    rows = relaxation_times(cases, kind)
    if not rows or estimate is None or estimate.gamma_c is None:
        return None
    nan = math.nan
    law = RelaxationLaw().compute([r["gamma0"] for r in rows], [r["side"] for r in rows],
                                  [nan if r["tau"] is None else r["tau"] for r in rows],
                                  [nan if r["log_tau_err"] is None else r["log_tau_err"] for r in rows],
                                  [r["bound"] for r in rows], estimate.gamma_c, estimate.gamma_c_ci)
    return {"times": rows, **law.to_dict()}


def active_stationarity(cases: Sequence[ThresholdCase], early: tuple[int, int] = (11, 21), late: int = 50,
                        min_cycles: int = 60) -> list[dict[str, Any]]:
    """How well a steady stop on two 10-cycle windows sees the plateau of the diffusive state:
    for every active run of at least ``min_cycles`` cycles, eta' over cycles ``early`` (the
    window the 21-cycle steady stop ends on) against the last ``late`` cycles, and the
    least-squares slope of eta' after the early window [per cycle]. Each row: case, kind,
    gamma0, packing, cycles, ``early``/``late`` mean and standard error, ``change`` (late -
    early, relative to late), ``slope``."""
    out = []
    for c in cases:
        e = np.asarray(c.eta_prime, float)
        if c.relaxation.state != "active" or e.size < min_cycles:
            continue
        n = np.arange(1, e.size + 1)
        a = e[(n >= early[0]) & (n <= early[1])]
        b = e[-late:]
        after = n > early[1]
        ok = after & np.isfinite(e)
        out.append({"case": c.case, "kind": c.kind, "gamma0": c.gamma0, "packing": c.packing, "cycles": int(e.size),
                    "early": float(np.nanmean(a)), "early_err": float(np.nanstd(a, ddof=1) / math.sqrt(a.size)),
                    "late": float(np.nanmean(b)), "late_err": float(np.nanstd(b, ddof=1) / math.sqrt(b.size)),
                    "change": float((np.nanmean(b) - np.nanmean(a)) / np.nanmean(b)),
                    "slope": float(np.polyfit(n[ok], e[ok], 1)[0])})
    return out


# ------------------------------------------------------------------ phase map
#: States of the phase map: the threshold states, and for adhesive suspensions whether the
#: viscosity still rises (aggregating) or holds a plateau (steady).
PHASES = STATES + ("aggregating", "steady")


def phase_points(cases: Sequence[ThresholdCase] = (), law_rows: Sequence[dict[str, Any]] = (),
                 adhesive_rows: Sequence[dict[str, Any]] = (),
                 law_msd: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                 d_min: float = D_MIN) -> list[dict[str, Any]]:
    """The points of the (gamma0, Sr) phase map, one per run, coloured by ``n_state``, the
    cycles the run took to be in its state (``bound``: a lower bound, the run ended first):

    - threshold cases (:func:`threshold_cases`): their state and ``n_state``; repulsive ones at
      their Sr_repl, ones without repulsion with ``sr`` None (no repulsion: Sr_repl = infinity);
      adhesive ones ``aggregating`` unless their eta' passed the drift test (``steady``);
    - the relaxation law's cases (rows of ``law_cases.csv``: ``case``, ``gamma0``, ``sr_repl``,
      ``stop_reason``, ``n_absorbing``, ``cycles``): absorbing at their absorbing cycle;
      otherwise quiet from the cycle on which ``law_msd`` (per case: cycles and stroboscopic
      <dr^2>) gives D ~ <dr^2> / 6 below ``d_min`` for good (isotropic estimate of D_yy: the law
      tables keep the total), else relaxing at the cycles run (a lower bound);
    - adhesive sweep rows (``rheodem collect`` rows: ``strain_amplitude``, ``sr_attr``,
      ``stop_reason``, ``n_cycles``): ``steady`` when the run stopped on the drift test,
      ``aggregating`` when it reached its cap.

    Each point: ``panel`` ("repulsive" / "adhesive"), ``sr`` (None: no repulsion),
    ``gamma0``, ``state`` (:data:`PHASES`), ``n_state`` [cycles], ``bound``, ``source``,
    ``packing``, and for threshold cases ``case`` (the case hash: the record merges by it).
    """
    out: list[dict[str, Any]] = []
    for c in cases:
        r = c.relaxation
        if c.kind == "adhesive":
            st = "steady" if c.stop_reason == "steady" else "aggregating"
            out.append({"panel": "adhesive", "sr": c.sr, "gamma0": c.gamma0, "state": st, "n_state": float(r.cycles),
                        "bound": st != "steady", "source": "threshold", "packing": c.packing, "case": c.case})
        else:
            out.append({"panel": "repulsive", "sr": c.sr if c.kind == "repulsive" else None, "gamma0": c.gamma0,
                        "state": r.state, "n_state": r.n_state, "bound": bool(r.n_state_bound), "source": "threshold",
                        "packing": c.packing, "case": c.case})
    series = law_msd or {}
    for row in law_rows:
        st, n, bound = "relaxing", float(row["cycles"]), True
        if row.get("stop_reason") == "absorbing":
            st, n, bound = "absorbing", float(row["n_absorbing"]), False
        elif row.get("case") in series:
            nn, m = (np.asarray(v, float) for v in series[row["case"]])
            ok = np.isfinite(m)
            nn, d = nn[ok], m[ok] / 6.0
            if d.size and d[-1] < d_min:
                above = np.nonzero(d >= d_min)[0]
                st, bound = "quiet", False
                n = float(nn[above[-1] + 1]) if above.size else float(nn[0])
        out.append({"panel": "repulsive", "sr": float(row["sr_repl"]), "gamma0": float(row["gamma0"]), "state": st,
                    "n_state": n, "bound": bound, "source": "law", "packing": row.get("packing")})
    for row in adhesive_rows:
        sr = row.get("sr_attr")
        if sr is None or not math.isfinite(float(sr)):
            continue
        st = "steady" if row.get("stop_reason") == "steady" else "aggregating"
        n = row.get("n_cycles") or row.get("n_cycles_run")
        out.append({"panel": "adhesive", "sr": float(sr), "gamma0": float(row["strain_amplitude"]), "state": st,
                    "n_state": float(n) if n is not None else math.nan, "bound": st != "steady",
                    "source": "adhesive", "packing": row.get("packing")})
    return out


# ------------------------------------------------------------------ Fig. 2 in the steady state
#: The swept keys that set the force level of a steady Fig. 2 point (one point per value).
_FORCE_KEYS = ("repulsion.sr", "repulsion.force", "attraction.hamaker")


def _contact_share(row: dict[str, Any]) -> float | None:
    """The contacts' share (normal + tangential) of a run's stress budget, or None."""
    parts = [row.get(k) for k in ("budget.contact_normal", "budget.contact_tangential")]
    return None if any(v is None for v in parts) else float(sum(parts))


def steady_viscosity(rows: Sequence[dict[str, Any]], kind: str, flow: str) -> list[dict[str, Any]]:
    """The points of Fig. 2 in the steady state: per force level of one kind and flow, the
    ensemble over packings of |eta*| (OS) or eta_r (SS) and of the (measured) Sr.

    An OS run counts only when it stopped on the drift test over two windows
    (``stop_reason == "steady"``: its plateau is measured, not a value at a run length); the
    others are listed with ``steady`` False and left out of the ensemble. SS runs count when
    finished (their plateau is the analysis window of ``rheodem collect``).

    Each point: ``sr`` (mean over the counted packings), ``eta``, ``err`` (standard error over
    packings; with one packing the run's own plateau error), ``packings`` (counted), ``of``
    (runs), ``not_steady`` (runs left out), ``runs`` (per run: case, packing, eta, err, sr,
    stop_reason, counted, the contacts' share of the stress, and in OS the drift test's bound
    per cycle and the last cycle's D_yy = <dy^2>/2 [a^2 per cycle]).
    """
    from rheodem.sweep.tables import case_kind, relative_rate

    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        if case_kind(r) != kind or r.get("flow") != flow or r.get("status") != "finished":
            continue
        key = tuple(r.get(k) for k in _FORCE_KEYS)
        groups.setdefault(key, []).append(r)
    out = []
    for key, rs in groups.items():
        ok = [r for r in rs if _viscosity(r)[0] is not None and relative_rate(r)
              and (flow != "oscillatory" or r.get("stop_reason") == "steady")]
        rated = ok or [r for r in rs if relative_rate(r)]
        pt: dict[str, Any] = {"key": dict(zip(_FORCE_KEYS, key)), "of": len(rs), "packings": len(ok),
                              "not_steady": len(rs) - len(ok), "eta": math.nan, "err": math.nan,
                              "sr": float(np.exp(np.mean(np.log([relative_rate(r) for r in rated])))) if rated
                              else math.nan}
        counted = {id(q) for q in ok}
        pt["runs"] = []
        for r in sorted(rs, key=lambda r: str(r.get("packing"))):
            eta, err = _viscosity(r)
            pt["runs"].append({"case": r.get("case"), "packing": r.get("packing"), "eta": eta, "err": err,
                               "sr": relative_rate(r), "stop_reason": r.get("stop_reason"),
                               "counted": id(r) in counted,
                               "drift_bound": r.get("stop.drift.drift_bound") if flow == "oscillatory" else None,
                               "d_yy": (0.5 * r["activity.last.msd_y"] if r.get("activity.last.msd_y") is not None
                                        else None),
                               "contact_share": _contact_share(r)})
        if ok:
            eta = np.array([float(_viscosity(r)[0]) for r in ok])
            own = _viscosity(ok[0])[1]
            pt["eta"] = float(eta.mean())
            pt["err"] = float(eta.std(ddof=1) / math.sqrt(eta.size)) if eta.size > 1 else (
                float(own) if own is not None else math.nan)
        out.append(pt)
    return sorted(out, key=lambda p: p["sr"])


def steady_fits(points: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The rate dependence of steady Fig. 2 points: a power law eta ~ Sr^s over all points
    (weighted by their ensemble errors; slope, its 95 % interval), and the two-regime fit
    (:class:`rheodem.analysis.regimes.TwoRegimeFit`: preferred model, slope with its
    profile-likelihood interval, Sr_crit) when there are at least six force levels. The
    two-regime fit is made on the counted runs themselves (each packing at its own Sr,
    unweighted: the scatter between packings is the error; each regime must hold twice the
    most packings of a level, so that no regime is one level's packings), or on the points
    when they carry no runs; ``on`` says which ("runs" / "points")."""
    from rheodem.analysis.regimes import TwoRegimeFit
    from rheodem.analysis.statistics import power_law_fit

    pts = [p for p in points if math.isfinite(p.get("eta", math.nan)) and p["eta"] > 0]
    out: dict[str, Any] = {"points": len(pts)}
    if len(pts) < 2:
        return out
    x = np.array([p["sr"] for p in pts])
    y = np.array([p["eta"] for p in pts])
    e = np.array([p["err"] for p in pts])
    use_err = bool(np.all(np.isfinite(e)) and np.all(e > 0))
    try:
        pl = power_law_fit(x, y, e if use_err else None)
        out["power_law"] = {"slope": pl.slope, "slope_err": pl.slope_err, "slope_ci95": list(pl.slope_ci95),
                            "prefactor": pl.prefactor, "n": pl.n}
    except ValueError as exc:
        out["power_law"] = {"error": str(exc)}
    runs = [(r["sr"], r["eta"]) for p in pts for r in p.get("runs", ())
            if r.get("counted") and r.get("sr") and r.get("eta") is not None and math.isfinite(r["eta"])]
    on_runs = len(runs) >= len(pts)
    if len(pts) >= 6:
        try:
            if on_runs:  # each regime spans at least two force levels: not one level's packings
                per_level = max(p["packings"] for p in pts)
                f = TwoRegimeFit(min_points_per_regime=2 * per_level).compute([a for a, _ in runs],
                                                                               [b for _, b in runs])
            else:
                f = TwoRegimeFit().compute(x, y, e if use_err else None)
            est = f.estimate()
            out["two_regime"] = {"preferred": f.preferred, "slope": f.slope, "slope_ci": list(f.slope_ci),
                                 "sr_crit": f.sr_crit, "sr_crit_ci": list(f.sr_crit_ci),
                                 "sr_crit_determined": f.sr_crit_determined, "eta_plateau": f.eta_plateau,
                                 "akaike_weights": f.akaike_weights, "rate_dependent": f.rate_dependent,
                                 "on": "runs" if on_runs else "points", "n": len(runs) if on_runs else len(pts),
                                 "estimate": {"model": est.model, "slope": est.slope, "err": est.err,
                                              "ci": list(est.ci)},
                                 "plateau_value": f.plateau_value,
                                 "power_law": {"slope": f.power_law.slope, "prefactor": f.power_law.prefactor}}
        except ValueError as exc:
            out["two_regime"] = {"error": str(exc)}
    return out


#: The columns of ``steady_runs.csv``: one row per run of Fig. 2 in the steady state (OS and
#: SS), what :func:`steady_viscosity` and the README's per-packing table read, so that the
#: points and fits can be rebuilt when the sweep directories are gone.
STEADY_COLUMNS = ("case", "status", "flow", "packing", "stop_reason", "steady") + _FORCE_KEYS + (
    "sr_repl", "sr_attr", "repulsion_force", "attraction_force_at_contact", "strain_amplitude", "angular_frequency",
    "shear_rate", "n_cycles", "strain", "discarded_strain", "eta_star", "eta_star_err", "eta_prime", "eta_prime_err",
    "eta_double_prime", "eta_double_prime_err", "eta_r", "eta_r_err", "eta_r_slope", "eta_r_slope_err",
    "stop.drift.drift", "stop.drift.drift_err", "stop.drift.drift_bound", "stop.drift.tau_lower_bound",
    "budget.lubrication", "budget.contact_normal", "budget.contact_tangential", "budget.repulsion",
    "budget.attraction", "contact_number", "median_gap", "largest_cluster_fraction", "activity.last.msd_y",
    "activity.last.active_fraction", "cpu_seconds", "steps")
#: The text columns of ``steady_runs.csv`` (the others are numbers).
_STEADY_TEXT = frozenset({"case", "status", "flow", "packing", "stop_reason", "steady"})


def write_steady_csv(path: str | Path, rows: Sequence[dict[str, Any]],
                     costs: dict[str, dict[str, Any]] | None = None) -> Path:
    """``steady_runs.csv``: the sweep rows of the steady Fig. 2 runs (:data:`STEADY_COLUMNS`;
    ``cpu_seconds`` and ``steps`` from ``costs``, case hash -> record), sorted by flow, force
    level and packing. Numbers are written with ``repr`` precision (they round-trip)."""
    costs = costs or {}
    path = Path(path)

    def cell(r: dict[str, Any], k: str) -> str:
        v = (costs.get(r["case"]) or {}).get(k) if k in ("cpu_seconds", "steps") else r.get(k)
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return ""
        return str(v) if k in _STEADY_TEXT else repr(float(v))

    def order(r: dict[str, Any]) -> tuple:
        return (str(r.get("flow")), tuple(-1.0 if r.get(k) is None else float(r[k]) for k in _FORCE_KEYS),
                str(r.get("packing")))

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(STEADY_COLUMNS)
        for r in sorted(rows, key=order):
            w.writerow([cell(r, k) for k in STEADY_COLUMNS])
    return path


def archived_steady_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of ``steady_runs.csv`` (:func:`write_steady_csv`) as sweep rows: empty cells
    None, numbers float, the text columns as written."""
    out = []
    for r in _read_record(path):
        row: dict[str, Any] = {}
        for k in STEADY_COLUMNS:
            v = _cell(r.get(k))
            row[k] = v if v is None or k in _STEADY_TEXT else float(v)
        out.append(row)
    return out


# ------------------------------------------------------------------ the study's record
#: The activity columns of ``threshold_cycles.csv``.
RECORD_ACTIVITY = ("active_fraction", "msd", "msd_y", "interacting_fraction", "max_contacts", "max_forced_pairs",
                   "absorbing")
#: The columns of ``threshold_cases.csv`` (one row per run).
CASES_COLUMNS = ("case", "status", "kind", "sr_repl", "gamma0", "packing", "stop_reason", "cycles", "state", "tau",
                 "tau_err", "tau_censored", "f_first", "f_last", "d_yy", "eta_prime_last", "eta_prime_last_err",
                 "eta_star_last", "contact_share_last", "steps_per_cycle", "cpu_s_per_cycle", "cpu_seconds",
                 "rejected_steps", "max_overlap")
#: The columns of ``threshold_cycles.csv`` (one row per run and cycle).
CYCLES_COLUMNS = ("case", "kind", "sr", "gamma0", "packing", "n", "gamma_tot", "eta_prime", "eta_star",
                  "contact_share") + RECORD_ACTIVITY
#: What the tables print for a missing or non-finite value.
MISSING = "\u2013"


def fmt(v: Any, spec: str = "{:.3g}") -> str:
    """``v`` printed with ``spec``; :data:`MISSING` for None and non-finite floats."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return MISSING
    return spec.format(v)


def cost_per_cycle(cost: dict[str, Any], cycles: int | None = None) -> tuple[float | None, float | None]:
    """(steps, CPU seconds) per cycle of one run's cost record (``case_costs`` of
    ``examples/threshold/threshold.py``, or :func:`archived_costs`): the recorded per-cycle
    values of an archived run, else the totals over the record's ``cycles`` (run.json's count;
    ``cycles`` when it has none)."""
    n = cost.get("cycles") or cycles
    spc = cost.get("steps_per_cycle")
    cpc = cost.get("cpu_s_per_cycle")
    if spc is None:
        spc = cost["steps"] / n if cost.get("steps") and n else None
    if cpc is None:
        cpc = cost["cpu_seconds"] / n if cost.get("cpu_seconds") and n else None
    return spc, cpc


def _record_order(cases: Sequence[ThresholdCase]) -> list[ThresholdCase]:
    return sorted(cases, key=lambda c: (c.kind, c.gamma0, c.packing))


def write_cases_csv(path: str | Path, cases: Sequence[ThresholdCase], costs: dict[str, dict[str, Any]]) -> Path:
    """``threshold_cases.csv``: one row per run (:data:`CASES_COLUMNS`, sorted by kind, gamma0
    and packing): how it stopped, its relaxation (state, tau, f, D_yy), its last window's
    eta', |eta*| and contact share, and its cost from ``costs`` (case hash -> record, see
    :func:`cost_per_cycle`)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CASES_COLUMNS)
        for c in _record_order(cases):
            r = c.relaxation
            co = costs.get(c.case, {})
            spc, cpc = cost_per_cycle(co, r.cycles)
            m1, e1 = c.last(c.eta_prime)
            w.writerow([c.case, c.status, c.kind, fmt(c.sr, "{:g}") if c.sr else "", c.gamma0, c.packing,
                        c.stop_reason, r.cycles, r.state, fmt(r.tau, "{:.4g}"), fmt(r.tau_err, "{:.2g}"),
                        int(r.tau_censored), fmt(r.f_first, "{:.4g}"), fmt(r.f_last, "{:.4g}"), fmt(r.d_yy, "{:.4g}"),
                        fmt(m1, "{:.5g}"), fmt(e1, "{:.2g}"), fmt(c.last(c.eta_star)[0], "{:.5g}"),
                        fmt(c.last(c.contact_share)[0], "{:.3g}"), fmt(spc, "{:.0f}"), fmt(cpc, "{:.3g}"),
                        fmt(co.get("cpu_seconds"), "{:.0f}"), co.get("rejected_steps"),
                        fmt(co.get("max_overlap"), "{:.3g}")])
    return path


def write_cycles_csv(path: str | Path, cases: Sequence[ThresholdCase]) -> Path:
    """``threshold_cycles.csv``: every cycle of every run (:data:`CYCLES_COLUMNS`; cycle n is
    the row's place in the run's series, 1-based), eta', |eta*|, the contact share of eta' and
    the activity columns :data:`RECORD_ACTIVITY` (empty where the run has none)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CYCLES_COLUMNS)
        for c in _record_order(cases):
            act = [c.activity.get(col) for col in RECORD_ACTIVITY]
            for k in range(c.eta_prime.size):
                w.writerow([c.case, c.kind, fmt(c.sr, "{:g}") if c.sr is not None else "", c.gamma0, c.packing, k + 1,
                            f"{4 * c.gamma0 * (k + 1):.6g}", f"{c.eta_prime[k]:.8g}", f"{c.eta_star[k]:.8g}",
                            fmt(float(c.contact_share[k]), "{:.5g}"),
                            *("" if a is None or k >= a.size or not np.isfinite(a[k]) else f"{a[k]:.6g}" for a in act)])
    return path


def _cell(v: str | None) -> str | None:
    """A text cell of the record: None when empty or :data:`MISSING`."""
    return None if v is None or v in ("", MISSING) else v


def _number(v: str | None) -> float:
    v = _cell(v)
    return math.nan if v is None else float(v)


def _read_record(path: str | Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))


def archived_cases(cases_csv: str | Path, cycles_csv: str | Path, window: int = 10,
                   d_min: float = D_MIN) -> list[ThresholdCase]:
    """The runs of the study's record (``threshold_cases.csv`` and ``threshold_cycles.csv``, as
    :func:`write_cases_csv` and :func:`write_cycles_csv` write them) as :class:`ThresholdCase`
    objects, for a study whose sweep directories are gone.

    The per-cycle series go through :func:`threshold_cases` as a sweep's would (the same left-out
    rows, the same :func:`rheodem.analysis.threshold.activity_relaxation`), so state, tau and the
    rest agree with the run's row to its printed precision (the series are kept to 6-8
    significant digits). Status, stop reason and packing come from the run's row. The record
    keeps no volume fraction: ``phi`` is 0.40, the study's. Use the same ``window`` and
    ``d_min`` as the study that wrote the record.
    """
    from rheodem.sweep.tables import CycleTable

    rows = [{"case": r["case"], "status": _cell(r.get("status")), "stop_reason": _cell(r.get("stop_reason")),
             "packing": _cell(r.get("packing"))} for r in _read_record(cases_csv)]
    cyc = _read_record(cycles_csv)
    kind = np.array([r["kind"] or "none" for r in cyc], dtype=object)
    sr = np.array([_number(r["sr"]) for r in cyc], np.float64)
    cols: dict[str, np.ndarray] = {
        "case": np.array([r["case"] for r in cyc], dtype=object),
        "flow": np.full(len(cyc), "oscillatory", dtype=object),
        "kind": kind,
        "strain_amplitude": np.array([float(r["gamma0"]) for r in cyc], np.float64),
        "sr_repl": np.where(kind != "adhesive", sr, np.nan),
        "sr_attr": np.where(kind == "adhesive", sr, np.nan),
        "n": np.array([int(r["n"]) for r in cyc], np.int64)}
    for c in ("gamma_tot", "eta_prime", "eta_star", "contact_share") + RECORD_ACTIVITY:
        cols[c] = np.array([_number(r[c]) for r in cyc], np.float64)
    return threshold_cases(rows, CycleTable(cols), window=window, d_min=d_min)


def archived_costs(cases_csv: str | Path) -> dict[str, dict[str, Any]]:
    """The cost of each run of ``threshold_cases.csv``, case hash -> the record ``case_costs``
    of ``examples/threshold/threshold.py`` gives for a live run: ``steps`` (steps per cycle x
    cycles), ``cycles``, ``cpu_seconds``, ``rejected_steps``, ``max_overlap`` (None where the row
    has none), plus the row's own ``steps_per_cycle`` and ``cpu_s_per_cycle`` (taken over
    run.json's cycle count, which the row does not keep: :func:`cost_per_cycle` uses them, so
    that the rewritten row repeats them)."""
    out: dict[str, dict[str, Any]] = {}
    for r in _read_record(cases_csv):
        cycles = int(r["cycles"])
        spc, cpc, cpu, ov = (_number(r.get(k)) for k in ("steps_per_cycle", "cpu_s_per_cycle", "cpu_seconds",
                                                         "max_overlap"))
        rej = _cell(r.get("rejected_steps"))
        out[r["case"]] = {"steps": spc * cycles if math.isfinite(spc) else None, "cycles": cycles,
                          "cpu_seconds": cpu if math.isfinite(cpu) else None,
                          "rejected_steps": int(rej) if rej is not None else None,
                          "max_overlap": ov if math.isfinite(ov) else None,
                          "steps_per_cycle": spc if math.isfinite(spc) else None,
                          "cpu_s_per_cycle": cpc if math.isfinite(cpc) else None}
    return out
