"""Figures of collected sweeps: the registry of ``rheodem figure NAME`` and the generic
figures.

:data:`FIGURES` maps each name to its drawing function ``(rows, out, **options) -> path``:
the paper's recipes (:mod:`rheodem.figures.paper`: ``viscosity``, ``budget``, ``gaps``,
``median-gap``, ``viscosity-n``, ``slope-n``, ``transient``) and the flow curve below;
:data:`CYCLE_FIGURES` need the per-cycle table too (keyword ``cycles``). Rows come from
:func:`rheodem.sweep.series.load_rows` / :func:`~rheodem.sweep.series.load_tables`.

Flow curves (``flow-curve``): eta_r against the shear stress and against the shear rate of
every steady (imposed rate) and stress (imposed stress) case, on the same axes: a stress
case is at its imposed sigma and its measured rate sigma / eta_r, a rate case at its
imposed rate and its measured stress eta_r gamma_dot; cases that differ only in the
imposed rate or stress (and the seed) are one curve (:func:`flow_curve_series`).

Figures are written with matplotlib's Agg canvas (no display needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from rheodem.figures.base import _new_figure, _save
from rheodem.figures.paper import (figure_budget, figure_gaps, figure_median_gap, figure_slope_n,
                                   figure_transient, figure_viscosity, figure_viscosity_n)
from rheodem.sweep.series import FigureError, flow_curve_series

__all__ = ["FIGURES", "CYCLE_FIGURES", "FigureError", "figure_flow_curve"]


def figure_flow_curve(rows: list[dict[str, Any]], out: str | Path) -> Path:
    """Flow curves: (a) eta_r against Sigma_xy, (b) eta_r against gamma_dot; imposed stress
    (filled circles, the measured rate with its error) and imposed rate (open squares, the
    measured stress) on the same axes, one colour per curve."""
    series = flow_curve_series(rows)
    if not series:
        raise FigureError("no finished steady or stress case with a viscosity (a flow curve needs rows with "
                          "flow = steady or stress and eta_r)")
    fig, axes = _new_figure(2, width=5.5, height=4.5)
    ax_s, ax_r = axes[0]
    for k, (label, pts) in enumerate(series):
        color = f"C{k % 10}"
        for control, marker, face in (("stress", "o", color), ("rate", "s", "none")):
            p = [q for q in pts if q.control == control]
            if not p:
                continue
            sig = np.array([q.stress for q in p])
            rate = np.array([q.rate for q in p])
            eta = np.array([q.eta for q in p])
            e = np.array([q.eta_err for q in p])
            lab = f"{label} ({'imposed stress' if control == 'stress' else 'imposed rate'})"
            ax_s.errorbar(sig, eta, yerr=e, xerr=[q.stress_err for q in p], fmt=marker, mfc=face, mec=color,
                          color=color, ms=6, ls="-" if control == "stress" else "none", lw=1, label=lab)
            ax_r.errorbar(rate, eta, yerr=e, xerr=[q.rate_err for q in p], fmt=marker, mfc=face, mec=color,
                          color=color, ms=6, ls="-" if control == "stress" else "none", lw=1, label=lab)
    for ax, xl, letter in ((ax_s, r"shear stress $\Sigma_{xy}$ [$\mu_f$/time]", "a"),
                           (ax_r, r"shear rate $\dot\gamma$ [1/time]", "b")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xl)
        ax.set_ylabel(r"$\eta_r$")
        ax.set_title(f"({letter}) " + (r"$\eta_r(\Sigma)$" if letter == "a" else r"$\eta_r(\dot\gamma)$"))
        ax.legend(fontsize=7, loc="best")
    return _save(fig, out)


#: Figure name (as in ``rheodem figure NAME``) -> drawing function ``(rows, out) -> path``.
FIGURES: dict[str, Callable[..., Path]] = {
    "viscosity": figure_viscosity,
    "budget": figure_budget,
    "gaps": figure_gaps,
    "median-gap": figure_median_gap,
    "viscosity-n": figure_viscosity_n,
    "slope-n": figure_slope_n,
    "transient": figure_transient,
    "flow-curve": figure_flow_curve,
}
#: Figures that also need the per-cycle table (keyword ``cycles``).
CYCLE_FIGURES = frozenset({"viscosity-n", "slope-n", "transient"})
