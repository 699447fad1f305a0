"""Figures of the relaxation law (numbers from :mod:`rheodem.sweep.relaxation_study`).

- :func:`figure_relaxation_law`: (a) n_half against Sr_repl, one marker per packing and
  colour per gamma0, with the fitted law; (b) the cycle of the absorbing stop (open
  triangles: lower bounds, the run reached its cap first); (c) the master curve
  f = (eta' - eta_inf) / (eta'(1) - eta_inf) of every case against n / tau(Sr, gamma0), with
  the slope d ln|eta*| / d ln Sr at fixed n that it implies and the band where that slope is
  the paper's 1/5 (0.15–0.25 shaded); (d) the stroboscopic active and interacting fractions
  against n / tau.
- :func:`figure_viscosity_law`: Fig. 2 from the law: |eta*| against Sr_repl after n = 10,
  40, 100, 400, 2000 cycles, one panel per gamma0, mean and standard error over the packings,
  with a +1/5 reference slope over the paper's Sr range.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from rheodem.figures.base import _new_figure, _save
from rheodem.sweep.series import FigureError
from rheodem.sweep.relaxation_study import (LawCase, fit_laws, law_slope, master_curve_binned, relaxation_cases,
                                            viscosity_at_n)

__all__ = ["figure_relaxation_law", "figure_viscosity_law", "FIG2_CYCLES"]

#: The run lengths of :func:`figure_viscosity_law`.
FIG2_CYCLES = (10, 40, 100, 400, 2000)
_MARKERS = {"seed 1": "o", "seed 2": "s", "seed 3": "D"}


def _cases(rows, cycles) -> list[LawCase]:
    if cycles is None:
        raise FigureError("the relaxation figures need the per-cycle table (a sweep directory or its cycles.csv)")
    cases = relaxation_cases(rows, cycles)
    if not cases:
        raise FigureError("no repulsive oscillatory case with a per-cycle series")
    return cases


def _colours(values: Sequence[float]):
    import matplotlib

    vals = sorted(set(values))
    cmap = matplotlib.colormaps["viridis"]
    return {v: cmap(k / max(len(vals) - 1, 1)) for k, v in enumerate(vals)}


def figure_relaxation_law(rows: list[dict[str, Any]], out: str | Path, cycles: Any = None,
                          n_bootstrap: int = 500, cases: Sequence[LawCase] | None = None,
                          laws: dict[str, Any] | None = None) -> Path:
    """``cases`` and ``laws`` (:func:`~rheodem.sweep.relaxation_study.fit_laws` of them), when
    the caller has them already, are used instead of being derived from the tables again."""
    cases = list(cases) if cases is not None else _cases(rows, cycles)
    laws = laws if laws is not None else fit_laws(cases, n_bootstrap=n_bootstrap)
    law = laws.get("_n_half_law")
    fig, axes = _new_figure(2, 2, width=5.6, height=4.3)
    (ax_a, ax_b), (ax_c, ax_d) = axes
    col = _colours([c.gamma0 for c in cases])
    srs = np.array(sorted({c.sr for c in cases}))
    for ax, key, title in ((ax_a, "n_half", "half relaxation"), (ax_b, "n_absorbing", "absorbing state")):
        for c in cases:
            r = c.relaxation
            y, censored = ((r.n_half_bound, r.censored) if key == "n_half"
                           else (r.n_absorbing_bound, not math.isfinite(r.n_absorbing)))
            mk = _MARKERS.get(c.packing, "*")
            if censored:
                ax.plot(c.sr, y, marker="^", ls="none", mfc="none", color=col[c.gamma0], ms=6)
            else:
                ax.plot(c.sr, y, marker=mk, ls="none", color=col[c.gamma0], ms=5, alpha=0.85)
        fit = laws.get(f"_{key}_law")
        d = laws.get(key) or {}
        if fit is not None:
            xs = np.geomspace(srs.min(), srs.max(), 50)
            for g in col:
                ax.plot(xs, fit.predict(xs, np.full_like(xs, g)), "-", color=col[g], lw=1)
            ax.set_title(f"{title}: tau = {d['prefactor']:.3g} Sr^{d['a']:.2f} γ0^{d['b']:.2f}", fontsize=9)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"Sr$_{repl}$")
        ax.set_ylabel(r"$n_{1/2}$ [cycles]" if key == "n_half" else r"$n_{abs}$ [cycles] (open: > cap)")
    for g, c in col.items():
        ax_a.plot([], [], "o", color=c, label=f"γ0 = {g:g}")
    for p, m in _MARKERS.items():
        ax_a.plot([], [], m, color="grey", label=p)
    ax_a.plot([], [], "*", color="grey", label="paper's file")
    ax_a.legend(fontsize=7, ncol=2)
    # (c) master curve
    if law is not None:
        def tau_of(c: LawCase) -> float:
            return float(law.predict(c.sr, c.gamma0))

        srcol = _colours([math.log10(c.sr) for c in cases])
        for c in cases:
            n = np.arange(1, c.eta_prime.size + 1)
            f = (c.eta_prime - c.eta_inf) / (c.eta_prime[0] - c.eta_inf)
            ax_c.plot(n / tau_of(c), np.maximum(f, 1e-7), "-", lw=0.6, color=srcol[math.log10(c.sr)], alpha=0.7)
        curve = master_curve_binned(cases, tau_of)
        ax_c.plot(curve["x"], np.maximum(curve["f"], 1e-7), "k-", lw=2, label="median")
        e1 = float(np.median([c.relaxation.excess_first for c in cases]))
        slope = law_slope(curve, law.a, e1, float(np.median([c.eta_inf for c in cases])))
        tw = ax_c.twinx()
        tw.plot(curve["x"], slope, "r--", lw=1.2, label="slope d ln|η*|/d ln Sr at fixed n")
        band = np.isfinite(slope) & (slope >= 0.15) & (slope <= 0.25)
        if band.any():
            ax_c.axvspan(curve["x"][band].min(), curve["x"][band].max(), color="red", alpha=0.12,
                         label="slope 0.15–0.25 (the paper's 1/5)")
        tw.set_ylabel("law slope at fixed n", color="r")
        tw.set_ylim(0, 0.5)
        ax_c.set_xscale("log")
        ax_c.set_yscale("log")
        ax_c.set_ylim(1e-7, 2)
        ax_c.set_xlabel(r"$n / \tau(\mathrm{Sr}, \gamma_0)$,  $\tau$ = the $n_{1/2}$ law")
        ax_c.set_ylabel(r"$(\eta' - \eta_\infty) / (\eta'_1 - \eta_\infty)$")
        ax_c.legend(fontsize=7, loc="lower left")
        # (d) activity against n / tau
        for c in cases:
            act = c.activity.get("active_fraction")
            inter = c.activity.get("interacting_fraction")
            if act is None or not np.isfinite(act).any():
                continue
            x = np.arange(1, act.size + 1) / tau_of(c)
            ax_d.plot(x, np.maximum(act, 1e-4), "-", lw=0.5, color="C0", alpha=0.5)
            if inter is not None:
                ax_d.plot(x, np.maximum(inter, 1e-4), "-", lw=0.5, color="C1", alpha=0.5)
        ax_d.plot([], [], "-", color="C0", label="active fraction (|dr| > 0.01 a)")
        ax_d.plot([], [], "-", color="C1", label="interacting fraction (in range at a step)")
        ax_d.set_xscale("log")
        ax_d.set_yscale("log")
        ax_d.set_ylim(5e-5, 1.5)
        ax_d.set_xlabel(r"$n / \tau$")
        ax_d.set_ylabel("fraction of particles")
        ax_d.legend(fontsize=7, loc="lower left")
    return _save(fig, out)


def figure_viscosity_law(rows: list[dict[str, Any]], out: str | Path, cycles: Any = None,
                         ns: Sequence[int] = FIG2_CYCLES, series: str | None = None,
                         cases: Sequence[LawCase] | None = None) -> Path:
    cases = list(cases) if cases is not None else _cases(rows, cycles)
    if series is not None:
        cases = [c for c in cases if c.packing.startswith("seed" if series == "seeds" else "file")]
    table = viscosity_at_n(cases, ns)
    gammas = sorted({r["gamma0"] for r in table})
    fig, axes = _new_figure(len(gammas), 1, width=4.2, height=3.8)
    ncol = _colours(list(ns))
    for ax, g in zip(axes[0], gammas):
        for n in ns:
            pts = [r for r in table if r["gamma0"] == g and r["n"] == n and r["packings"] > 0]
            if not pts:
                continue
            x = np.array([r["sr"] for r in pts])
            y = np.array([r["eta_star"] for r in pts])
            e = np.array([0.0 if not math.isfinite(r["err"]) else r["err"] for r in pts])
            full = np.array([r["packings"] == r["of"] for r in pts])
            ax.errorbar(x[full], y[full], yerr=e[full], fmt="o-", ms=4, lw=1, capsize=2, color=ncol[n],
                        label=f"n = {n}")
            if (~full).any():
                ax.plot(x[~full], y[~full], "o", mfc="none", color=ncol[n], ms=5)
        xs = np.array([1e-4, 1e-1])
        ax.plot(xs, 2.3 * (xs / xs[0]) ** 0.2, "k:", lw=1, label="slope +1/5 (paper)")
        ax.axvspan(1e-4, 1e-1, color="grey", alpha=0.06)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"Sr$_{repl}$")
        ax.set_title(f"γ0 = {g:g}", fontsize=10)
    axes[0][0].set_ylabel(r"$|\eta^*|$ after n cycles (mean ± s.e. over packings)")
    axes[0][0].legend(fontsize=7)
    return _save(fig, out)
