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
- :func:`amplitude_table`: per amplitude, the ensemble (mean, standard error over
  packings) of the last-window eta', |eta*|, contact share, active fraction and D_yy, and the states;
- :func:`phase_points`: the runs of the (gamma0, Sr) phase map, from these cases, the
  relaxation law's table and adhesive sweep rows;
- :func:`steady_viscosity`, :func:`steady_fits`: Fig. 2 in the steady state (runs above
  gamma_c that passed the drift test), ensemble points and their power-law and two-regime fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from rheodem.analysis.threshold import D_MIN, STATES, ActivityRelaxation, ThresholdEstimate, activity_relaxation
from rheodem.sweep.relaxation_study import packing_label
from rheodem.sweep.series import _viscosity

__all__ = ["ThresholdCase", "threshold_cases", "estimate_threshold", "amplitude_table", "phase_points", "PHASES",
           "steady_viscosity", "steady_fits"]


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
    random packing starts diffusive, so its first cycles say nothing of its state)."""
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
        np.array([x.state for x in r], dtype=object), [x.d_yy for x in r], [x.tau for x in r],
        [x.tau_censored for x in r])


def _ens(values: list[float]) -> tuple[float | None, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return None, None
    return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else None)


def amplitude_table(cases: Sequence[ThresholdCase], kind: str) -> list[dict[str, Any]]:
    """Per amplitude of one kind: the states and the ensemble over packings of the last
    window's eta', |eta*|, contact share of eta', active fraction, D_yy and tau."""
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
        out.append(row)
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
    ``gamma0``, ``state`` (:data:`PHASES`), ``n_state`` [cycles], ``bound``, ``source``.
    """
    out: list[dict[str, Any]] = []
    for c in cases:
        r = c.relaxation
        if c.kind == "adhesive":
            st = "steady" if c.stop_reason == "steady" else "aggregating"
            out.append({"panel": "adhesive", "sr": c.sr, "gamma0": c.gamma0, "state": st, "n_state": float(r.cycles),
                        "bound": st != "steady", "source": "threshold", "packing": c.packing})
        else:
            out.append({"panel": "repulsive", "sr": c.sr if c.kind == "repulsive" else None, "gamma0": c.gamma0,
                        "state": r.state, "n_state": r.n_state, "bound": bool(r.n_state_bound), "source": "threshold",
                        "packing": c.packing})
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


def steady_viscosity(rows: Sequence[dict[str, Any]], kind: str, flow: str) -> list[dict[str, Any]]:
    """The points of Fig. 2 in the steady state: per force level of one kind and flow, the
    ensemble over packings of |eta*| (OS) or eta_r (SS) and of the (measured) Sr.

    An OS run counts only when it stopped on the drift test over two windows
    (``stop_reason == "steady"``: its plateau is measured, not a value at a run length); the
    others are listed with ``steady`` False and left out of the ensemble. SS runs count when
    finished (their plateau is the analysis window of ``rheodem collect``).

    Each point: ``sr`` (mean over the counted packings), ``eta``, ``err`` (standard error over
    packings; with one packing the run's own plateau error), ``packings`` (counted), ``of``
    (runs), ``not_steady`` (runs left out).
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
    (slope, its 95 % interval), and the two-regime fit
    (:class:`rheodem.analysis.regimes.TwoRegimeFit`: preferred model, slope with its
    profile-likelihood interval, Sr_crit) when there are at least six points."""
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
    if len(pts) >= 6:
        try:
            f = TwoRegimeFit().compute(x, y, e if use_err else None)
            out["two_regime"] = {"preferred": f.preferred, "slope": f.slope, "slope_ci": list(f.slope_ci),
                                 "sr_crit": f.sr_crit, "sr_crit_ci": list(f.sr_crit_ci),
                                 "sr_crit_determined": f.sr_crit_determined, "eta_plateau": f.eta_plateau,
                                 "akaike_weights": f.akaike_weights, "rate_dependent": f.rate_dependent}
        except ValueError as exc:
            out["two_regime"] = {"error": str(exc)}
    return out
