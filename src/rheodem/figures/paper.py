"""The seed paper's figures from collected sweeps (Figs. 2-5, and the transient figures).

Recipes of the paper, drawn from result rows and the per-cycle table (the data:
:mod:`rheodem.sweep.series`, :mod:`rheodem.sweep.cycle_series`); registered as
``rheodem figure NAME`` in :data:`rheodem.figures.sweep.FIGURES`:

- ``viscosity`` (Fig. 2): eta_R (SS) and |eta*|_R (OS) against the relative shear rate,
  one panel per suspension kind -- repulsive (x = Sr_repl) and adhesive (x = Sr_attr) --
  with a least-squares power law eta ~ Sr^s per series in log-log and its slope and
  standard error printed in the legend; SS shaded by one standard error.
- ``budget`` (Fig. 3): shear-stress contributions (``budget_values.<c>.value``: the
  relative-viscosity parts of eta_R in SS, of eta' in OS) of representative cases -- the
  lowest, middle and highest Sr of each (kind, flow) -- as grouped bars with errors.
- ``gaps`` (Fig. 4): surface-gap histograms of the OS cases of one kind on a grid
  (rows: gamma0, and size ratio when swept; columns: increasing Sr), seeds pooled, with the median <h> (dashed red)
  and the mean SS median <h>_SS (dotted grey).
- ``median-gap`` (Fig. 5): median gaps of OS cases against Sr, repulsive (circles) and
  adhesive (stars), with <h>_SS dashed.

Figures of the transient (they also need the per-cycle table, ``cycles.csv``):

- ``viscosity-n`` (Fig. 2 at fixed cycle numbers): |eta*| of OS cases after n cycles
  (mean of cycles n - window + 1 .. n, i.e. the plateau estimate a run stopped at n
  would give; default n = 40, 400 and the longest n common to all cases of a series)
  and at the end of each finished run (filled: steady, open: capped / drifting), with
  SS eta_R, against Sr, and the two-regime fit (:class:`rheodem.analysis.regimes.TwoRegimeFit`)
  of each series at each n; one panel per kind.
- ``slope-n``: the two-regime slope s (± SE, 95 % profile-likelihood band) of each
  series against n (filled where the two-regime model is preferred).
- ``transient``: eta*(n) of every OS case (log n) and its collapse against
  n Sr^alpha gamma0^beta (:class:`rheodem.analysis.transient.TransientCollapse`), per
  group of series that differ only in gamma0 and the force level.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from rheodem.figures.base import _cmap, _new_figure, _save, _thin
from rheodem.sweep.cycle_series import (_alternative_exponents, _cycles_or_error, slopes_vs_cycles,
                                        transient_collapses, viscosity_at_cycles)
from rheodem.sweep.series import (CONTRIBUTIONS, FigureError, ViscositySeries, _histogram, _is_os, _pool_seeds,
                                  _representatives, _ss_median, case_kind, relative_rate, viscosity_series)

__all__ = ["figure_viscosity", "figure_budget", "figure_gaps", "figure_median_gap", "figure_viscosity_n",
           "figure_slope_n", "figure_transient"]
_COLORS = {"stokes": "#7f7f7f", "lubrication": "#1f77b4", "contact_normal": "#2ca02c",
           "contact_tangential": "#98df8a", "repulsion": "#d62728", "attraction": "#ff9896"}


def figure_viscosity(rows: list[dict[str, Any]], out: str | Path) -> Path:
    """Fig. 2: eta_R (SS) and |eta*|_R (OS) vs Sr with fitted power laws, per kind."""
    series = viscosity_series(rows)
    kinds = [k for k in ("repulsive", "adhesive") if any(s.kind == k for s in series)]
    if not kinds:
        raise FigureError("no finished repulsive or adhesive case with a viscosity and an Sr")
    fig, axes = _new_figure(len(kinds), width=5.5, height=4.5)
    for ax, kind, letter in zip(axes[0], kinds, "ab"):
        markers = iter("o^sDv<>ph*" * 3)
        for s in (s for s in series if s.kind == kind):
            label = s.label + (f": {s.fit.label()}" if s.fit is not None else "")
            if s.flow == "steady":
                ax.errorbar(s.sr, s.eta, yerr=s.err, fmt="s-", color="k", ms=5, lw=1, label=label, zorder=3)
                ax.fill_between(s.sr, s.eta - s.err, s.eta + s.err, color="k", alpha=0.15, lw=0)
                color = "k"
            else:
                line = ax.errorbar(s.sr, s.eta, yerr=s.err, fmt=next(markers), ms=6, ls="none", label=label,
                                   zorder=3)
                color = line[0].get_color()
            if s.fit is not None:
                xx = np.geomspace(s.sr.min(), s.sr.max(), 50)
                ax.plot(xx, s.fit(xx), "--", color=color, lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"Sr$_{repl.}$" if kind == "repulsive" else r"Sr$_{attr.}$")
        ax.set_ylabel(r"$\eta_R$ (SS), $|\eta^*_R|$ (OS)")
        ax.set_title(f"({letter}) {kind}")
        ax.legend(fontsize=7, loc="best")
    return _save(fig, out)


def figure_budget(rows: list[dict[str, Any]], out: str | Path, cases: Sequence[str] | None = None) -> Path:
    """Fig. 3: stress-budget bars of representative cases (or of the given case hashes)."""
    if cases:
        by_hash = {r.get("case"): r for r in rows}
        missing = [c for c in cases if c not in by_hash]
        if missing:
            raise FigureError(f"no finished case {', '.join(missing)} in the rows")
        picked = [(f"{'OS' if _is_os(by_hash[c]) else 'SS'} {c[:6]}", by_hash[c]) for c in cases]
    else:
        picked = _representatives(rows)
    if not picked:
        raise FigureError("no finished case with a stress budget and an Sr")
    present = [c for c in CONTRIBUTIONS if any(r.get(f"budget_values.{c}.value") is not None for _, r in picked)]
    fig, axes = _new_figure(1, width=max(6.0, 1.1 * len(picked) + 2), height=4.5)
    ax = axes[0, 0]
    width = 0.8 / len(present)
    xs = np.arange(len(picked))
    for k, c in enumerate(present):
        vals = np.array([r.get(f"budget_values.{c}.value") or 0.0 for _, r in picked], float)
        errs = np.array([r.get(f"budget_values.{c}.err") or 0.0 for _, r in picked], float)
        ax.bar(xs + (k - (len(present) - 1) / 2) * width, vals, width, yerr=errs, color=_COLORS.get(c),
               label=c.replace("_", " "), capsize=2)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xticks(xs, [lab for lab, _ in picked], fontsize=7)
    ax.set_ylabel(r"contribution to $\eta_R$ (SS) / $\eta'_R$ (OS)")
    ax.set_title("shear-stress budget")
    ax.legend(fontsize=7, ncols=3)
    return _save(fig, out)


def figure_gaps(rows: list[dict[str, Any]], out: str | Path, kind: str = "adhesive", max_columns: int = 4) -> Path:
    """Fig. 4: gap histograms of the OS cases of ``kind`` on a (gamma0 x Sr) grid."""
    sel = [r for r in rows if _is_os(r) and case_kind(r) == kind and _histogram(r) is not None
           and relative_rate(r) is not None]
    if not sel:
        raise FigureError(f"no finished oscillatory {kind} case with a gap histogram")
    pooled = _pool_seeds(sel)
    # one row per strain amplitude (and size ratio, when the sweep varies it)
    by_g0: dict[tuple, list[list[dict[str, Any]]]] = defaultdict(list)
    for g in pooled:
        lam = g[0].get("system.size_ratio")
        by_g0[(float(g[0]["strain_amplitude"]), -1.0 if lam is None else float(lam))].append(g)
    g0s = sorted(by_g0)
    for g0 in g0s:
        by_g0[g0].sort(key=lambda g: float(np.mean([relative_rate(r) for r in g])))
        n = len(by_g0[g0])
        if n > max_columns:
            idx = np.unique(np.linspace(0, n - 1, max_columns).round().astype(int))
            by_g0[g0] = [by_g0[g0][i] for i in idx]
    ncols = max(len(v) for v in by_g0.values())
    fig, axes = _new_figure(ncols, len(g0s), width=3.0, height=2.4)
    h_ss = _ss_median(rows, kind) or _ss_median(rows)
    sr_name = "Sr$_{attr.}$" if kind == "adhesive" else "Sr$_{repl.}$"
    for i, g0 in enumerate(g0s):
        for j in range(ncols):
            ax = axes[i, j]
            if j >= len(by_g0[g0]):
                ax.set_visible(False)
                continue
            g = by_g0[g0][j]
            edges, counts = _histogram(g[0])
            total = np.zeros_like(counts)
            frames = 0
            for r in g:
                e2, c2 = _histogram(r)
                if e2.shape == edges.shape and np.allclose(e2, edges):
                    total += c2
                    frames += int(r.get("n_frames_used") or 1)
            ax.stairs(total / max(frames, 1), edges, fill=True, color="#4c72b0", alpha=0.8)
            med = float(np.mean([r["median_gap"] for r in g if r.get("median_gap") is not None] or [np.nan]))
            if math.isfinite(med):
                ax.axvline(med, color="r", ls="--", lw=1.2, label=r"$\langle h\rangle$")
            if h_ss is not None:
                ax.axvline(h_ss, color="0.5", ls=":", lw=1.2, label=r"$\langle h\rangle_{SS}$")
            sr = float(np.mean([relative_rate(r) for r in g]))
            ax.set_title(f"{sr_name}={sr:.2g}" + (f" ({len(g)} seeds)" if len(g) > 1 else ""), fontsize=8)
            if j == 0:
                lam = f" $\\lambda$={g0[1]:g}" if g0[1] > 0 else ""
                ax.set_ylabel(f"$\\gamma_0$={g0[0]:g}{lam}\npairs per frame", fontsize=8)
            if i == len(g0s) - 1:
                ax.set_xlabel("surface gap $h$ [a]", fontsize=8)
            ax.tick_params(labelsize=7)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.suptitle(f"gap distributions, oscillatory shear, {kind}", fontsize=10)
    return _save(fig, out)


# ---------------------------------------------------------------------- Fig. 5
def figure_median_gap(rows: list[dict[str, Any]], out: str | Path) -> Path:
    """Fig. 5: median gap <h> of OS cases vs Sr, repulsive (circles) and adhesive (stars)."""
    sel = [r for r in rows if _is_os(r) and r.get("median_gap") is not None and relative_rate(r) is not None
           and case_kind(r) in ("repulsive", "adhesive")]
    if not sel:
        raise FigureError("no finished oscillatory repulsive or adhesive case with a median gap")
    fig, axes = _new_figure(1, width=5.5, height=4.2)
    ax = axes[0, 0]
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in sel:
        groups[(case_kind(r), r.get("strain_amplitude"), r.get("angular_frequency"), r.get("sweep"))].append(r)
    many = len({k[3] for k in groups}) > len({k[:3] for k in groups})
    for key in sorted(groups, key=str):
        kind = key[0]
        g = sorted(groups[key], key=relative_rate)
        x = [relative_rate(r) for r in g]
        y = [r["median_gap"] for r in g]
        label = f"{kind} $\\gamma_0$={key[1]:g} $\\omega$={key[2]:g}" + (f" [{key[3]}]" if many else "")
        ax.plot(x, y, "o" if kind == "repulsive" else "*", ms=7 if kind == "repulsive" else 10,
                mfc="none" if kind == "repulsive" else None, label=label)
    h_ss = _ss_median(rows)
    if h_ss is not None:
        ax.axhline(h_ss, color="k", ls="--", lw=1, label=r"$\langle h\rangle_{SS}$")
    ax.set_xscale("log")
    ax.set_xlabel(r"Sr$_{repl.}$ (repulsive), Sr$_{attr.}$ (adhesive)")
    ax.set_ylabel(r"median gap $\langle h\rangle$ [a]")
    ax.legend(fontsize=7)
    return _save(fig, out)


def _fit_text(fit: Any) -> str:
    if fit is None:
        return "no fit"
    txt = fit.label()
    if fit.preferred != "two_regime" and math.isfinite(fit.slope):
        txt += f"; 2-regime s = {fit.slope:+.3f}" + (f" ± {fit.slope_err:.3f}" if math.isfinite(fit.slope_err) else "")
    return txt


def _draw_fit(ax, fit: Any, color: Any) -> None:
    if fit is None:
        return
    xx = np.geomspace(fit.sr.min(), fit.sr.max(), 80)
    ax.plot(xx, fit(xx, model=fit.preferred), "--" if fit.preferred == "two_regime" else ":", color=color, lw=1)


def _ss_series(rows: list[dict[str, Any]], kind: str) -> list[ViscositySeries]:
    return [s for s in viscosity_series(rows) if s.kind == kind and s.flow == "steady"]


def figure_viscosity_n(rows: list[dict[str, Any]], out: str | Path, cycles: Any = None,
                       ns: Sequence[int] = (40, 400), window: int = 10, common: bool = True,
                       final: bool = True) -> Path:
    """Fig. 2 at fixed cycle numbers: |eta*|(n) of OS series and SS eta_R vs Sr, two-regime fits."""
    cycles = _cycles_or_error(cycles, "viscosity-n")
    series = viscosity_at_cycles(rows, cycles, ns, window, common, final)
    kinds = [k for k in ("repulsive", "adhesive") if any(s.kind == k for s in series)]
    if not kinds:
        raise FigureError("no oscillatory repulsive or adhesive case with an Sr and enough cycles in the cycle table")
    fig, axes = _new_figure(len(kinds), width=6.5, height=5.0)
    cmap = _cmap("plasma")
    for ax, kind, letter in zip(axes[0], kinds, "ab"):
        mine = [s for s in series if s.kind == kind]
        keys = list(dict.fromkeys(s.key for s in mine))
        markers = dict(zip(keys, "osD^v<>ph*" * 4))
        nums = sorted({s.n for s in mine if s.n != "final"})
        colors = {n: cmap(0.85 * k / max(len(nums) - 1, 1)) for k, n in enumerate(nums)}
        colors["final"] = "k"
        for s in mine:
            col = colors[s.n]
            mk = markers[s.key]
            end = s.n == "final"
            filled = np.array([st == "steady" for st in s.state]) if end else np.ones(s.sr.size, bool)
            tag = "end of run" if end else f"n = {s.n}"
            label = f"{s.label}, {tag}: {_fit_text(s.fit)}"
            ms, z = (8, 4) if end else (5, 3)
            ax.errorbar(s.sr, s.eta, yerr=s.err, fmt="none", ecolor=col, elinewidth=0.8, zorder=2)
            if filled.any():
                ax.plot(s.sr[filled], s.eta[filled], mk, color=col, ms=ms, ls="none", label=label, zorder=z,
                        alpha=0.9 if end else 1.0)
            if (~filled).any():
                ax.plot(s.sr[~filled], s.eta[~filled], mk, mfc="white", mec=col, mew=1.5, ms=ms, ls="none",
                        zorder=z + 1, label=None if filled.any() else label)
            _draw_fit(ax, s.fit, col)
        for ss in _ss_series(rows, kind):
            label = ss.label + (f": {ss.fit.label()}" if ss.fit is not None else "")
            ax.errorbar(ss.sr, ss.eta, yerr=ss.err, fmt="s-", color="0.4", ms=4, lw=1, label=label, zorder=2)
            ax.fill_between(ss.sr, ss.eta - ss.err, ss.eta + ss.err, color="0.4", alpha=0.15, lw=0)
        ax.plot([], [], "o", color="k", label="end of run: filled steady, open capped / drifting")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"Sr$_{repl.}$" if kind == "repulsive" else r"Sr$_{attr.}$ (measured)")
        ax.set_ylabel(r"$|\eta^*_R|$ after n cycles (OS), $\eta_R$ (SS)")
        ax.set_title(f"({letter}) {kind}, window {window} cycles")
        ax.legend(fontsize=5.5, loc="best")
    return _save(fig, out)


def figure_slope_n(rows: list[dict[str, Any]], out: str | Path, cycles: Any = None,
                   ns: Sequence[int] | None = None, window: int = 10) -> Path:
    """The fitted slope s(n) of each OS series, ± SE with its 95 % band; the paper's ±1/5 dashed."""
    cycles = _cycles_or_error(cycles, "slope-n")
    series = slopes_vs_cycles(rows, cycles, ns, window)
    kinds = [k for k in ("repulsive", "adhesive") if any(s.kind == k for s in series)]
    if not kinds:
        raise FigureError("no oscillatory series with at least 3 cases at 2 Sr and enough cycles for a slope")
    fig, axes = _new_figure(len(kinds), width=5.5, height=4.2)
    for ax, kind, letter in zip(axes[0], kinds, "ab"):
        for k, s in enumerate(x for x in series if x.kind == kind):
            col = f"C{k % 10}"
            ax.fill_between(s.n, np.where(np.isfinite(s.ci_low), s.ci_low, np.nan),
                            np.where(np.isfinite(s.ci_high), s.ci_high, np.nan), color=col, alpha=0.15, lw=0)
            ax.errorbar(s.n, s.slope, yerr=np.where(np.isfinite(s.err), s.err, 0.0), fmt="-", color=col, lw=1,
                        label=s.label)
            two = np.array([p == "two_regime" for p in s.preferred])
            ax.plot(s.n[two], s.slope[two], "o", color=col, ms=5)
            ax.plot(s.n[~two], s.slope[~two], "o", mfc="white", mec=col, ms=5)
        target = 0.2 if kind == "repulsive" else -0.2
        ax.axhline(target, color="k", ls="--", lw=0.8, label=f"paper: {target:+.1f}")
        ax.axhline(0.0, color="0.5", ls=":", lw=0.8)
        ax.plot([], [], "o", mfc="white", mec="k", label="open: plateau / power law preferred")
        ax.set_xscale("log")
        ax.set_xlabel("cycles n")
        ax.set_ylabel(r"slope s of $|\eta^*_R|$ vs Sr (two-regime fit)")
        ax.set_title(f"({letter}) {kind}, window {window} cycles")
        ax.legend(fontsize=6)
    return _save(fig, out)


def figure_transient(rows: list[dict[str, Any]], out: str | Path, cycles: Any = None, window: int = 10,
                     max_groups: int = 4, n_bootstrap: int = 100, normalise: str = "first") -> Path:
    """eta*(n) of every OS case and its collapse against n Sr^alpha gamma0^beta, per group."""
    cycles = _cycles_or_error(cycles, "transient")
    groups = transient_collapses(rows, cycles, window, n_bootstrap=n_bootstrap, normalise=normalise)
    if not groups:
        raise FigureError(f"no oscillatory case with an Sr and at least {max(window, 3)} cycles in the cycle table")
    groups = groups[:max_groups]
    fig, axes = _new_figure(2, len(groups), width=5.5, height=4.0)
    cmap = _cmap("viridis")
    styles = ["-", "--", ":", "-."]
    for r, (label, g, tc) in enumerate(groups):
        ax0, ax1 = axes[r, 0], axes[r, 1]
        lsr = np.log10([c.sr for c in g])
        span = max(float(np.ptp(lsr)), 1e-9)
        g0s = sorted({c.gamma0 for c in g})
        for i, c in enumerate(g):
            col = cmap((lsr[i] - lsr.min()) / span)
            ls = styles[g0s.index(c.gamma0) % len(styles)]
            ax0.plot(*_thin(c.n.astype(float), c.eta_star), ls, color=col, lw=0.9)
        for k, g0 in enumerate(g0s):
            ax0.plot([], [], styles[k % len(styles)], color="k", label=f"$\\gamma_0$={g0:g}")
        ax0.set_xscale("log")
        ax0.set_xlabel("cycles n")
        ax0.set_ylabel(r"$|\eta^*_R|(n)$")
        ax0.set_title(f"{label}; colour: log10 Sr {lsr.min():.1f} .. {lsr.max():.1f}", fontsize=7)
        ax0.legend(fontsize=6)
        if isinstance(tc, str):
            ax1.text(0.5, 0.5, f"no collapse fit:\n{tc}", ha="center", va="center", fontsize=7, wrap=True,
                     transform=ax1.transAxes)
            ax1.set_axis_off()
            continue
        for j, i in enumerate(tc.included):
            c = g[int(i)]
            col = cmap((lsr[int(i)] - lsr.min()) / span)
            ls = styles[g0s.index(c.gamma0) % len(styles)]
            xx, yy = _thin(tc.x(int(i)), tc.y[int(i)])
            ax1.plot(xx, yy, ls, color=col, lw=0.9)
        mx, my, mk = tc.master_curve
        ax1.plot(mx[mk >= 2], my[mk >= 2], "-", color="r", lw=1.5, alpha=0.7, label="master curve (mean)")
        ax1.set_xscale("log")
        what = {"first": r"$(\eta^*-\eta_\infty)/(\eta^*_1-\eta_\infty)$",
                "amplitude": r"$(\eta^*-\eta_\infty)/\Delta$", "none": r"$|\eta^*_R|$"}[tc.normalise]
        ax1.set_ylabel(what)
        bt = f"$\\beta$={tc.beta:+.2f}" if tc.beta_fitted else "$\\beta$=0"
        ax1.set_xlabel(f"$n\\,$Sr$^{{\\alpha}}\\gamma_0^{{\\beta}}$, $\\alpha$={tc.alpha:+.2f}, {bt}")
        title = tc.label(multiline=True)
        alt = _alternative_exponents(tc, g, window)
        if alt:
            title += f"\n{alt}"
        ax1.set_title(title, fontsize=7)
        if tc.excluded:
            ax1.plot([], [], " ", label=f"{len(tc.excluded)} series without a transient left out")
        ax1.legend(fontsize=6)
    return _save(fig, out)
