"""Per-cycle series of the oscillatory cases of a sweep (the data of the transient figures).

From the per-cycle table (:class:`rheodem.sweep.tables.CycleTable`) merged with the result
rows: :func:`case_cycle_series` (|eta*|(n) of each case), :func:`viscosity_at_cycles` (each
series at fixed cycle numbers n, with the two-regime fit
:class:`rheodem.analysis.regimes.TwoRegimeFit`), :func:`slopes_vs_cycles` (the fitted slope
s(n)) and :func:`transient_collapses` (the collapse of eta*(n) against n Sr^alpha gamma0^beta,
:class:`rheodem.analysis.transient.TransientCollapse`). The value after n cycles is the mean of
cycles n - window + 1 .. n, i.e. the plateau estimate a run stopped at n would give.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from rheodem.sweep.series import FigureError, _series_label, series_key
from rheodem.sweep.tables import CycleTable, case_kind, read_cycle_table

__all__ = ["CaseCycles", "case_cycle_series", "ViscosityAtCycle", "viscosity_at_cycles", "SlopeSeries",
           "slopes_vs_cycles", "transient_collapses"]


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
            if reason == "absorbing":
                state = "absorbing"
            elif reason == "steady" or (reason != "cap" and row.get("steady") is True):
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
    n enters with its plateau: it would have stayed there, which is what the test asserts; one
    that stopped absorbing enters with its last cycle, which every later cycle repeats.
    """
    from rheodem.analysis.statistics import block_average

    if c.n[-1] < n and c.state == "steady" and c.final is not None:
        return c.final
    if c.n[-1] < n and c.state == "absorbing":  # every later cycle repeats the last, exactly
        return float(c.y[-1]), 0.0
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
