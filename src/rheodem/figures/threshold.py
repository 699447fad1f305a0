"""Figures of the reversibility threshold and the phase map (numbers from
:mod:`rheodem.sweep.threshold_study`).

- :func:`figure_threshold`: (a) the stroboscopic gradient diffusivity D_yy(n) of every run,
  colour per gamma0 (solid: repulsive, dashed: no repulsion); (b) its last-window value (the
  order parameter: it falls by orders of magnitude below gamma_c) and the active fraction
  against gamma0, with gamma_c and its interval; (c) the relaxation times against gamma0 with
  gamma_c's interval: each reversible run's time to the quiet state
  (:func:`rheodem.sweep.threshold_study.quiet_cycle`; open: never quiet, the run's length) and,
  above gamma_c, the approach of the packings' mean D_yy to the active plateau
  (:func:`rheodem.sweep.threshold_study.relaxation_times`); (d) the last window's eta' against gamma0 with the contact share of it.
- :func:`figure_phase_map`: the model in (Sr, gamma0): absorbing / quiet / still relaxing /
  active (repulsive panel) and aggregating / steady (adhesive panel), coloured by the cycles
  the run took to be in its state (open: lower bounds), with gamma_c, the paper's amplitudes
  and the experiment's range marked.
- :func:`figure_steady_viscosity`: Fig. 2 in the steady state above gamma_c: OS |eta*| and SS
  eta_r against Sr, ensemble errors, power-law fits, the paper's +-1/5 for reference.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from rheodem.analysis.threshold import D_MIN
from rheodem.figures.base import _new_figure, _save
from rheodem.sweep.series import FigureError
from rheodem.sweep.threshold_study import ThresholdCase, quiet_cycle, relaxation_times

__all__ = ["figure_threshold", "figure_phase_map", "figure_steady_viscosity", "PAPER_AMPLITUDES", "EXPERIMENT_AMPLITUDES"]

#: The paper's simulated amplitudes, and the experiment's range with its rate-dependent part
#: (the seed paper: gamma0 0.5 % to 200 %, omega-dependent below gamma0 ~ 1).
PAPER_AMPLITUDES = (0.05, 0.1)
EXPERIMENT_AMPLITUDES = (0.005, 2.0, 1.0)
_KIND_STYLE = {"repulsive": ("-", "o"), "none": ("--", "s"), "adhesive": (":", "D")}
_STATE_MARKER = {"absorbing": "o", "quiet": "v", "relaxing": "^", "active": "s", "aggregating": "D", "steady": "P"}


def _colours(values: Sequence[float]):
    import matplotlib

    vals = sorted(set(values))
    cmap = matplotlib.colormaps["plasma"]
    return {v: cmap(0.85 * k / max(len(vals) - 1, 1)) for k, v in enumerate(vals)}


def _band(ax, est: dict[str, Any] | None, colour: str, label: str) -> None:
    if not est or est.get("gamma_c") is None:
        return
    ax.axvline(est["gamma_c"], color=colour, lw=0.9, ls="--", label=label)
    ci = est.get("gamma_c_ci")
    if ci:
        ax.axvspan(ci[0], ci[1], color=colour, alpha=0.12, lw=0)


def figure_threshold(cases: Sequence[ThresholdCase], out: str | Path,
                     estimates: dict[str, dict[str, Any] | None] | None = None) -> Path:
    """``estimates``: per kind, :meth:`~rheodem.analysis.threshold.ThresholdEstimate.to_dict`."""
    cases = [c for c in cases if c.kind in ("repulsive", "none")]
    if not cases:
        raise FigureError("no repulsive or non-repulsive oscillatory case with an activity record")
    estimates = estimates or {}
    fig, axes = _new_figure(2, 2, width=5.6, height=4.2)
    (a, b), (c, d) = axes
    col = _colours([x.gamma0 for x in cases])
    kind_col = {"repulsive": "C0", "none": "C3"}
    # (a) D_yy(n)
    seen = set()
    for x in sorted(cases, key=lambda x: (x.kind, x.gamma0, x.packing)):
        my = x.activity.get("msd_y")
        if my is None:
            continue
        n = np.arange(1, my.size + 1)
        ls = _KIND_STYLE[x.kind][0]
        lab = None
        if x.gamma0 not in seen:
            lab = f"γ0 = {x.gamma0:g}"
            seen.add(x.gamma0)
        a.plot(n, np.clip(0.5 * my, 1e-9, None), ls=ls, lw=0.8, color=col[x.gamma0], label=lab)
    a.axhline(D_MIN, color="0.5", lw=0.7, ls=":")
    a.set_xscale("log")
    a.set_yscale("log")
    a.set_xlabel("cycle n")
    a.set_ylabel("D_yy = <Δy²>/2 per cycle [a²]")
    a.set_title("(a) stroboscopic gradient diffusivity (solid: Sr_repl 1e-2, dashed: no repulsion)", fontsize=8)
    a.legend(fontsize=6, ncol=2)
    # (b) steady D_yy (the order parameter) and the active fraction
    b2 = b.twinx()
    for kind in ("repulsive", "none"):
        sel = [x for x in cases if x.kind == kind]
        if not sel:
            continue
        _, mk = _KIND_STYLE[kind]
        for x in sel:
            r = x.relaxation
            filled = r.state != "relaxing"
            if math.isfinite(r.d_yy) and r.d_yy > 0:
                b.plot(x.gamma0, r.d_yy, mk, color=kind_col[kind], mfc=kind_col[kind] if filled else "none", ms=5)
            if math.isfinite(r.f_last):
                b2.plot(x.gamma0, max(r.f_last, 1e-3), "x", color=kind_col[kind], ms=5)
        _band(b, estimates.get(kind), kind_col[kind], f"γc ({'Sr 1e-2' if kind == 'repulsive' else 'no repulsion'})")
    b.axhline(D_MIN, color="0.5", lw=0.7, ls=":", label=f"D_min = {D_MIN:g} (active above)")
    b.set_xscale("log")
    b.set_yscale("log")
    b2.set_yscale("log")
    b2.set_ylim(1e-3, 1.5)
    b.set_xlabel("γ0")
    b.set_ylabel("D_yy, last 10 cycles [a²/cycle] (open: still relaxing)")
    b2.set_ylabel("active fraction |Δr| > 0.01 a (x)")
    b.set_title("(b) the order parameter against the amplitude", fontsize=8)
    if b.get_legend_handles_labels()[0]:
        b.legend(fontsize=6, loc="lower right")
    # (c) the relaxation times against gamma0, with gamma_c's interval (against gamma0, not
    # |gamma0 - gamma_c|: the runs that show the slowing down lie inside gamma_c's interval)
    for kind in ("repulsive", "none"):
        shift = 1.01 if kind == "none" else 0.99
        for x in (x for x in cases if x.kind == kind):
            q = quiet_cycle(x)
            if q is None and x.relaxation.state == "active":
                continue  # on the active side its time is the approach below
            c.plot(x.gamma0 * shift, max(q if q is not None else x.relaxation.cycles, 0.5),
                   "v" if q is not None else "^", color=kind_col[kind], mfc="none" if q is None else kind_col[kind],
                   ms=5)
        for r in relaxation_times(cases, kind):
            if r["side"] == "above" and r["tau"] is not None:
                err = r["tau"] * (math.exp(r["log_tau_err"]) - 1.0) if r["log_tau_err"] is not None else None
                c.errorbar(r["gamma0"] * shift, r["tau"], yerr=err, fmt="o", color=kind_col[kind],
                           mfc="none" if r["bound"] else kind_col[kind], ms=4, lw=0.8)
        _band(c, estimates.get(kind), kind_col[kind], f"γc ({'Sr 1e-2' if kind == 'repulsive' else 'no repulsion'})")
    c.set_xscale("log")
    c.set_yscale("log")
    c.set_xlabel("γ0")
    c.set_ylabel("cycles (▼ to the quiet state, ▲ open: never quiet;\n● approach of mean D_yy to the active plateau)",
                 fontsize=7)
    c.set_title("(c) relaxation times: the last cycle whose 5-cycle mean D_yy > D_min; the active plateau's approach",
                fontsize=7)
    if c.get_legend_handles_labels()[0]:
        c.legend(fontsize=6, loc="upper left")
    # (d) eta' of the last window and its contact share
    d2 = d.twinx()
    for kind in ("repulsive", "none"):
        sel = sorted((x for x in cases if x.kind == kind), key=lambda x: x.gamma0)
        if not sel:
            continue
        _, mk = _KIND_STYLE[kind]
        for x in sel:
            m, e = x.last(x.eta_prime)
            d.errorbar(x.gamma0, m, yerr=e if math.isfinite(e) else None, fmt=mk, color=kind_col[kind], ms=4,
                       mfc="none" if x.relaxation.state == "relaxing" else kind_col[kind])
            s, _ = x.last(x.contact_share)
            if math.isfinite(s):
                d2.plot(x.gamma0, s, "x", color=kind_col[kind], ms=4)
    d.axhline(1 + 2.5 * cases[0].phi, color="0.5", lw=0.7, ls=":", label="1 + 2.5φ (absorbing, repulsive)")
    d.set_xscale("log")
    d.set_xlabel("γ0")
    d.set_ylabel("η′ (last 10 cycles)")
    d2.set_ylabel("contact share of η′ (x)")
    d.set_title("(d) viscosity at the end of each run", fontsize=8)
    d.legend(fontsize=6)
    return _save(fig, out)


def figure_phase_map(points: Sequence[dict[str, Any]], out: str | Path,
                     estimates: dict[str, dict[str, Any] | None] | None = None) -> Path:
    """``points``: :func:`~rheodem.sweep.threshold_study.phase_points`; ``estimates``: per kind
    (``repulsive``, ``none``) the threshold estimate's dict (gamma_c and its interval drawn)."""
    import matplotlib
    from matplotlib.colors import LogNorm
    from matplotlib.lines import Line2D

    if not points:
        raise FigureError("no phase-map point")
    estimates = estimates or {}
    fig, axes = _new_figure(2, 1, width=5.4, height=4.6)
    taus = [p["n_state"] for p in points if p["n_state"] is not None and math.isfinite(p["n_state"]) and p["n_state"] > 0]
    norm = LogNorm(vmin=max(min(taus), 1.0), vmax=max(max(taus), 10.0)) if taus else LogNorm(1, 1000)
    cmap = matplotlib.colormaps["viridis"]
    for ax, panel, xlabel in ((axes[0, 0], "repulsive", "Sr_repl"), (axes[0, 1], "adhesive", "Sr_attr (measured)")):
        pts = [p for p in points if p["panel"] == panel]
        finite = [p["sr"] for p in pts if p["sr"] is not None]
        edge = (max(finite) * 10.0) if finite else 1.0
        rng = np.random.default_rng(0)
        for p in pts:
            x = p["sr"] if p["sr"] is not None else edge
            x *= 10 ** rng.uniform(-0.06, 0.06)  # packings side by side
            ns = p["n_state"]
            colour = cmap(norm(ns)) if ns is not None and math.isfinite(ns) and ns > 0 else "0.6"
            ax.scatter([x], [p["gamma0"] * 10 ** rng.uniform(-0.02, 0.02)], marker=_STATE_MARKER[p["state"]], s=28,
                       facecolors="none" if p["bound"] else [colour], edgecolors=[colour], linewidths=1.0)
        if panel == "repulsive" and any(p["sr"] is None for p in pts):
            ax.axvline(edge / 3.0, color="0.7", lw=0.6)
            ax.text(edge, 0.012, "no\nrepulsion", fontsize=6, ha="center")
        for kind, colour in (("repulsive", "C0"), ("none", "C3")):
            est = estimates.get(kind)
            if panel != "repulsive" or not est or est.get("gamma_c") is None:
                continue
            ci = est.get("gamma_c_ci") or (est["gamma_c"], est["gamma_c"])
            x0, x1 = (1e-2 / 1.6, 1e-2 * 1.6) if kind == "repulsive" else (edge / 1.6, edge * 1.6)
            ax.fill_between([x0, x1], [ci[0]] * 2, [ci[1]] * 2, color=colour, alpha=0.2, lw=0)
            ax.plot([x0, x1], [est["gamma_c"]] * 2, color=colour, lw=1.2)
        for g in PAPER_AMPLITUDES:
            ax.axhline(g, color="k", lw=0.6, ls="--")
        lo, hi, rate_dep = EXPERIMENT_AMPLITUDES
        ax.axhspan(lo, rate_dep, color="orange", alpha=0.07, lw=0)
        ax.axhspan(rate_dep, hi, color="0.5", alpha=0.05, lw=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(0.01, 5)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("γ0")
        ax.set_title(f"({'a' if panel == 'repulsive' else 'b'}) {panel}: φ = 0.40, μc = 0.5, N = 500", fontsize=8)
    handles = [Line2D([], [], marker=m, ls="", color="k", mfc="none" if s == "relaxing" else "k", label=s)
               for s, m in _STATE_MARKER.items()]
    handles += [Line2D([], [], ls="--", color="k", lw=0.6, label="paper's γ0"),
                Line2D([], [], lw=6, color="orange", alpha=0.3, label="experiment, rate-dependent (γ0 < 1)"),
                Line2D([], [], lw=6, color="0.5", alpha=0.2, label="experiment, rate-independent (1 < γ0 ≤ 2)"),
                Line2D([], [], lw=1.2, color="C0", label="γc (Sr_repl 1e-2)"),
                Line2D([], [], lw=1.2, color="C3", label="γc (no repulsion)")]
    axes[0, 1].legend(handles=handles, fontsize=6, loc="upper right")
    sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=axes[0, :].tolist(), label="cycles to the state (open: lower bound, the run ended first)",
                 shrink=0.8)
    return _save(fig, out)


def _fit_curve(fit: dict[str, Any]):
    """(legend text, eta(Sr) or None) of a series' fit from
    :func:`~rheodem.sweep.threshold_study.steady_fits`: the model the two-regime fit prefers
    when there is one, else the power law over the points."""
    tr = fit.get("two_regime") or {}
    est = tr.get("estimate") or {}
    model = est.get("model")
    if model == "plateau":
        return f": plateau {tr['plateau_value']:.2f} (preferred)", lambda x: np.full(np.size(x), tr["plateau_value"])
    if model in ("two_regime", "power_law"):
        lo, hi = est["ci"]
        text = f": {model.replace('_', ' ')}, slope {est['slope']:+.3f} [{lo:+.3f}, {hi:+.3f}]"
        if model == "two_regime":
            return (text + f", Sr_crit {tr['sr_crit']:.2g}",
                    lambda x: tr["eta_plateau"] * np.minimum(x / tr["sr_crit"], 1.0) ** tr["slope"])
        return text, lambda x: tr["power_law"]["prefactor"] * x ** tr["power_law"]["slope"]
    pl = fit.get("power_law") or {}
    if pl.get("slope") is None:
        return "", None
    lo, hi = pl["slope_ci95"]
    return (f": slope {pl['slope']:+.3f} [{lo:+.3f}, {hi:+.3f}]",
            lambda x: pl["prefactor"] * x ** pl["slope"])


def figure_steady_viscosity(points: dict[tuple[str, str], Sequence[dict[str, Any]]],
                            fits: dict[tuple[str, str], dict[str, Any]], out: str | Path,
                            gamma0: float | None = None) -> Path:
    """Fig. 2 in the steady state: per kind (panel), OS |eta*| (circles) and SS eta_r (black
    squares) against Sr, ensemble means and standard errors over packings (each packing's own
    value as a small open marker), the fit of each series (the model the two-regime fit
    prefers when there is one: plateau, power law or power law below Sr_crit and plateau
    above; else the power law over the points) and reference slopes +-1/5. ``points`` and
    ``fits``: keyed by (kind, flow), from
    :func:`~rheodem.sweep.threshold_study.steady_viscosity` and
    :func:`~rheodem.sweep.threshold_study.steady_fits`."""
    kinds = [k for k in ("repulsive", "adhesive") if any(kk == k and pts for (kk, _), pts in points.items())]
    if not kinds:
        raise FigureError("no steady Fig. 2 point")
    fig, axes = _new_figure(len(kinds), width=5.4, height=4.4)
    for ax, kind, letter in zip(axes[0], kinds, "ab"):
        anchor, x_hi = None, None
        for flow, style in (("oscillatory", dict(fmt="o", color="C0", ms=6)), ("steady", dict(fmt="s", color="k", ms=5))):
            pts = [p for p in points.get((kind, flow), []) if math.isfinite(p.get("sr", math.nan))]
            if not pts:
                continue
            ok = [p for p in pts if math.isfinite(p["eta"])]
            text, curve = _fit_curve(fits.get((kind, flow)) or {})
            lab = ("OS" + (f" γ0 = {gamma0:g}" if gamma0 else "") if flow == "oscillatory" else "SS") + text
            if ok:
                ax.errorbar([p["sr"] for p in ok], [p["eta"] for p in ok],
                            yerr=[p["err"] if math.isfinite(p["err"]) else 0.0 for p in ok], ls="none", label=lab,
                            **style)
                runs = [r for p in ok for r in p.get("runs", ()) if r.get("counted") and r.get("sr")]
                ax.plot([r["sr"] for r in runs], [r["eta"] for r in runs], style["fmt"], mfc="none",
                        color=style["color"], ms=3, lw=0, alpha=0.6)
                if anchor is None:
                    anchor = ok[0]
                x_hi = max(x_hi or 0.0, max(p["sr"] for p in ok))
                if curve is not None:
                    xs = np.geomspace(min(p["sr"] for p in ok), max(p["sr"] for p in ok), 60)
                    ax.plot(xs, curve(xs), "--", color=style["color"], lw=0.8)
            for p in pts:
                if p["not_steady"]:
                    ax.annotate(f"{p['not_steady']} not steady", (p["sr"], p["eta"] if ok and math.isfinite(p["eta"])
                                                                   else ax.get_ylim()[0]), fontsize=5)
        if anchor is not None:
            x0, y0 = anchor["sr"], anchor["eta"]
            xs = np.geomspace(x0, max(x_hi, x0 * 10.0), 10)  # over the data's range
            for s_, ls in ((0.2, ":"), (-0.2, "-.")):
                ax.plot(xs, y0 * (xs / x0) ** s_, ls, color="0.5", lw=0.8,
                        label=f"slope {s_:+.1f} (paper: {'repulsive' if s_ > 0 else 'adhesive'})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("Sr_repl" if kind == "repulsive" else "Sr_attr (measured)")
        ax.set_ylabel("|η*|_R (OS, steady active state), η_R (SS)")
        ax.set_title(f"({letter}) {kind}, above γc: means over packings (open: each packing), drift test passed",
                     fontsize=7)
        ax.legend(fontsize=6)
    return _save(fig, out)
