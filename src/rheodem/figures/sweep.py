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

Flow curves (``flow-curve``): eta_r against the shear stress and against the shear rate of
every steady (imposed rate) and stress (imposed stress) case, on the same axes: a stress
case is at its imposed sigma and its measured rate sigma / eta_r, a rate case at its
imposed rate and its measured stress eta_r gamma_dot; cases that differ only in the
imposed rate or stress (and the seed) are one curve (:func:`flow_curve_series`).

A *series* is the cases that share everything but the force level (``repulsion.sr``,
``repulsion.force``, ``attraction.hamaker``) and the seed: same sweep, flow, gamma0,
omega and other swept keys (:func:`series_key`).

Kind of a case: ``adhesive`` when it has attraction (``attraction_force_at_contact``),
else ``repulsive`` when it has repulsion (``repulsion_force``), else ``none`` (left out).
Figures are written with matplotlib's Agg canvas (no display needed).
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from rheodem.config import SCHEMA

__all__ = ["FigureError", "PowerLaw", "fit_power_law", "load_rows", "load_tables", "ViscositySeries",
           "viscosity_series", "case_kind", "relative_rate", "series_key", "FORCE_KEYS",
           "CaseCycles", "case_cycle_series", "ViscosityAtCycle", "viscosity_at_cycles", "SlopeSeries",
           "slopes_vs_cycles", "transient_collapses",
           "figure_viscosity", "figure_budget", "figure_gaps", "figure_median_gap", "figure_viscosity_n",
           "figure_slope_n", "figure_transient", "FIGURES", "CYCLE_FIGURES", "CONTRIBUTIONS",
           "FlowCurvePoint", "flow_curve_series", "figure_flow_curve"]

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
            if _is_cycle_table(p):
                continue
            rows.extend(read_results_csv(p))
        else:
            raise FileNotFoundError(f"{p}: neither a sweep directory nor a results CSV file")
    return [r for r in rows if r.get("status") == "finished" and r.get("flow") is not None]


def _is_cycle_table(path: Path) -> bool:
    """A ``cycles.csv`` / ``cycles.parquet`` (has the per-cycle columns) rather than a results table."""
    if path.suffix == ".parquet":
        try:
            import pyarrow.parquet as pq

            names = set(pq.read_schema(path).names)
        except Exception:  # noqa: BLE001 - not a readable parquet file: not a cycle table
            return False
    else:
        try:
            with path.open() as fh:
                names = {c.strip().strip('"') for c in fh.readline().split(",")}
        except (OSError, UnicodeDecodeError):
            return False
    return {"case", "n", "gamma_tot", "eta_star"} <= names


def _sibling_cycles(path: Path) -> Path | None:
    """The cycle table written next to a results CSV: ``cycles.csv`` next to ``results.csv``,
    ``NAME_cycles.csv`` next to ``NAME.csv`` (or the ``.parquet`` of either)."""
    stems = ["cycles"] if path.stem == "results" else [f"{path.stem}_cycles", f"{path.stem}.cycles"]
    for stem in stems:
        for ext in (".csv", ".parquet"):
            q = path.with_name(stem + ext)
            if q.is_file():
                return q
    return None


def load_tables(sources: Sequence[str | Path], **collect_settings: Any):
    """``(rows, cycles)``: finished result rows (as :func:`load_rows`) and the per-cycle table.

    Sources: sweep directories (collected, caches used), results CSV files (their cycle
    table is picked up next to them, see :func:`_sibling_cycles`) and cycle tables
    (``cycles.csv`` / ``.parquet``, recognised by their columns). ``cycles`` is None
    when no source has one.
    """
    from rheodem.sweep.collect import CycleTable, collect_tables, read_cycle_table, read_results_csv

    rows: list[dict[str, Any]] = []
    tables = []
    seen: set[Path] = set()
    for src in sources:
        p = Path(src)
        if p.is_dir():
            r, t = collect_tables(p, **collect_settings)
            rows.extend(r)
            tables.append(t)
        elif p.is_file():
            if _is_cycle_table(p):
                if p.resolve() not in seen:
                    seen.add(p.resolve())
                    tables.append(read_cycle_table(p))
                continue
            rows.extend(read_results_csv(p))
            sib = _sibling_cycles(p)
            if sib is not None and sib.resolve() not in seen:
                seen.add(sib.resolve())
                tables.append(read_cycle_table(sib))
        else:
            raise FileNotFoundError(f"{p}: neither a sweep directory nor a results or cycles table")
    rows = [r for r in rows if r.get("status") == "finished" and r.get("flow") is not None]
    cycles = CycleTable.concat(tables) if tables else None
    return rows, (cycles if cycles is not None and len(cycles) else None)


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


#: Swept keys that set the force level (the abscissa Sr of a series), and the seed (replicas):
#: cases that differ only in these belong to one series.
FORCE_KEYS = frozenset({"repulsion.sr", "repulsion.force", "attraction.hamaker", "system.seed"})
_KEY_SHOWN = {"flow.strain_amplitude", "flow.angular_frequency", "system.size_ratio", "flow.type"}
#: Swept keys that are not physics (a run-length cap): kept in the series key, not in labels.
_KEY_HIDDEN = {"flow.max_cycles", "flow.max_strain"}


def _other_keys(row: dict[str, Any]) -> list[tuple[str, Any]]:
    """Swept configuration keys (``section.key``) of a row other than the force level and seed."""
    out = []
    for k in sorted(row):
        sec, dot, key = k.partition(".")
        if not dot or k in FORCE_KEYS or row[k] is None or sec not in SCHEMA or key not in SCHEMA[sec]:
            continue
        out.append((k, row[k]))
    return out


def series_key(row: dict[str, Any], with_amplitude: bool = True) -> tuple:
    """Key of the series of a case: sweep, flow, (gamma0), omega and every other swept key
    except :data:`FORCE_KEYS` (so seeds and force levels are points of one series)."""
    key: list[Any] = [row.get("sweep"), row.get("flow")]
    if _is_os(row):
        key += [row.get("strain_amplitude") if with_amplitude else None, row.get("angular_frequency")]
    for k, v in _other_keys(row):
        if k == "flow.strain_amplitude" and not with_amplitude:
            continue
        key.append((k, json.dumps(v, sort_keys=True, default=str)))
    return tuple(key)


_series_key = series_key  # the name used by the figures before it became public


def _series_label(row: dict[str, Any], many_sweeps: bool, with_amplitude: bool = True) -> str:
    lab = "OS" if _is_os(row) else "SS"
    if _is_os(row):
        if with_amplitude:
            lab += f" $\\gamma_0$={row.get('strain_amplitude'):g}"
        lab += f" $\\omega$={row.get('angular_frequency'):g}"
    if row.get("system.size_ratio") is not None:
        lab += f" $\\lambda$={row['system.size_ratio']:g}"
    for k, v in _other_keys(row):
        if k in _KEY_SHOWN or k in _KEY_HIDDEN:
            continue
        if k == "system.configuration":  # a file: its name, or the authors' packing tag in it
            stem = Path(str(v)).stem
            m = re.search(r"(Bidi[0-9.]+|Mono)", stem)
            lab += f" {m.group(1) if m else stem}"
        else:
            lab += f" {k.partition('.')[2]}={v:g}" if isinstance(v, (int, float)) else f" {k.partition('.')[2]}={v}"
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


# ---------------------------------------------------------------------- transients
@dataclass
class CaseCycles:
    """One oscillatory case of the cycle table, with what the figures need.

    Attributes:
        case: hash; meta: the case's constants (cycle table) updated with its results row
            (finished cases); kind: ``repulsive``/``adhesive``; sr: its relative shear rate
            (None when unknown, e.g. Sr_attr of an unfinished case); gamma0: strain amplitude;
        n, eta_star: cycle numbers (1-based) and |eta*| per cycle (relative);
        final: ``(value, err)`` of the finished run's plateau (None if not finished);
        state: ``"steady"``, ``"capped"``, ``"not steady"`` (finished, drift test failed)
            or ``"running"`` (not finished).
    """

    case: str
    meta: dict[str, Any]
    kind: str
    sr: float | None
    gamma0: float
    n: np.ndarray
    eta_star: np.ndarray
    final: tuple[float, float] | None
    state: str


def _cycles_or_error(cycles: Any, name: str):
    from rheodem.sweep.collect import CycleTable, read_cycle_table

    if cycles is None:
        raise FigureError(f"{name} needs the per-cycle table: give a sweep directory, a cycles.csv, or a "
                          "results CSV with its cycle table next to it (written by `rheodem collect`)")
    if isinstance(cycles, (str, Path)):
        cycles = read_cycle_table(cycles)
    if isinstance(cycles, dict):
        cycles = CycleTable({k: np.asarray(v) for k, v in cycles.items()})
    if not isinstance(cycles, CycleTable):
        raise FigureError(f"{name}: cycles must be a CycleTable, a dict of columns or a path, got "
                          f"{type(cycles).__name__}")
    missing = [c for c in ("case", "kind", "n", "eta_star", "strain_amplitude") if c not in cycles]
    if missing:
        raise FigureError(f"{name}: the cycle table has no column {', '.join(missing)}")
    return cycles


def case_cycle_series(rows: list[dict[str, Any]], cycles: Any) -> list[CaseCycles]:
    """The oscillatory cases of a cycle table, merged with their result rows by case hash."""
    table = _cycles_or_error(cycles, "the cycle figures")
    by_row = {r.get("case"): r for r in rows}
    out: list[CaseCycles] = []
    for case, idx in table.by_case().items():
        meta = table.case_constants(idx)
        row = by_row.get(case)
        if row is not None:
            meta.update({k: v for k, v in row.items() if v is not None})
        kind = meta.get("kind") or case_kind(meta)
        if kind not in ("repulsive", "adhesive") or meta.get("flow", "oscillatory") != "oscillatory":
            continue
        n = np.asarray(table["n"][idx], dtype=np.int64)
        y = np.asarray(table["eta_star"][idx], dtype=np.float64)
        order = np.argsort(n, kind="stable")
        n, y = n[order], y[order]
        ok = np.isfinite(y)
        n, y = n[ok], y[ok]
        g0 = meta.get("strain_amplitude")
        if not n.size or g0 is None:
            continue
        final = None
        state = "running"
        if row is not None and row.get("eta_star") is not None:
            final = (float(row["eta_star"]), float(row.get("eta_star_err") or 0.0))
            reason = row.get("stop_reason")
            if reason == "steady" or (reason != "cap" and row.get("steady") is True):
                state = "steady"
            elif reason == "cap":
                state = "capped"
            else:
                state = "not steady"
        v = meta.get("sr_attr") if kind == "adhesive" else meta.get("sr_repl")
        sr = float(v) if isinstance(v, (int, float)) and math.isfinite(float(v)) and float(v) > 0 else None
        out.append(CaseCycles(case, meta, kind, sr, float(g0), n, y, final, state))
    return out


def _value_at(c: CaseCycles, n: int, window: int) -> tuple[float, float] | None:
    """Mean and block-averaged error of |eta*| over cycles n - window + 1 .. n (None if not all run).

    A case that stopped because it was steady (``until_steady``: the drift test passed) before
    n enters with its plateau: it would have stayed there, which is what the test asserts.
    """
    from rheodem.analysis.statistics import block_average

    if c.n[-1] < n and c.state == "steady" and c.final is not None:
        return c.final
    lo = n - window
    sel = (c.n > lo) & (c.n <= n)
    if int(sel.sum()) < window or c.n[-1] < n:
        return None
    b = block_average(c.eta_star[sel])
    return float(b.mean), float(b.err) if math.isfinite(b.err) else 0.0


def _longest_common_n(g: Sequence[CaseCycles]) -> int:
    """The longest cycle number at which every case of a series has a value: the shortest run
    among those that did not stop steady (a steady case holds its plateau), else the longest."""
    running = [int(c.n[-1]) for c in g if c.state != "steady"]
    return min(running) if running else int(max(c.n[-1] for c in g))


@dataclass
class ViscosityAtCycle:
    """One series of ``viscosity-n`` at one cycle number.

    Attributes:
        kind, label, key: the series; n: the cycle number, or ``"final"`` (the end of each
            finished run); sr, eta, err: points (sorted by Sr); state: per point ``steady``,
            ``capped``, ``not steady`` or ``running`` (for ``n`` given: the case's state at
            its end); cases: their hashes; fit: :class:`~rheodem.analysis.regimes.TwoRegimeFit`
            (None with fewer than 3 points at 2 distinct Sr).
    """

    kind: str
    label: str
    key: tuple
    n: int | str
    sr: np.ndarray
    eta: np.ndarray
    err: np.ndarray
    state: list[str]
    cases: list[str]
    fit: Any


def _fit_regimes(sr: np.ndarray, eta: np.ndarray, err: np.ndarray):
    from rheodem.analysis.regimes import TwoRegimeFit

    use_err = err.size and np.all(np.isfinite(err) & (err > 0))
    try:
        return TwoRegimeFit().compute(sr, eta, err if use_err else None)
    except ValueError:
        return None


def _grouped(cases: list[CaseCycles], with_amplitude: bool = True) -> dict[tuple, list[CaseCycles]]:
    groups: dict[tuple, list[CaseCycles]] = defaultdict(list)
    for c in cases:
        if c.sr is not None:
            groups[(c.kind,) + series_key(c.meta, with_amplitude)].append(c)
    return dict(sorted(groups.items(), key=lambda kv: str(kv[0])))


def viscosity_at_cycles(rows: list[dict[str, Any]], cycles: Any, ns: Sequence[int] = (40, 400),
                        window: int = 10, common: bool = True, final: bool = True) -> list[ViscosityAtCycle]:
    """|eta*| of each OS series at the cycle numbers ``ns`` (and the longest common n, and the
    end of the runs), with a two-regime fit per series and n.

    The value after n cycles is the mean of cycles ``n - window + 1 .. n`` (what the plateau
    of a run stopped at n would be), its error the block-averaged standard error; a case
    enters at n when it ran all of those cycles, or when it stopped steady before n (with its
    plateau); a cycle number is kept only where every case of the series has a value.
    """
    if window < 1:
        raise FigureError(f"window must be >= 1 cycle, got {window}")
    bad = [n for n in ns if int(n) < window]
    if bad:
        raise FigureError(f"cycle numbers {bad} are below the window ({window} cycles)")
    out: list[ViscosityAtCycle] = []
    for key, g in _grouped(case_cycle_series(rows, cycles)).items():
        g = sorted(g, key=lambda c: c.sr)
        levels: list[int | str] = sorted({int(n) for n in ns})
        if common:  # the longest n every case reached or was steady by
            nc = _longest_common_n(g)
            if nc >= window and nc not in levels:
                levels.append(nc)
        if final:
            levels.append("final")
        label = _series_label(g[0].meta, False)
        for lev in levels:
            pts = []
            for c in g:
                v = c.final if lev == "final" else _value_at(c, int(lev), window)
                if v is not None:
                    pts.append((c.sr, v[0], v[1], c.state, c.case))
            if not pts or (lev != "final" and len(pts) < len(g)):
                continue  # a cycle number enters only where the whole series has a value
            sr = np.array([p[0] for p in pts])
            eta = np.array([p[1] for p in pts])
            err = np.array([p[2] for p in pts])
            out.append(ViscosityAtCycle(key[0], label, key, lev, sr, eta, err, [p[3] for p in pts],
                                        [p[4] for p in pts], _fit_regimes(sr, eta, err)))
    return out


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


@dataclass
class SlopeSeries:
    """The two-regime slope of one series against the cycle number.

    Attributes:
        kind, label, key: the series; n: cycle numbers; slope, err: s and its SE;
        ci_low, ci_high: its profile-likelihood 95 % interval; preferred: the model chosen
        at each n (``plateau``, ``power_law``, ``two_regime``); n_points: points per fit.
    """

    kind: str
    label: str
    key: tuple
    n: np.ndarray
    slope: np.ndarray
    err: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    preferred: list[str]
    n_points: np.ndarray


def slopes_vs_cycles(rows: list[dict[str, Any]], cycles: Any, ns: Sequence[int] | None = None,
                     window: int = 10, n_levels: int = 12) -> list[SlopeSeries]:
    """Two-regime slope of each OS series at cycle numbers ``ns`` (default: ``n_levels``
    log-spaced values from ``window`` to the longest n common to the series' cases)."""
    if window < 1:
        raise FigureError(f"window must be >= 1 cycle, got {window}")
    out: list[SlopeSeries] = []
    for key, g in _grouped(case_cycle_series(rows, cycles)).items():
        nc = _longest_common_n(g)
        if ns is None:
            if nc < window:
                continue
            levels = np.unique(np.geomspace(window, nc, n_levels).round().astype(int))
        else:
            levels = np.array(sorted({int(n) for n in ns if int(n) >= window}), dtype=int)
        res = []
        for n in levels:
            pts = [(c.sr, *v) for c in g if (v := _value_at(c, int(n), window)) is not None]
            if len(pts) < 3:
                continue
            a = np.array(pts)
            fit = _fit_regimes(a[:, 0], a[:, 1], a[:, 2])
            if fit is None or not math.isfinite(fit.slope):
                continue
            lo, hi = fit.slope_ci
            res.append((n, fit.slope, fit.slope_err, lo, hi, fit.preferred, fit.n))
        if not res:
            continue
        cols = list(zip(*res))
        out.append(SlopeSeries(key[0], _series_label(g[0].meta, False), key, np.array(cols[0]),
                               np.array(cols[1], float), np.array(cols[2], float), np.array(cols[3], float),
                               np.array(cols[4], float), list(cols[5]), np.array(cols[6])))
    return out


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


def transient_collapses(rows: list[dict[str, Any]], cycles: Any, window: int = 10,
                        **collapse_settings: Any) -> list[tuple[str, list[CaseCycles], Any]]:
    """Per group of OS series that differ only in gamma0 (and the force level): ``(label, cases,
    TransientCollapse or the reason it could not be computed)``."""
    from rheodem.analysis.transient import TransientCollapse

    out = []
    for key, g in _grouped(case_cycle_series(rows, cycles), with_amplitude=False).items():
        g = [c for c in g if c.n.size >= max(window, 3) and c.n[0] == 1]
        if not g:
            continue
        g.sort(key=lambda c: (c.gamma0, c.sr))
        label = f"{key[0]} " + _series_label(g[0].meta, False, with_amplitude=False)
        try:
            tc = TransientCollapse(window=window, **collapse_settings).compute(
                [c.eta_star for c in g], [c.sr for c in g], [c.gamma0 for c in g], n=[c.n for c in g])
        except ValueError as exc:
            tc = str(exc)
        out.append((label, g, tc))
    return out


def _thin(n: np.ndarray, y: np.ndarray, per_decade: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Every point up to n = 100, then means in log-n bins (for drawing long series)."""
    if n.size <= 200:
        return n, y
    keep = n <= 100
    ln = np.log10(n[~keep])
    b = np.floor(ln * per_decade).astype(np.int64)
    b -= b[0]
    cnt = np.bincount(b)
    nz = cnt > 0
    nn = 10.0 ** (np.bincount(b, weights=ln)[nz] / cnt[nz])
    yy = np.bincount(b, weights=y[~keep])[nz] / cnt[nz]
    return np.concatenate([n[keep], nn]), np.concatenate([y[keep], yy])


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


def _alternative_exponents(tc: Any, cases: list[CaseCycles], window: int) -> str:
    """The exponents with the other normalisation (first cycle <-> fitted amplitude): a check of
    the systematic error of normalising by the first cycle (see TransientCollapse)."""
    from rheodem.analysis.transient import TransientCollapse

    other = {"first": "amplitude", "amplitude": "first"}.get(tc.normalise)
    if other is None:
        return ""
    try:
        alt = TransientCollapse(normalise=other, fit_beta=tc.fit_beta, window=window, n_bootstrap=0).compute(
            [c.eta_star for c in cases], [c.sr for c in cases], [c.gamma0 for c in cases], n=[c.n for c in cases])
    except ValueError:
        return ""
    txt = f"with normalise={other}: α = {alt.alpha:+.2f}"
    if alt.beta_fitted:
        txt += f", β = {alt.beta:+.2f}"
    return txt + f", Q = {alt.quality:.2g}"


def _cmap(name: str):
    import matplotlib

    return matplotlib.colormaps[name]


# ---------------------------------------------------------------------- flow curves
#: Keys that place a case on its flow curve (the control variable, the flow type, the seed).
FLOW_CURVE_KEYS = frozenset({"flow.shear_stress", "flow.shear_rate", "flow.type", "system.seed", "flow.strain",
                             "flow.max_strain"})


@dataclass(frozen=True)
class FlowCurvePoint:
    """One case on a flow curve.

    Attributes:
        control: ``"stress"`` (imposed sigma, measured rate) or ``"rate"``.
        stress, stress_err: Sigma_xy [mu_f/time] (imposed: err 0).
        rate, rate_err: gamma_dot [1/time] (imposed: err 0).
        eta, eta_err: eta_r and its block error.
        case: the case hash.
    """

    control: str
    stress: float
    stress_err: float
    rate: float
    rate_err: float
    eta: float
    eta_err: float
    case: str


def _flow_curve_point(row: dict[str, Any]) -> FlowCurvePoint | None:
    eta, err = row.get("eta_r"), row.get("eta_r_err") or 0.0
    if eta is None or not math.isfinite(float(eta)) or float(eta) <= 0:
        return None
    eta, err = float(eta), float(err)
    if row.get("flow") == "stress":
        sig, rate = row.get("shear_stress"), row.get("rate")
        if sig is None or rate is None:
            return None
        return FlowCurvePoint("stress", float(sig), 0.0, float(rate), float(row.get("rate_err") or 0.0), eta, err,
                              str(row.get("case")))
    if row.get("flow") == "steady":
        rate = row.get("reference_rate")
        if rate is None:
            return None
        rate = float(rate)
        return FlowCurvePoint("rate", eta * rate, err * rate, rate, 0.0, eta, err, str(row.get("case")))
    return None


def flow_curve_series(rows: list[dict[str, Any]]) -> list[tuple[str, list[FlowCurvePoint]]]:
    """``(label, points sorted by stress)`` of every flow curve of the rows: steady and
    stress cases that differ only in :data:`FLOW_CURVE_KEYS` share a curve."""
    groups: dict[tuple, list[FlowCurvePoint]] = defaultdict(list)
    labels: dict[tuple, str] = {}
    for r in rows:
        pt = _flow_curve_point(r)
        if pt is None:
            continue
        others = [(k, json.dumps(r[k], sort_keys=True, default=str)) for k, _ in _other_keys(r)
                  if k not in FLOW_CURVE_KEYS]
        key = tuple(others)  # rate and stress cases of one physical system share a curve across sweeps
        groups[key].append(pt)
        if key not in labels:
            labels[key] = ", ".join(f"{k.partition('.')[2]}={json.loads(v)}" for k, v in others) or "all cases"
    return [(labels[k], sorted(groups[k], key=lambda p: p.stress)) for k in sorted(groups, key=str)]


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
