"""What the sweep figures draw, as data: result rows loaded, classified, grouped into series
and fitted (no drawing: :mod:`rheodem.figures`).

- :func:`load_rows` / :func:`load_tables`: finished result rows (and the per-cycle table) of
  sweep directories (:func:`rheodem.sweep.collect.collect`) or of ``results.csv`` /
  ``cycles.csv`` files read back, so the committed tables of ``examples/paper/results/``
  give the figures without the runs;
- a *series* is the cases that share everything but the force level (``repulsion.sr``,
  ``repulsion.force``, ``attraction.hamaker``) and the seed: same sweep, flow, gamma0,
  omega and other swept keys (:func:`series_key`); :func:`viscosity_series` gives each
  series of eta_R (SS) / |eta*|_R (OS) against Sr with its least-squares power law
  (:func:`fit_power_law`);
- the kind of a case (:func:`rheodem.sweep.tables.case_kind`): ``adhesive`` when it has
  attraction, else ``repulsive`` when it has repulsion, else ``none`` (left out);
- flow curves (:func:`flow_curve_series`): eta_r of every steady (imposed rate) and stress
  (imposed stress) case at its imposed and measured stress and rate; cases that differ only
  in the imposed rate or stress (and the seed) are one curve.

The per-cycle series of the transient figures are in :mod:`rheodem.sweep.cycle_series`.
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from rheodem.config import SCHEMA
from rheodem.sweep.tables import CycleTable, _is_os, case_kind, read_cycle_table, read_results_csv, relative_rate

__all__ = ["CONTRIBUTIONS", "FigureError", "load_rows", "load_tables", "case_kind", "relative_rate", "series_key",
           "FORCE_KEYS", "PowerLaw", "fit_power_law", "ViscositySeries", "viscosity_series", "FLOW_CURVE_KEYS",
           "FlowCurvePoint", "flow_curve_series"]

#: Stress contributions in budget order (``budget_values.<c>.value``).
CONTRIBUTIONS = ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction")


class FigureError(ValueError):
    """The rows hold no data for the requested figure."""


# ---------------------------------------------------------------------- data
def load_rows(sources: Sequence[str | Path], **collect_settings: Any) -> list[dict[str, Any]]:
    """Result rows of sweep directories (collected, analyses cached) and/or results CSV files.

    Only finished cases are returned.
    """
    from rheodem.sweep.collect import collect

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
    from rheodem.sweep.collect import collect_tables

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
