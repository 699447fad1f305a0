"""Figures of the rheometer analysis (matplotlib, no pyplot state; PNG files).

* :func:`plot_time_sweeps` -- η'_R and η''_R against γ_tot, one panel per test,
  plateau window shaded and plateau means drawn.
* :func:`plot_master_curve` -- plateau |η*|_R against ω γ0 with the power-law fit and
  the steady η_R level.
* :func:`plot_cox_merz` -- flow curve η_R(γ̇) with the OS plateaus at matching rate,
  and N1(γ̇).
* :func:`plot_overlay` -- shifted experiment and simulation against Sr, both slopes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure

from rheodem.experiment.mastercurve import CoxMerz, FlowCurveSummary, MasterCurve, _group_labels
from rheodem.experiment.overlay import Overlay
from rheodem.experiment.timesweep import RelativeSweep, SweepPlateau

__all__ = ["plot_time_sweeps", "plot_master_curve", "plot_cox_merz", "plot_overlay"]


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def _fmt_fit(slope: float, err: float) -> str:
    return f"slope {slope:.3f} ± {err:.3f}" if math.isfinite(err) else f"slope {slope:.3f}"


def plot_time_sweeps(sweeps: Sequence[RelativeSweep], plateaus: Sequence[SweepPlateau],
                     path: str | Path, ncols: int = 5) -> Path:
    """One panel per test (sorted by γ0, then ω): η'_R (left axis) and η''_R (right axis) vs γ_tot."""
    n = len(sweeps)
    if n == 0:
        raise ValueError("plot_time_sweeps: no tests")
    order = sorted(range(n), key=lambda i: (sweeps[i].gamma0, sweeps[i].omega))
    sweeps = [sweeps[i] for i in order]
    plateaus = [plateaus[i] for i in order]
    ncols = min(ncols, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(3.0 * ncols, 2.3 * nrows))
    for k, (s, p) in enumerate(zip(sweeps, plateaus)):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        g = s.gamma_tot
        ax.plot(g, s.eta_prime_r, ".", ms=2.5, color="C0")
        ax.axhline(p.eta_prime_r.mean, color="C0", lw=0.8)
        ax.axvspan(p.gamma_tot_start, p.gamma_tot_end, color="0.9", zorder=0)
        ax.set_xscale("log")
        ax.tick_params(labelsize=7)
        ax2 = ax.twinx()
        ax2.plot(g, s.eta_double_prime_r, ".", ms=2.0, color="C3")
        ax2.axhline(p.eta_double_prime_r.mean, color="C3", lw=0.8)
        ax2.tick_params(labelsize=7, colors="C3")
        flag = "" if p.steady else " (drift)"
        ax.set_title(f"γ0 = {100 * s.gamma0:.3g} %, ω = {s.omega:.3g} rad/s{flag}", fontsize=8)
        if k % ncols == 0:
            ax.set_ylabel("η'_R", color="C0", fontsize=8)
        if (k + 1) % ncols == 0 or k == n - 1:
            ax2.set_ylabel("η''_R", color="C3", fontsize=8)
        if k >= n - ncols:
            ax.set_xlabel("γ_tot = 4 γ0 n_cyc", fontsize=8)
    fig.suptitle("Time sweeps: η'_R (blue) and η''_R (red); grey = plateau window", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_master_curve(mc: MasterCurve, path: str | Path, omegas: np.ndarray | None = None,
                      eta_r_ss: float | None = None) -> Path:
    """Plateau |η*|_R against ω γ0: fitted tests filled, others open; fit line; SS level dashed."""
    fig = Figure(figsize=(5.2, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    x, y, e = mc.max_rate, mc.eta_star_r, mc.eta_star_r_err
    markers = "osD^v<>p"
    labels = np.zeros(x.size, int) if omegas is None else _group_labels(np.asarray(omegas, float), 0.05)
    for j in range(int(labels.max()) + 1):
        sel = labels == j
        lab = "" if omegas is None else f"ω = {float(np.median(omegas[sel])):.3g} rad/s"
        m = markers[j % len(markers)]
        fit_sel = sel & mc.in_fit
        out_sel = sel & ~mc.in_fit
        ax.errorbar(x[fit_sel], y[fit_sel], yerr=e[fit_sel], fmt=m, color=f"C{j}", ms=5, label=lab)
        if out_sel.any():
            ax.errorbar(x[out_sel], y[out_sel], yerr=e[out_sel], fmt=m, mfc="none", color=f"C{j}", ms=5)
    xf = x[mc.in_fit]
    xx = np.logspace(math.log10(xf.min()), math.log10(xf.max()), 50)
    ax.plot(xx, mc.fit(xx), "k-", lw=1.2,
            label=f"fit: {_fmt_fit(mc.fit.slope, mc.fit.slope_err)}")
    if eta_r_ss is not None and math.isfinite(eta_r_ss):
        ax.axhline(eta_r_ss, color="k", ls="--", lw=0.9, label=f"steady η_R = {eta_r_ss:.3g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("maximal shear rate ω γ0 [1/s]")
    ax.set_ylabel("plateau η*_R")
    ax.set_title(f"Master curve (open: γ0 ≥ γ0_c = {mc.regimes.gamma0_c:.3g} or outside range)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_cox_merz(flow: FlowCurveSummary, cm: CoxMerz, path: str | Path) -> Path:
    """(a) η_R(γ̇) and |η*|_R at matching rate; (b) N1(γ̇) with the linear fit."""
    fig = Figure(figsize=(9.0, 3.8))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(flow.shear_rate, flow.eta_r, "ko-", ms=4, lw=0.8, label="steady η_R(γ̇)")
    ax.axhline(flow.eta_r_mean, color="k", ls="--", lw=0.8,
               label=f"mean η_R = {flow.eta_r_mean:.3g} ± {flow.eta_r_err:.2g}")
    lab = "ω γ0" if cm.rate_kind == "max" else "ω"
    ax.errorbar(cm.rate, cm.eta_star_r, yerr=cm.eta_star_r_err, fmt="s", color="C1", ms=4,
                label=f"plateau |η*|_R at γ̇ = {lab}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"γ̇ or {lab} [1/s]")
    ax.set_ylabel("relative viscosity")
    fin = cm.ratio[np.isfinite(cm.ratio)]
    rng = f"{fin.min():.2g}–{fin.max():.2g}" if fin.size else "n/a"
    ax.set_title(f"Cox–Merz: |η*|_R/η_R = {rng} (mean {cm.mean_ratio:.3g}); flow-curve slope "
                 f"{flow.slope:.3f} ± {flow.slope_err:.3f}", fontsize=8)
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    ok = np.isfinite(flow.n1)
    if ok.any():
        ax2.plot(flow.shear_rate[ok], flow.n1[ok], "ko", ms=4)
        xx = np.linspace(0.0, flow.shear_rate[ok].max(), 50)
        ax2.plot(xx, flow.n1_coeff * xx, "r-", lw=1,
                 label=f"N1 = ({flow.n1_coeff:.3g} ± {flow.n1_coeff_err:.2g} Pa·s) γ̇")
        ax2.legend(fontsize=7)
    else:
        ax2.text(0.5, 0.5, "no N1 column", ha="center", transform=ax2.transAxes)
    ax2.set_xlabel("γ̇ [1/s]")
    ax2.set_ylabel("N1 [Pa]")
    fig.tight_layout()
    return _save(fig, path)


def plot_overlay(ov: Overlay, path: str | Path) -> Path:
    """Simulation (SS η_R, OS η*_R) and shifted experiment against Sr, with both power laws."""
    fig = Figure(figsize=(5.6, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    sw = ov.sweep
    if sw.ss_sr.size:
        ax.errorbar(sw.ss_sr, sw.ss_eta_r, yerr=np.where(np.isfinite(sw.ss_eta_r_err), sw.ss_eta_r_err, 0.0),
                    fmt="o", mfc="none", color="0.4", ms=5, label="simulation SS η_R")
        ax.axhline(ov.sim_ss_eta_r, color="0.4", ls=":", lw=0.9)
    ax.errorbar(sw.os_sr, sw.os_eta_star, yerr=np.where(np.isfinite(sw.os_eta_star_err), sw.os_eta_star_err, 0.0),
                fmt="o", color="C0", ms=5, label="simulation OS η*_R")
    lo, hi = ov.sim_sr_range
    in_range = (sw.os_sr >= (lo if lo is not None else 0.0)) & (sw.os_sr <= (hi if hi is not None else np.inf))
    xr = sw.os_sr[in_range] if in_range.any() else sw.os_sr
    xs = np.logspace(math.log10(xr.min()), math.log10(xr.max()), 50)
    ax.plot(xs, ov.sim_fit(xs), "C0-", lw=1,
            label=f"simulation {_fmt_fit(ov.sim_fit.slope, ov.sim_fit.slope_err)}")
    ax.errorbar(ov.exp_sr, ov.exp_eta_star_r,
                yerr=np.where(np.isfinite(ov.exp_eta_star_r_err), ov.exp_eta_star_r_err, 0.0),
                fmt="s", color="C1", ms=4, label="experiment (shifted)")
    xe = np.logspace(math.log10(ov.exp_sr.min()), math.log10(ov.exp_sr.max()), 50)
    ax.plot(xe, ov.exp_fit(xe), "C1--", lw=1,
            label=f"experiment {_fmt_fit(ov.exp_fit.slope, ov.exp_fit.slope_err)}")
    if ov.factors.sr_crit is not None:
        ax.axvline(ov.factors.sr_crit, color="k", ls="--", lw=0.7, label=f"Sr_crit = {ov.factors.sr_crit:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(sw.sr_column.replace("sr_", "Sr_"))
    ax.set_ylabel("η_R, η*_R")
    f = ov.factors
    ax.set_title(f"shift: η × {f.vertical:.3g} ({f.vertical_method}), Sr = {f.horizontal:.3g} s × ω γ0 "
                 f"({f.horizontal_method})", fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
