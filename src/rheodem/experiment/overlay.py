"""Overlay of the experimental master curve on the simulated η*_R(Sr) (the paper's Fig. 2b).

The experiment gives plateau |η*|_R against the maximal shear rate ω γ0 [1/s]; the
simulation gives η*_R (OS) and η_R (SS) against a relative shear rate Sr
(``sr_attr`` or ``sr_repl``). The experiment is mapped onto the simulation by

    Sr_exp = a_h · ω γ0,      η*_R,shifted = a_v · |η*|_R,exp

(a straight-line shift in log–log axes, which leaves the experimental slope
unchanged). The factors are chosen as in the paper or fitted:

* vertical ``"ss"``: ``a_v = η_R,sim(SS) / η_R,exp(SS)`` -- the experimental steady
  relative viscosity is moved onto the simulated one (means over the SS cases /
  the flow curve);
* horizontal ``"sr_crit"``: ``a_h = Sr_crit / γ̇_crit``, where γ̇_crit is given, or
  is where the experimental power law ``C (ω γ0)^s`` reaches the experimental SS
  level ``η_R,sim(SS) / a_v`` (i.e. where the shifted experiment meets the
  simulated Newtonian plateau);
* ``"fit"`` (either one, the other fixed): least squares in log10 of the shifted
  experimental points against the power law fitted to the simulated OS points.
  Both cannot be fitted together: against a straight line only
  ``log a_v - s_sim log a_h`` is determined.
* a number: used as given.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from rheodem.analysis.statistics import PowerLawFit, block_average, power_law_fit
from rheodem.experiment.readers import ExperimentFileError

__all__ = [
    "SweepTable",
    "ExperimentTable",
    "ShiftFactors",
    "Overlay",
    "read_sweep_table",
    "read_experiment_table",
    "shift_factors",
    "overlay",
]

_STEADY = {"steady", "ss", "steady_shear", "steady shear"}
_OSC = {"oscillatory", "os", "oscillatory_shear", "oscillatory shear", "oscillation"}


def _cell_float(path: Path, line: int, column: str, cell: str | None) -> float:
    """Parse a table cell; empty -> nan; garbage -> ExperimentFileError(file, row, column)."""
    if cell is None or not cell.strip():
        return math.nan
    try:
        v = float(cell.strip())
    except ValueError:
        raise ExperimentFileError(path, f"non-numeric value {cell.strip()!r}", row=line, column=column) from None
    return v


def _read_csv(path: Path) -> tuple[list[str], list[tuple[int, dict[str, str]]], int]:
    """Header, ``(line number, row)`` pairs and the header's line number of a CSV table."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ExperimentFileError(path, f"cannot read file: {exc.strerror or exc}") from None
    lines = text.splitlines()
    # skip leading comment lines ("# ...")
    skip = 0
    while skip < len(lines) and (not lines[skip].strip() or lines[skip].lstrip().startswith("#")):
        skip += 1
    reader = csv.DictReader(lines[skip:])
    header = [h.strip() for h in (reader.fieldnames or [])]
    if not header:
        raise ExperimentFileError(path, "empty table")
    reader.fieldnames = header
    rows = [(skip + reader.line_num, row) for row in reader]
    return header, rows, skip + 1


# ----------------------------------------------------------------- sweep table
@dataclass(frozen=True)
class SweepTable:
    """Simulated cases: SS η_R and OS η*_R against a relative shear rate.

    Attributes:
        source: file. sr_column: the Sr column used (``sr_attr`` or ``sr_repl``).
        ss_sr, ss_eta_r, ss_eta_r_err: ``(n_ss,)`` steady cases (err nan if absent).
        os_sr, os_eta_star, os_eta_star_err: ``(n_os,)`` oscillatory cases.
        skipped: rows dropped for an empty Sr or viscosity cell.
    """

    source: str
    sr_column: str
    ss_sr: np.ndarray
    ss_eta_r: np.ndarray
    ss_eta_r_err: np.ndarray
    os_sr: np.ndarray
    os_eta_star: np.ndarray
    os_eta_star_err: np.ndarray
    skipped: int

    @property
    def ss_mean(self) -> tuple[float, float]:
        """Mean SS η_R over the cases and its standard error (``nan`` without SS rows)."""
        if self.ss_eta_r.size == 0:
            return (math.nan, math.nan)
        ba = block_average(self.ss_eta_r)
        return (ba.mean, ba.err)


def read_sweep_table(path: str | Path, sr_column: str | None = None) -> SweepTable:
    """Read a sweep table: one row per simulated case.

    Required columns: ``flow`` (``steady``/``oscillatory``, also ``ss``/``os``),
    ``eta_r`` (SS value) and/or ``eta_star`` (OS value), and ``sr_attr`` and/or
    ``sr_repl``. Optional: ``eta_r_err``, ``eta_star_err``. Other columns are ignored,
    empty cells are allowed (the row is skipped if its Sr or value is empty).

    Args:
        path: CSV file.
        sr_column: ``"sr_attr"`` or ``"sr_repl"``; default ``sr_attr`` if it has any
            value, else ``sr_repl``.
    """
    path = Path(path)
    header, rows, hline = _read_csv(path)
    missing = [c for c in ("flow",) if c not in header]
    if not any(c in header for c in ("eta_r", "eta_star")):
        missing.append("eta_r' or 'eta_star")
    sr_candidates = [c for c in ("sr_attr", "sr_repl") if c in header]
    if not sr_candidates:
        missing.append("sr_attr' or 'sr_repl")
    if missing:
        raise ExperimentFileError(path, "missing column(s) " + ", ".join(f"'{m}'" for m in missing)
                                  + f"; found {', '.join(header)}", row=hline)
    if sr_column is None:
        sr_column = next((c for c in sr_candidates if any((r.get(c) or "").strip() for _, r in rows)),
                         sr_candidates[0])
    elif sr_column not in header:
        raise ExperimentFileError(path, f"no column {sr_column!r}; found {', '.join(header)}", row=hline)
    ss: list[tuple[float, float, float]] = []
    os_: list[tuple[float, float, float]] = []
    skipped = 0
    for line, r in rows:
        flow = (r.get("flow") or "").strip().lower()
        if not flow:
            skipped += 1
            continue
        if flow in _STEADY:
            vcol, ecol, dest = "eta_r", "eta_r_err", ss
        elif flow in _OSC:
            vcol, ecol, dest = "eta_star", "eta_star_err", os_
        else:
            raise ExperimentFileError(path, f"unknown flow {r.get('flow')!r} (expected 'steady' or 'oscillatory')",
                                      row=line, column="flow")
        sr = _cell_float(path, line, sr_column, r.get(sr_column))
        v = _cell_float(path, line, vcol, r.get(vcol))
        e = _cell_float(path, line, ecol, r.get(ecol))
        if not (math.isfinite(sr) and math.isfinite(v)):
            skipped += 1
            continue
        if sr <= 0 or v <= 0:
            raise ExperimentFileError(path, f"{sr_column} and {vcol} must be positive", row=line,
                                      column=sr_column if sr <= 0 else vcol)
        dest.append((sr, v, e))
    if not os_:
        raise ExperimentFileError(path, f"no oscillatory rows with both {sr_column} and eta_star")
    a_ss = np.array(ss, dtype=float).reshape(-1, 3)
    a_os = np.array(os_, dtype=float).reshape(-1, 3)
    return SweepTable(str(path), sr_column, a_ss[:, 0], a_ss[:, 1], a_ss[:, 2],
                      a_os[:, 0], a_os[:, 1], a_os[:, 2], skipped)


# ------------------------------------------------------------ experiment table
@dataclass(frozen=True)
class ExperimentTable:
    """Experimental plateau table (as written by ``rheodem experiment fit``).

    Attributes:
        source: file. max_rate: ``(M,)`` ω γ0 [1/s]; eta_star_r, eta_star_r_err: ``(M,)`` [-].
        use: ``(M,)`` tests to overlay (``in_fit`` column if present, else the
            ω-dependent ``regime``, else all).
        eta_r_ss: experimental steady relative viscosity (flow-curve mean) if known.
    """

    source: str
    max_rate: np.ndarray
    eta_star_r: np.ndarray
    eta_star_r_err: np.ndarray
    use: np.ndarray
    eta_r_ss: float | None


def _truthy(s: str | None) -> bool:
    return (s or "").strip().lower() in ("1", "true", "yes", "y", "t")


def read_experiment_table(path: str | Path) -> ExperimentTable:
    """Read the plateau table (CSV ``plateaus.csv``) or the JSON summary of ``experiment fit``.

    CSV columns: ``max_rate`` (or ``gamma0`` and ``omega``), ``eta_star_r``, optionally
    ``eta_star_r_err``, ``in_fit`` / ``regime``. The JSON form also supplies the
    experimental SS η_R (``flow_curve.eta_r_mean``).
    """
    path = Path(path)
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ExperimentFileError(path, f"cannot read file: {exc.strerror or exc}") from None
        except json.JSONDecodeError as exc:
            raise ExperimentFileError(path, f"invalid JSON: {exc.msg}", row=exc.lineno) from None
        tests = data.get("tests") if isinstance(data, dict) else None
        if not tests:
            raise ExperimentFileError(path, "no 'tests' list in the JSON summary")
        try:
            rate = np.array([float(t["gamma0"]) * float(t["omega"]) for t in tests])
            y = np.array([float(t["eta_star_r"]) for t in tests])
            e = np.array([float(t.get("eta_star_r_err", math.nan)) for t in tests])
        except (KeyError, TypeError, ValueError) as exc:
            raise ExperimentFileError(path, f"bad test record in 'tests': {exc}") from None
        use = np.array([bool(t.get("in_fit", True)) for t in tests])
        fc = data.get("flow_curve") or {}
        eta_ss = fc.get("eta_r_mean")
        return ExperimentTable(str(path), rate, y, e, use, None if eta_ss is None else float(eta_ss))
    header, rows, hline = _read_csv(path)
    has_rate = "max_rate" in header
    need = ["eta_star_r"] + ([] if has_rate or {"gamma0", "omega"} <= set(header) else ["max_rate"])
    missing = [c for c in need if c not in header]
    if missing:
        raise ExperimentFileError(path, "missing column(s) " + ", ".join(repr(m) for m in missing)
                                  + f"; found {', '.join(header)}", row=hline)
    rate, y, e, use = [], [], [], []
    for line, r in rows:
        if has_rate:
            x = _cell_float(path, line, "max_rate", r.get("max_rate"))
        else:
            x = _cell_float(path, line, "gamma0", r.get("gamma0")) * _cell_float(path, line, "omega", r.get("omega"))
        v = _cell_float(path, line, "eta_star_r", r.get("eta_star_r"))
        if not (math.isfinite(x) and math.isfinite(v)):
            raise ExperimentFileError(path, "empty cell", row=line,
                                      column="eta_star_r" if math.isfinite(x) else "max_rate")
        rate.append(x)
        y.append(v)
        e.append(_cell_float(path, line, "eta_star_r_err", r.get("eta_star_r_err")))
        if "in_fit" in header:
            use.append(_truthy(r.get("in_fit")))
        elif "regime" in header:
            use.append((r.get("regime") or "").strip() == "omega-dependent")
        else:
            use.append(True)
    if not rate:
        raise ExperimentFileError(path, "no data rows")
    return ExperimentTable(str(path), np.array(rate), np.array(y), np.array(e), np.array(use, dtype=bool), None)


# ------------------------------------------------------------------ shifting
@dataclass(frozen=True)
class ShiftFactors:
    """Shift of the experiment onto the simulation: Sr = horizontal · ω γ0, η = vertical · |η*|_R.

    Attributes:
        vertical [-], horizontal [s]: the factors.
        vertical_method, horizontal_method: ``"ss"``/``"sr_crit"``/``"fit"``/``"given"``.
        sr_crit: Sr_crit used (``"sr_crit"`` method) or None; rate_crit: the
            experimental γ̇_crit [1/s] mapped onto it, or None.
        rms_log_residual: rms of log10(shifted experiment / simulated OS power law)
            over the overlaid experimental points.
    """

    vertical: float
    horizontal: float
    vertical_method: str
    horizontal_method: str
    sr_crit: float | None
    rate_crit: float | None
    rms_log_residual: float


def shift_factors(exp_rate: np.ndarray, exp_eta: np.ndarray, sim_fit: PowerLawFit, sim_ss_eta_r: float,
                  exp_fit: PowerLawFit | None = None, exp_eta_r_ss: float | None = None,
                  vertical: str | float = "ss", horizontal: str | float = "sr_crit",
                  sr_crit: float = 1.0, rate_crit: float | None = None) -> ShiftFactors:
    """Shift factors of the experimental master curve (see the module docstring).

    Args:
        exp_rate, exp_eta: ``(M,)`` experimental ω γ0 [1/s] and plateau |η*|_R [-] to overlay.
        sim_fit: power law of simulated η*_R(Sr) (OS).
        sim_ss_eta_r: simulated SS η_R (mean over cases) [-].
        exp_fit: power law of the experimental master curve (needed for
            ``horizontal="sr_crit"`` without ``rate_crit``); default fitted to the points.
        exp_eta_r_ss: experimental SS η_R [-] (needed for ``vertical="ss"``).
        vertical: ``"ss"``, ``"fit"`` or a number.
        horizontal: ``"sr_crit"``, ``"fit"`` or a number [s].
        sr_crit: simulated Sr_crit (the paper: ≈ 1 with c = 1e-3).
        rate_crit: experimental γ̇_crit [1/s] mapped to Sr_crit; default derived.
    """
    x = np.asarray(exp_rate, dtype=float)
    y = np.asarray(exp_eta, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 1:
        raise ValueError("shift_factors: no experimental points")
    lx, ly = np.log10(x[ok]), np.log10(y[ok])
    la_s, s_s = math.log10(sim_fit.prefactor), sim_fit.slope

    def _num(v: str | float, name: str) -> float | None:
        if isinstance(v, (int, float)):
            f = float(v)
            if not (math.isfinite(f) and f > 0):
                raise ValueError(f"{name} shift factor must be positive, got {v}")
            return f
        return None

    av, ah = _num(vertical, "vertical"), _num(horizontal, "horizontal")
    vm = "given" if av is not None else str(vertical)
    hm = "given" if ah is not None else str(horizontal)
    if vm not in ("given", "ss", "fit"):
        raise ValueError(f"vertical must be 'ss', 'fit' or a number, got {vertical!r}")
    if hm not in ("given", "sr_crit", "fit"):
        raise ValueError(f"horizontal must be 'sr_crit', 'fit' or a number, got {horizontal!r}")
    if vm == "fit" and hm == "fit":
        raise ValueError("cannot fit both shift factors: against a power law only "
                         "log a_v - slope * log a_h is determined; fix one of them")
    if vm == "ss":
        if exp_eta_r_ss is None or not (exp_eta_r_ss > 0) or not (sim_ss_eta_r > 0):
            raise ValueError("vertical='ss' needs the experimental SS η_R (flow curve) and simulated SS cases")
        av = sim_ss_eta_r / exp_eta_r_ss
    used_rate_crit: float | None = None
    if hm == "sr_crit":
        if not (sr_crit > 0):
            raise ValueError(f"sr_crit must be positive, got {sr_crit}")
        if rate_crit is not None:
            used_rate_crit = float(rate_crit)
        else:
            if av is None:
                raise ValueError("horizontal='sr_crit' with a fitted vertical factor needs rate_crit "
                                 "(the two are degenerate when the slopes agree)")
            ef = exp_fit if exp_fit is not None else power_law_fit(x[ok], y[ok])
            if abs(ef.slope) < 1e-6:
                raise ValueError("experimental master curve is flat: no crossing with the SS level")
            level = sim_ss_eta_r / av  # the simulated SS level in experimental units
            used_rate_crit = float((level / ef.prefactor) ** (1.0 / ef.slope))
        if not (used_rate_crit > 0 and math.isfinite(used_rate_crit)):
            raise ValueError(f"rate_crit must be positive and finite, got {used_rate_crit}")
        ah = sr_crit / used_rate_crit
    if vm == "fit":
        assert ah is not None
        av = 10.0 ** float(np.mean(la_s + s_s * (math.log10(ah) + lx) - ly))
    if hm == "fit":
        assert av is not None
        if abs(s_s) < 1e-6:
            raise ValueError("simulated OS curve is flat: a horizontal shift cannot be fitted")
        ah = 10.0 ** (float(np.mean(math.log10(av) + ly - la_s - s_s * lx)) / s_s)
    assert av is not None and ah is not None
    resid = math.log10(av) + ly - (la_s + s_s * (math.log10(ah) + lx))
    return ShiftFactors(float(av), float(ah), vm, hm, sr_crit if hm == "sr_crit" else None,
                        used_rate_crit, float(np.sqrt(np.mean(resid**2))))


@dataclass(frozen=True)
class Overlay:
    """Experiment shifted onto the simulation.

    Attributes:
        factors: :class:`ShiftFactors`.
        exp_sr, exp_eta_star_r, exp_eta_star_r_err: ``(M,)`` shifted experimental points.
        exp_fit: power law of the shifted experiment against Sr (slope = the experiment's).
        sim_fit: power law of the simulated OS η*_R against Sr.
        sim_ss_eta_r, sim_ss_eta_r_err: mean SS η_R of the simulation and its error.
        sweep: the :class:`SweepTable`.
        sim_sr_range: ``(min, max)`` Sr range of the simulated fit (None = open).
    """

    factors: ShiftFactors
    exp_sr: np.ndarray
    exp_eta_star_r: np.ndarray
    exp_eta_star_r_err: np.ndarray
    exp_fit: PowerLawFit
    sim_fit: PowerLawFit
    sim_ss_eta_r: float
    sim_ss_eta_r_err: float
    sweep: SweepTable
    sim_sr_range: tuple[float | None, float | None] = (None, None)


def overlay(exp: ExperimentTable, sweep: SweepTable, vertical: str | float = "ss",
            horizontal: str | float = "sr_crit", sr_crit: float = 1.0, rate_crit: float | None = None,
            exp_eta_r_ss: float | None = None,
            sim_sr_range: Sequence[float | None] | None = None) -> Overlay:
    """Shift the experiment onto the simulation and fit both power laws against Sr.

    Args:
        exp: experimental plateaus (only ``exp.use`` points are overlaid).
        sweep: simulated cases.
        vertical, horizontal, sr_crit, rate_crit: see :func:`shift_factors`.
        exp_eta_r_ss: experimental SS η_R; default ``exp.eta_r_ss``.
        sim_sr_range: ``(min, max)`` Sr of the simulated OS points fitted (None =
            open); default ``(None, sr_crit)``: the thinning branch below Sr_crit
            (Newtonian points above it are not part of the power law).
    """
    use = exp.use & np.isfinite(exp.eta_star_r)
    if use.sum() < 2:
        raise ValueError(f"overlay: {int(use.sum())} experimental points selected; need 2")
    x, y, e = exp.max_rate[use], exp.eta_star_r[use], exp.eta_star_r_err[use]
    smin, smax = (None, sr_crit) if sim_sr_range is None else sim_sr_range
    sim_fit = power_law_fit(sweep.os_sr, sweep.os_eta_star,
                            yerr=sweep.os_eta_star_err if np.all(np.isfinite(sweep.os_eta_star_err)) else None,
                            xmin=smin, xmax=smax)
    ss_mean, ss_err = sweep.ss_mean
    yerr = e if np.all(np.isfinite(e) & (e > 0)) else None
    exp_fit_rate = power_law_fit(x, y, yerr=yerr)
    eta_ss = exp.eta_r_ss if exp_eta_r_ss is None else exp_eta_r_ss
    f = shift_factors(x, y, sim_fit, ss_mean, exp_fit=exp_fit_rate, exp_eta_r_ss=eta_ss,
                      vertical=vertical, horizontal=horizontal, sr_crit=sr_crit, rate_crit=rate_crit)
    sr = f.horizontal * x
    ys, es = f.vertical * y, f.vertical * e
    exp_fit = power_law_fit(sr, ys, yerr=None if yerr is None else es)
    return Overlay(f, sr, ys, es, exp_fit, sim_fit, ss_mean, ss_err, sweep, (smin, smax))
