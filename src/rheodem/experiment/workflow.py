"""End-to-end analyses behind ``rheodem experiment fit`` and ``rheodem experiment overlay``.

:func:`run_fit` reads time sweeps (and optionally a flow curve), finds the plateaus,
the regimes and the master-curve power law, compares with Cox–Merz, writes
``fit.json``, ``plateaus.csv`` and the figures into an output directory, and
returns the JSON summary as a dict. :func:`run_overlay` shifts such a result onto a
simulation sweep table and writes ``overlay.json``, ``overlay_points.csv`` and
``overlay.png``.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from rheodem.analysis.statistics import PowerLawFit
from rheodem.experiment.mastercurve import (
    classify_regimes,
    cox_merz,
    fit_master_curve,
    summarise_flow_curve,
)
from rheodem.experiment.overlay import overlay, read_experiment_table, read_sweep_table
from rheodem.experiment.readers import InstrumentFormat, read_flow_curve, read_time_sweep
from rheodem.experiment.timesweep import analyse_time_sweep, relative
from rheodem.experiment.units import si_factor

__all__ = ["parse_viscosity", "run_fit", "run_overlay", "json_clean"]


def parse_viscosity(text: str | float) -> float:
    """``"2.5"`` -> 2.5 Pa·s; ``"2500 mPa·s"`` -> 2.5; a number is taken in Pa·s."""
    if isinstance(text, (int, float)):
        v = float(text)
    else:
        m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(.*?)\s*", str(text))
        if not m:
            raise ValueError(f"cannot read a viscosity from {text!r}")
        try:
            v = float(m.group(1))
        except ValueError:
            raise ValueError(f"cannot read a viscosity from {text!r}") from None
        if m.group(2):
            v *= si_factor(m.group(2), "viscosity")
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"solvent viscosity must be positive, got {text!r}")
    return v


def json_clean(obj: Any) -> Any:
    """Recursively replace non-finite floats by None and numpy scalars/arrays by Python types."""
    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_clean(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _fit_dict(f: PowerLawFit) -> dict[str, Any]:
    return {"slope": f.slope, "slope_err": f.slope_err, "slope_ci95": list(f.slope_ci95),
            "prefactor": f.prefactor, "prefactor_err": f.prefactor_err, "n": f.n, "r2": f.r2}


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(json_clean(data), indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    cols = list(rows[0]) if rows else []
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()})


def run_fit(
    files: Sequence[str | Path],
    solvent_viscosity: float,
    out: str | Path = "experiment_out",
    flow_curve: str | Path | None = None,
    fmt: str | Path | InstrumentFormat | Mapping[str, str] | None = None,
    rate_min: float | None = None,
    rate_max: float | None = None,
    gamma0_c: float | None = None,
    window: int | None = None,
    require_steady: bool = False,
    cox_merz_rate: str = "max",
    figures: bool = True,
) -> dict[str, Any]:
    """Analyse a set of time sweeps (and a flow curve); write results into ``out``.

    Args:
        files: one time-sweep file per test.
        solvent_viscosity: μ_s [Pa·s].
        out: output directory (created).
        flow_curve: steady flow curve file (γ̇, η, N1), optional.
        fmt: column map / instrument format for all files.
        rate_min, rate_max: master-curve fit range in ω γ0 [1/s].
        gamma0_c: critical strain amplitude [-] (fraction); None estimates it.
        window: plateau window in points (default: after the detected transient).
        require_steady: leave drifting plateaus out of the fit.
        cox_merz_rate: ``"max"`` (γ̇ = ω γ0) or ``"omega"`` (γ̇ = ω).
        figures: write the PNG figures.

    Returns:
        The summary written to ``out/fit.json``: ``slope``, ``slope_err``,
        ``slope_ci95``, ``prefactor``, ``gamma0_c``, ``tests`` (per test: source,
        gamma0, omega, max_rate, plateau eta_star_r and error, eta_prime_r,
        eta_double_prime_r, steady, regime, in_fit), ``regime_groups``,
        ``flow_curve``, ``cox_merz``, ``files``.
    """
    if not files:
        raise ValueError("no time-sweep files given")
    mu = float(solvent_viscosity)
    outdir = Path(out)
    sweeps = [read_time_sweep(f, fmt) for f in files]
    rel = [relative(s, mu) for s in sweeps]
    plats = [analyse_time_sweep(r, window=window) for r in rel]
    regimes = classify_regimes(plats, gamma0_c=gamma0_c)
    mc = fit_master_curve(plats, rate_min=rate_min, rate_max=rate_max, regimes=regimes,
                          require_steady=require_steady)
    tests = []
    for p, lab, used in zip(plats, regimes.labels, mc.in_fit):
        d = p.as_dict()
        d["regime"] = lab
        d["in_fit"] = bool(used)
        tests.append(d)
    summary: dict[str, Any] = {
        "solvent_viscosity": mu,
        **_fit_dict(mc.fit),
        "rate_min": rate_min,
        "rate_max": rate_max,
        "n_tests": len(plats),
        "n_fit": int(mc.in_fit.sum()),
        "n_unsteady": int(sum(not p.steady for p in plats)),
        "gamma0_c": regimes.gamma0_c,
        "gamma0_c_estimated": regimes.estimated,
        "regime_groups": [
            {"gamma0": g.gamma0, "n_tests": len(g.indices), "omega_slope": g.omega_slope,
             "omega_slope_err": g.omega_slope_err, "regime": g.regime}
            for g in regimes.groups
        ],
        "tests": tests,
        "flow_curve": None,
        "cox_merz": None,
    }
    fsum = None
    cm = None
    if flow_curve is not None:
        fsum = summarise_flow_curve(read_flow_curve(flow_curve, fmt), mu)
        summary["flow_curve"] = {
            "source": str(flow_curve), "eta_r_mean": fsum.eta_r_mean, "eta_r_err": fsum.eta_r_err,
            "slope": fsum.slope, "slope_err": fsum.slope_err, "flat": fsum.flat,
            "n1_coeff": fsum.n1_coeff, "n1_coeff_err": fsum.n1_coeff_err,
            "rate_range": [float(fsum.shear_rate.min()), float(fsum.shear_rate.max())],
        }
        cm = cox_merz(fsum, plats, rate=cox_merz_rate)  # type: ignore[arg-type]
        summary["cox_merz"] = {
            "rate": cm.rate_kind, "mean_ratio": cm.mean_ratio, "mean_ratio_err": cm.mean_ratio_err,
            "ratio_min": float(np.nanmin(cm.ratio)) if np.isfinite(cm.ratio).any() else None,
            "ratio_max": float(np.nanmax(cm.ratio)) if np.isfinite(cm.ratio).any() else None,
            "holds_within_10pct": cm.holds(0.1),
            "ratios": [{"source": p.source, "rate": float(r), "eta_star_r": float(y), "eta_r": float(e),
                        "ratio": float(q)} for p, r, y, e, q in zip(plats, cm.rate, cm.eta_star_r, cm.eta_r, cm.ratio)],
        }
    outdir.mkdir(parents=True, exist_ok=True)
    files_out = {"summary": str(outdir / "fit.json"), "plateaus": str(outdir / "plateaus.csv")}
    if figures:
        from rheodem.figures import experiment as plots

        files_out["time_sweeps"] = str(plots.plot_time_sweeps(rel, plats, outdir / "time_sweeps.png"))
        files_out["master_curve"] = str(plots.plot_master_curve(
            mc, outdir / "master_curve.png", omegas=np.array([p.omega for p in plats]),
            eta_r_ss=None if fsum is None else fsum.eta_r_mean))
        if fsum is not None and cm is not None:
            files_out["cox_merz"] = str(plots.plot_cox_merz(fsum, cm, outdir / "cox_merz.png"))
    summary["files"] = files_out
    _write_csv(outdir / "plateaus.csv", tests)
    _write_json(outdir / "fit.json", summary)
    return json_clean(summary)


def run_overlay(
    exp_table: str | Path,
    sweep_table: str | Path,
    out: str | Path = "experiment_out",
    vertical: str | float | None = None,
    horizontal: str | float = "sr_crit",
    sr_crit: float = 1.0,
    rate_crit: float | None = None,
    exp_eta_r: float | None = None,
    sr_column: str | None = None,
    sim_sr_min: float | None = None,
    sim_sr_max: float | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Shift an experimental plateau table onto a simulation sweep table; write results.

    Args:
        exp_table: ``plateaus.csv`` or ``fit.json`` of :func:`run_fit`.
        sweep_table: simulation cases (``flow``, ``eta_r``, ``eta_star``, ``sr_attr``/``sr_repl``).
        out: output directory.
        vertical: ``"ss"``, ``"fit"`` or a factor; default ``"ss"`` when the
            experimental SS η_R is known (``exp_eta_r`` or the JSON's flow curve),
            else ``"fit"``.
        horizontal: ``"sr_crit"``, ``"fit"`` or a factor [s].
        sr_crit: Sr_crit of the simulation. rate_crit: experimental γ̇_crit [1/s].
        exp_eta_r: experimental SS relative viscosity (overrides the table's).
        sr_column: ``"sr_attr"`` or ``"sr_repl"`` (default: sr_attr if filled).
        sim_sr_min, sim_sr_max: Sr range of the simulated OS power-law fit
            (default: up to ``sr_crit``).
        figures: write ``overlay.png``.

    Returns:
        The summary written to ``out/overlay.json``.
    """
    exp = read_experiment_table(exp_table)
    sweep = read_sweep_table(sweep_table, sr_column=sr_column)
    eta_ss = exp_eta_r if exp_eta_r is not None else exp.eta_r_ss
    if vertical is None:
        if eta_ss is None and horizontal == "sr_crit" and rate_crit is None:
            raise ValueError(
                f"{exp_table}: the experimental steady η_R is unknown (no flow curve in the table); "
                "pass --exp-eta-r, or --rate-crit, or numeric --vertical/--horizontal shifts"
            )
        vertical = "ss" if eta_ss is not None else "fit"
    ov = overlay(exp, sweep, vertical=vertical, horizontal=horizontal, sr_crit=sr_crit,
                 rate_crit=rate_crit, exp_eta_r_ss=eta_ss,
                 sim_sr_range=(sim_sr_min, sr_crit if sim_sr_max is None else sim_sr_max))
    f = ov.factors
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {
        "exp_table": str(exp_table),
        "sweep_table": str(sweep_table),
        "sr_column": sweep.sr_column,
        "vertical_shift": f.vertical,
        "vertical_method": f.vertical_method,
        "horizontal_shift": f.horizontal,
        "horizontal_method": f.horizontal_method,
        "sr_crit": f.sr_crit,
        "rate_crit": f.rate_crit,
        "rms_log_residual": f.rms_log_residual,
        "exp_eta_r_ss": eta_ss,
        "sim_ss_eta_r": ov.sim_ss_eta_r,
        "sim_ss_eta_r_err": ov.sim_ss_eta_r_err,
        "experiment_fit": _fit_dict(ov.exp_fit),
        "simulation_fit": _fit_dict(ov.sim_fit),
        "slope_difference": ov.exp_fit.slope - ov.sim_fit.slope,
        "slope_difference_err": math.hypot(ov.exp_fit.slope_err, ov.sim_fit.slope_err),
        "n_experiment": int(ov.exp_sr.size),
        "n_simulation_os": int(sweep.os_sr.size),
        "n_simulation_ss": int(sweep.ss_sr.size),
        "sweep_rows_skipped": sweep.skipped,
    }
    rows = [{"sr": float(s), "eta_star_r_shifted": float(y), "eta_star_r_shifted_err": float(e),
             "max_rate": float(x)} for s, y, e, x in zip(ov.exp_sr, ov.exp_eta_star_r, ov.exp_eta_star_r_err,
                                                          exp.max_rate[exp.use & np.isfinite(exp.eta_star_r)])]
    files_out = {"summary": str(outdir / "overlay.json"), "points": str(outdir / "overlay_points.csv")}
    if figures:
        from rheodem.figures import experiment as plots

        files_out["overlay"] = str(plots.plot_overlay(ov, outdir / "overlay.png"))
    summary["files"] = files_out
    _write_csv(outdir / "overlay_points.csv", rows)
    _write_json(outdir / "overlay.json", summary)
    return json_clean(summary)
