"""The relaxation law of repulsive oscillatory shear from sweep tables.

Tables in (``rheodem collect``: the result rows and the per-cycle table of the law sweeps,
``examples/paper/law_os_*.toml``), numbers out; :mod:`rheodem.figures.relaxation`
draws them.

- :func:`relaxation_cases`: one :class:`LawCase` per repulsive OS case: its Sr, gamma0,
  packing (``seed k`` of the project's packing, or the configuration file), per-cycle
  eta' and |eta*|, how it stopped, and :func:`rheodem.analysis.relaxation.case_relaxation`
  with the exact limit 1 + 2.5 phi;
- :func:`fit_laws`: ``tau = C Sr^a gamma0^b`` for tau = n_half and tau = n_absorbing
  (:class:`rheodem.analysis.relaxation.RelaxationLaw`, bootstrap over packings), and the
  same in accumulated strain (gamma_1/2 = 4 gamma0 n_half: exponent b + 1);
- :func:`exact_collapse`: the collapse test of :class:`rheodem.analysis.transient.TransientCollapse`
  with the exact limit (the quick study normalised by the last ten cycles instead);
- :func:`master_curve_binned`, :func:`law_slope`: the master curve f(n / tau) and the
  slope d ln |eta*| / d ln Sr at fixed n it implies, to say at which n / tau the paper's
  +1/5 holds;
- :func:`viscosity_at_n`: |eta*| after n cycles per (gamma0, Sr), mean and standard error
  over the packings (a run that stopped absorbing before n enters with its last cycle,
  which every later cycle repeats; a run that ended before n for another reason is left out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from rheodem.analysis.relaxation import CaseRelaxation, RelaxationLaw, case_relaxation

__all__ = ["LawCase", "relaxation_cases", "fit_laws", "exact_collapse", "viscosity_at_n", "packing_label",
           "master_curve_binned", "law_slope"]


@dataclass
class LawCase:
    """One repulsive OS case of a law sweep."""

    case: str
    sr: float
    gamma0: float
    packing: str
    phi: float
    eta_prime: np.ndarray
    eta_star: np.ndarray
    stop_reason: str | None
    relaxation: CaseRelaxation
    activity: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def eta_inf(self) -> float:
        return 1.0 + 2.5 * self.phi


def packing_label(meta: dict[str, Any]) -> str:
    """``seed k`` for the project's random packings, ``file NAME`` for a configuration file
    (from the result row's ``packing``, else the swept ``system.configuration`` / ``system.seed``)."""
    p = meta.get("packing")
    if isinstance(p, str) and p:
        return p[len("random "):] if p.startswith("random ") else p
    conf = meta.get("system.configuration")
    if conf:
        return "file " + str(conf).rsplit("/", 1)[-1]
    seed = meta.get("system.seed")
    return f"seed {int(seed)}" if seed is not None and seed == seed else "seed 1"


def relaxation_cases(rows: list[dict[str, Any]], cycles) -> list[LawCase]:
    """The repulsive OS cases of ``rows`` with their per-cycle series (finished or not:
    a running case's whole cycles are valid; its relaxation is then censored at its end)."""
    from rheodem.sweep.tables import CYCLE_ACTIVITY_COLUMNS

    by_row = {r.get("case"): r for r in rows}
    out: list[LawCase] = []
    for case, idx in cycles.by_case().items():
        meta = cycles.case_constants(idx)
        row = by_row.get(case) or {}
        if meta.get("kind") != "repulsive" or meta.get("flow", "oscillatory") != "oscillatory":
            continue
        n = np.asarray(cycles["n"][idx], np.int64)
        order = np.argsort(n, kind="stable")
        e1 = np.asarray(cycles["eta_prime"][idx], np.float64)[order]
        es = np.asarray(cycles["eta_star"][idx], np.float64)[order]
        if not n.size or not np.all(np.isfinite(e1)) or n[order][0] != 1:
            continue
        phi = row.get("volume_fraction")
        phi = float(phi) if phi is not None else 0.40
        sr = meta.get("sr_repl") if meta.get("sr_repl") is not None else meta.get("repulsion.sr")
        reason = row.get("stop_reason")
        absorbed = float(n[-1]) if reason == "absorbing" else None
        try:
            rel = case_relaxation(e1, 1.0 + 2.5 * phi, absorbed)
        except ValueError:
            continue
        act = {c: np.asarray(cycles[c][idx], np.float64)[order] for c in CYCLE_ACTIVITY_COLUMNS if c in cycles}
        out.append(LawCase(case, float(sr), float(meta["strain_amplitude"]), packing_label({**meta, **row}), phi,
                           e1, es, reason, rel, act))
    return out


def fit_laws(cases: Sequence[LawCase], n_bootstrap: int = 1000, series: str | None = None) -> dict[str, Any]:
    """The laws tau(Sr, gamma0) of ``cases`` (all packings; ``series`` ``"seeds"`` keeps the
    random packings only, ``"file"`` the configuration file only)."""
    sel = [c for c in cases if series is None or c.packing.startswith("seed" if series == "seeds" else "file")]
    out: dict[str, Any] = {"cases": len(sel)}
    if not sel:
        return out
    sr = np.array([c.sr for c in sel])
    g0 = np.array([c.gamma0 for c in sel])
    pk = np.array([c.packing for c in sel], dtype=object)
    for name, tau, cen in (
            ("n_half", [c.relaxation.n_half_bound for c in sel], [c.relaxation.censored for c in sel]),
            ("n_absorbing", [c.relaxation.n_absorbing_bound for c in sel],
             [not math.isfinite(c.relaxation.n_absorbing) for c in sel])):
        tau_a, cen_a = np.array(tau, float), np.array(cen, bool)
        try:
            law = RelaxationLaw(n_bootstrap=n_bootstrap).compute(tau_a, sr, g0, pk, cen_a)
        except ValueError as exc:
            out[name] = {"error": str(exc), "censored": int(cen_a.sum())}
            continue
        d = law.to_dict()
        d["censored"] = int(cen_a.sum())
        d["censored_points"] = sorted({(float(s), float(g)) for s, g, c in zip(sr, g0, cen_a) if c})
        d["strain_exponent_b_plus_1"] = None if d["b"] is None else d["b"] + 1.0
        d["strain_prefactor"] = 4.0 * d["prefactor"]
        out[name] = d
        out[f"_{name}_law"] = law
    return out


def exact_collapse(cases: Sequence[LawCase], n_bootstrap: int = 200):
    """:class:`~rheodem.analysis.transient.TransientCollapse` of eta'(n) with the exact limit
    of each case (curves y = f(n), x = n Sr^alpha gamma0^beta)."""
    from rheodem.analysis.transient import TransientCollapse

    use = [c for c in cases if c.eta_prime.size >= 10]
    return TransientCollapse(normalise="first", fit_beta=True, eta_inf=np.array([c.eta_inf for c in use]),
                             n_bootstrap=n_bootstrap).compute([c.eta_prime for c in use],
                                                              np.array([c.sr for c in use]),
                                                              np.array([c.gamma0 for c in use])), use


def viscosity_at_n(cases: Sequence[LawCase], ns: Sequence[int] = (10, 40, 100, 400, 2000)) -> list[dict[str, Any]]:
    """|eta*| after n cycles, per (gamma0, Sr, n): mean over packings, standard error, count."""
    groups: dict[tuple[float, float], list[LawCase]] = {}
    for c in cases:
        groups.setdefault((c.gamma0, c.sr), []).append(c)
    out = []
    for (g, s), cs in sorted(groups.items()):
        for n in ns:
            vals = []
            for c in cs:
                if c.eta_star.size >= n:
                    vals.append(float(c.eta_star[n - 1]))
                elif c.stop_reason == "absorbing":
                    vals.append(float(c.eta_star[-1]))
            v = np.array(vals)
            out.append({"gamma0": g, "sr": s, "n": int(n), "packings": int(v.size), "of": len(cs),
                        "eta_star": float(v.mean()) if v.size else math.nan,
                        "err": float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan,
                        "sd": float(v.std(ddof=1)) if v.size > 1 else math.nan})
    return out


def master_curve_binned(cases: Sequence[LawCase], tau_of, bins_per_decade: int = 8) -> dict[str, np.ndarray]:
    """The master curve: f = (eta' - eta_inf) / (eta'(1) - eta_inf) of every case against
    x = n / tau, tau = ``tau_of(case)``, binned in log10 x: bin centres, median and the 16th /
    84th percentiles of f (cases of f <= 0, exact absorbing cycles, enter as 0), and counts."""
    xs, fs = [], []
    for c in cases:
        n = np.arange(1, c.eta_prime.size + 1, dtype=np.float64)
        xs.append(n / float(tau_of(c)))
        fs.append(np.maximum((c.eta_prime - c.eta_inf) / (c.eta_prime[0] - c.eta_inf), 0.0))
    x = np.concatenate(xs)
    f = np.concatenate(fs)
    lx = np.log10(x)
    edges = np.arange(np.floor(lx.min() * bins_per_decade), np.ceil(lx.max() * bins_per_decade) + 1) / bins_per_decade
    k = np.digitize(lx, edges) - 1
    cen, med, lo, hi, cnt = [], [], [], [], []
    for b in range(edges.size - 1):
        sel = k == b
        if sel.sum() < 3:
            continue
        cen.append(10 ** (0.5 * (edges[b] + edges[b + 1])))
        q = np.percentile(f[sel], [16, 50, 84])
        lo.append(q[0])
        med.append(q[1])
        hi.append(q[2])
        cnt.append(int(sel.sum()))
    return {"x": np.array(cen), "f": np.array(med), "f16": np.array(lo), "f84": np.array(hi),
            "count": np.array(cnt)}


def law_slope(curve: dict[str, np.ndarray], a: float, excess_first: float, eta_inf: float) -> np.ndarray:
    """The slope d ln |eta*| / d ln Sr at fixed n that the law predicts along the master curve:
    with eta* = eta_inf + e1 f(n / tau), tau = C Sr^a, it is
    s(x) = -a (d ln f / d ln x) e1 f / (eta_inf + e1 f) (finite differences of the binned
    median; nan where f = 0)."""
    x, f = curve["x"], curve["f"]
    with np.errstate(divide="ignore", invalid="ignore"):
        lf = np.where(f > 0, np.log(f), np.nan)
        dl = np.gradient(lf, np.log(x))
        return -a * dl * excess_first * f / (eta_inf + excess_first * f)
