"""The paper's figures from collected sweeps (Figs. 2-5 of the seed paper).

Every figure is drawn from result rows (:func:`rheodem.sweep.collect.collect` of sweep
directories, or ``results.csv`` files read back), so the committed tables of
``examples/paper/results/`` redraw them without the runs:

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

Kind of a case: ``adhesive`` when it has attraction (``attraction_force_at_contact``),
else ``repulsive`` when it has repulsion (``repulsion_force``), else ``none`` (left out).
Figures are written with matplotlib's Agg canvas (no display needed).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from rheodem.config import SCHEMA

__all__ = ["FigureError", "PowerLaw", "fit_power_law", "load_rows", "ViscositySeries", "viscosity_series", "case_kind", "relative_rate",
           "figure_viscosity", "figure_budget", "figure_gaps", "figure_median_gap", "FIGURES",
           "CONTRIBUTIONS"]

#: Stress contributions in budget order (``budget_values.<c>.value``).
CONTRIBUTIONS = ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction")
_COLORS = {"stokes": "#7f7f7f", "lubrication": "#1f77b4", "contact_normal": "#2ca02c",
           "contact_tangential": "#98df8a", "repulsion": "#d62728", "attraction": "#ff9896"}


class FigureError(ValueError):
    """The rows hold no data for the requested figure."""


# ---------------------------------------------------------------------- data
def load_rows(sources: Sequence[str | Path], **collect_settings: Any) -> list[dict[str, Any]]:
    """Result rows of sweep directories (collected, analyses cached) and/or results CSV files.

    Only finished cases are returned.
    """
    from rheodem.sweep.collect import collect, read_results_csv

    rows: list[dict[str, Any]] = []
    for src in sources:
        p = Path(src)
        if p.is_dir():
            rows.extend(collect(p, **collect_settings))
        elif p.is_file():
            rows.extend(read_results_csv(p))
        else:
            raise FileNotFoundError(f"{p}: neither a sweep directory nor a results CSV file")
    return [r for r in rows if r.get("status") == "finished" and r.get("flow") is not None]


def case_kind(row: dict[str, Any]) -> str:
    """``"adhesive"`` (attraction present), ``"repulsive"`` (repulsion only) or ``"none"``."""
    if row.get("attraction_force_at_contact") is not None or row.get("sr_attr") is not None:
        return "adhesive"
    if row.get("repulsion_force") is not None or row.get("sr_repl") is not None:
        return "repulsive"
    return "none"


def relative_rate(row: dict[str, Any]) -> float | None:
    """The Sr of a case: Sr_attr for adhesive, Sr_repl for repulsive cases."""
    kind = case_kind(row)
    v = row.get("sr_attr") if kind == "adhesive" else row.get("sr_repl") if kind == "repulsive" else None
    return None if v is None or not math.isfinite(float(v)) or float(v) <= 0 else float(v)


def _is_os(row: dict[str, Any]) -> bool:
    return row.get("flow") == "oscillatory"


def _viscosity(row: dict[str, Any]) -> tuple[float | None, float | None]:
    """(value, standard error) of eta_R (SS) or |eta*|_R (OS)."""
    if _is_os(row):
        return row.get("eta_star"), row.get("eta_star_err")
    return row.get("eta_r"), row.get("eta_r_err")


def _series_key(row: dict[str, Any]) -> tuple:
    key: list[Any] = [row.get("sweep"), row.get("flow")]
    if _is_os(row):
        key += [row.get("strain_amplitude"), row.get("angular_frequency")]
    if row.get("system.size_ratio") is not None:
        key.append(("size_ratio", row.get("system.size_ratio")))
    return tuple(key)


def _series_label(row: dict[str, Any], many_sweeps: bool) -> str:
    lab = "OS" if _is_os(row) else "SS"
    if _is_os(row):
        lab += f" $\\gamma_0$={row.get('strain_amplitude'):g} $\\omega$={row.get('angular_frequency'):g}"
    if row.get("system.size_ratio") is not None:
        lab += f" $\\lambda$={row['system.size_ratio']:g}"
    if many_sweeps:
        lab += f" [{row.get('sweep')}]"
    return lab


@dataclass(frozen=True)
class PowerLaw:
    """Least-squares fit log10 y = intercept + slope log10 x.

    Attributes:
        slope, slope_err: exponent and its standard error (nan with fewer than 3 points).
        intercept: log10 prefactor; n: number of points.
    """

    slope: float
    slope_err: float
    intercept: float
    n: int

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return 10.0 ** (self.intercept + self.slope * np.log10(x))

    def label(self) -> str:
        if not math.isfinite(self.slope_err):
            return f"slope {self.slope:+.3f}"
        return f"slope {self.slope:+.3f} ± {self.slope_err:.3f}"


def fit_power_law(x: Iterable[float], y: Iterable[float]) -> PowerLaw:
    """Ordinary least squares of log10 y on log10 x (positive points only).

    The slope's standard error is sqrt(SSR / (n - 2) / sum (lx - mean lx)^2).

    Raises:
        FigureError: fewer than two usable points or a single distinct x.
    """
    xa, ya = np.asarray(list(x), float), np.asarray(list(y), float)
    ok = np.isfinite(xa) & np.isfinite(ya) & (xa > 0) & (ya > 0)
    lx, ly = np.log10(xa[ok]), np.log10(ya[ok])
    n = int(lx.size)
    if n < 2 or np.ptp(lx) == 0:
        raise FigureError("a power-law fit needs at least two points at different Sr")
    sxx = float(((lx - lx.mean()) ** 2).sum())
    slope = float(((lx - lx.mean()) * (ly - ly.mean())).sum() / sxx)
    intercept = float(ly.mean() - slope * lx.mean())
    if n > 2:
        ssr = float(((ly - intercept - slope * lx) ** 2).sum())
        err = math.sqrt(ssr / (n - 2) / sxx)
    else:
        err = math.nan
    return PowerLaw(slope, err, intercept, n)


def _new_figure(ncols: int, nrows: int = 1, width: float = 5.0, height: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False))
    return fig, axes


def _save(fig: Any, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    return out


# ---------------------------------------------------------------------- Fig. 2
@dataclass
class ViscositySeries:
    """One series of Fig. 2: cases of one kind, flow, (gamma0, omega) and sweep, sorted by Sr.

    Attributes:
        kind, flow, label: what the series is; sr, eta, err: its points;
        fit: the power law eta ~ Sr^slope (None with fewer than two distinct Sr).
    """

    kind: str
    flow: str
    label: str
    sr: np.ndarray
    eta: np.ndarray
    err: np.ndarray
    fit: PowerLaw | None


def viscosity_series(rows: list[dict[str, Any]]) -> list[ViscositySeries]:
    """The series of Fig. 2 with their power-law fits (SS first within each kind)."""
    out: list[ViscositySeries] = []
    for kind in ("repulsive", "adhesive"):
        groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
        for r in rows:
            if case_kind(r) == kind and relative_rate(r) and _viscosity(r)[0]:
                groups[_series_key(r)].append(r)
        # name the sweep in the label only when one panel mixes sweeps of the same flow
        many = any(len({k[0] for k in groups if k[1] == flow}) > 1 for flow in ("steady", "oscillatory"))
        for key in sorted(groups, key=lambda k: (k[1] != "steady", str(k))):
            g = sorted(groups[key], key=relative_rate)
            x = np.array([relative_rate(r) for r in g], float)
            y = np.array([_viscosity(r)[0] for r in g], float)
            e = np.array([_viscosity(r)[1] or 0.0 for r in g], float)
            try:
                fit: PowerLaw | None = fit_power_law(x, y)
            except FigureError:
                fit = None
            out.append(ViscositySeries(kind, str(g[0].get("flow")), _series_label(g[0], many), x, y, e, fit))
    return out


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


# ---------------------------------------------------------------------- Fig. 3
def _representatives(rows: list[dict[str, Any]], per_group: int = 3) -> list[tuple[str, dict[str, Any]]]:
    """Lowest, middle and highest Sr of each (kind, flow), labelled like the paper (S1, A2, ...)."""
    out: list[tuple[str, dict[str, Any]]] = []
    for kind, letter in (("repulsive", "R"), ("adhesive", "A")):
        for flow, tag in (("steady", "SS"), ("oscillatory", "OS")):
            g = sorted((r for r in rows if case_kind(r) == kind and r.get("flow") == flow and relative_rate(r)
                        and r.get("budget_values.lubrication.value") is not None), key=relative_rate)
            if not g:
                continue
            idx = sorted(set(np.linspace(0, len(g) - 1, min(per_group, len(g))).round().astype(int).tolist()))
            for k, i in enumerate(idx, 1):
                out.append((f"{tag} {letter}{k}\nSr={relative_rate(g[i]):.2g}", g[i]))
    return out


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


# ---------------------------------------------------------------------- Fig. 4
def _histogram(row: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    e, c = row.get("gap_histogram.edges"), row.get("gap_histogram.counts")
    if not e or not c:
        return None
    edges = np.asarray(json.loads(e) if isinstance(e, str) else e, float)
    counts = np.asarray(json.loads(c) if isinstance(c, str) else c, float)
    if edges.size != counts.size + 1:
        return None
    return edges, counts


def _param_keys(rows: list[dict[str, Any]]) -> list[str]:
    keys: list[str] = []
    for r in rows:
        for k in r:
            sec, dot, key = k.partition(".")
            if dot and sec in SCHEMA and key in SCHEMA[sec] and k not in keys:
                keys.append(k)
    return keys


def _pool_seeds(rows: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """Group cases that differ only in ``system.seed`` (same sweep, same other parameters)."""
    keys = [k for k in _param_keys(rows) if k != "system.seed"]
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r.get("sweep"), r.get("strain_amplitude"), r.get("angular_frequency"),
                *(json.dumps(r.get(k)) for k in keys))].append(r)
    return list(groups.values())


def _ss_median(rows: list[dict[str, Any]], kind: str | None = None) -> float | None:
    vals = [r["median_gap"] for r in rows if r.get("flow") == "steady" and r.get("median_gap") is not None
            and (kind is None or case_kind(r) == kind)]
    return float(np.mean(vals)) if vals else None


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


#: Figure name (as in ``rheodem figure NAME``) -> drawing function ``(rows, out) -> path``.
FIGURES: dict[str, Callable[..., Path]] = {
    "viscosity": figure_viscosity,
    "budget": figure_budget,
    "gaps": figure_gaps,
    "median-gap": figure_median_gap,
}
