"""The relaxation law of repulsive OS, measured on the law sweeps (issue: "What the model
predicts in oscillatory shear").

    python examples/paper/law.py examples/paper/law_os_repulsive [examples/paper/law_os_repulsive_paper] \
        --out examples/paper/results

Reads the sweep directories (``rheodem collect`` is run on them, caches used), and writes to
``--out``:

- ``law_cases.csv``: one row per case: packing, gamma0, Sr_repl, how it stopped, cycles run,
  n_1/2 (censored: a lower bound), the absorbing cycle (or a lower bound), the same in
  accumulated strain gamma_tot = 4 gamma0 n, the fraction still to relax at the end, and the
  case's CPU seconds;
- ``law.json``: the laws tau = C Sr^a gamma0^b (tau = n_1/2 and n_abs; all packings, the
  random packings alone, the paper's file alone) with bootstrap-over-packings confidence
  intervals; the collapse test with the exact limit; |eta*| after n = 10 ... 2000 cycles per
  point (ensemble mean and s.e.) and its power-law slope per (gamma0, n); the n / tau window
  where the law's slope at fixed n is the paper's 1/5; the cost;
- ``fig7_relaxation_law.png`` and ``fig2l_viscosity_law.png``
  (:mod:`rheodem.figures.relaxation`),

and prints the tables of the results README. Nothing is fitted toward the paper.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rheodem.figures.relaxation import FIG2_CYCLES, figure_relaxation_law, figure_viscosity_law
from rheodem.sweep.collect import collect_tables
from rheodem.sweep.series import FigureError, fit_power_law, load_tables
from rheodem.sweep.tables import CycleTable
from rheodem.sweep.relaxation_study import (exact_collapse, fit_laws, law_slope, master_curve_binned,
                                            relaxation_cases, viscosity_at_n)


def _f(v: Any, fmt: str = "{:.3g}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return fmt.format(v)


def _json(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _json(x) for k, x in v.items() if not str(k).startswith("_")}
    if isinstance(v, (list, tuple)):
        return [_json(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def case_cpu_seconds(sweep_dirs: list[Path]) -> dict[str, dict[str, float]]:
    """CPU seconds of each case (this attempt and the earlier ones of outcome.json), per sweep."""
    out: dict[str, dict[str, float]] = {}
    for d in sweep_dirs:
        per = out.setdefault(d.name, {})
        for oc in (d / "cases").glob("*/outcome.json"):
            try:
                o = json.loads(oc.read_text())
            except (OSError, ValueError):
                continue
            prev = o.get("previous")
            per[oc.parent.name] = float(o.get("cpu_seconds") or 0.0) + (
                float(prev.get("cpu_seconds") or 0.0) if isinstance(prev, dict) else 0.0)
    return out


def _kept_cycles(n_max: int) -> np.ndarray:
    """Every cycle to 200, then about 100 per decade, and the last: 1-based cycle numbers."""
    head = np.arange(1, min(n_max, 200) + 1)
    if n_max <= 200:
        return head
    tail = np.unique(np.round(np.geomspace(200, n_max, int(100 * np.log10(n_max / 200)) + 2)).astype(int))
    return np.unique(np.concatenate([head, tail[tail > 200], [n_max]]))


def _write_cycles(path: Path, cases, status: dict[str, Any]) -> None:
    """The per-cycle series of every case (thinned past cycle 200: :func:`_kept_cycles`)."""
    cols = ("active_fraction", "interacting_fraction", "interacting_pairs", "pairs_h_out_start", "msd", "absorbing")
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "status", "packing", "gamma0", "sr_repl", "n", "gamma_tot", "eta_prime", "eta_star", *cols])
        for c in sorted(cases, key=lambda c: (c.packing, c.gamma0, c.sr)):
            for n in _kept_cycles(c.eta_prime.size):
                k = n - 1
                act = [c.activity.get(col) for col in cols]
                w.writerow([c.case, status.get(c.case), c.packing, c.gamma0, c.sr, n, f"{4 * c.gamma0 * n:.6g}",
                            f"{c.eta_prime[k]:.8g}", f"{c.eta_star[k]:.8g}",
                            *("" if a is None or k >= a.size or not np.isfinite(a[k]) else f"{a[k]:.6g}" for a in act)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweeps", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("examples/paper/results"))
    ap.add_argument("--bootstrap", type=int, default=2000)
    ap.add_argument("--no-collect", action="store_true", help="use the tables as they are")
    ap.add_argument("--quick", type=Path, default=None, metavar="QUICK_OS_REPULSIVE.csv",
                    help="also redo the quick study's collapse test with the exact limit, on its committed tables "
                         "(results CSV with its _cycles.csv next to it)")
    args = ap.parse_args()
    if not args.no_collect:
        for d in args.sweeps:
            subprocess.run([sys.executable, "-m", "rheodem.cli", "collect", str(d), "--quiet"], check=True)
    # every case, incomplete (still running) ones too: they count with their whole cycles,
    # censored where they end
    tables = [collect_tables(d) for d in args.sweeps]
    all_rows = [r for rows_, _ in tables for r in rows_]
    cycles = CycleTable.concat([t for _, t in tables])
    cases = relaxation_cases(all_rows, cycles)
    status = {r["case"]: r.get("status") for r in all_rows}
    args.out.mkdir(parents=True, exist_ok=True)
    cpu = case_cpu_seconds(args.sweeps)
    per_case_cpu = {k: v for per in cpu.values() for k, v in per.items()}
    laws = {(series or "all"): fit_laws(cases, n_bootstrap=args.bootstrap, series=series)
            for series in (None, "seeds", "file")}
    law = laws["all"].get("_n_half_law")

    def reached(c) -> float:
        """How far n / tau got: the cycles run over the n_half law's tau."""
        return c.relaxation.cycles / float(law.predict(c.sr, c.gamma0)) if law is not None else float("nan")

    with (args.out / "law_cases.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "status", "packing", "gamma0", "sr_repl", "stop_reason", "cycles", "eta_prime_1",
                    "n_half", "n_half_censored", "n_absorbing", "n_absorbing_is_bound", "gamma_half", "gamma_absorbing",
                    "remaining_fraction", "n_over_tau_reached", "cpu_seconds"])
        for c in sorted(cases, key=lambda c: (c.packing, c.gamma0, c.sr)):
            r = c.relaxation
            w.writerow([c.case, status.get(c.case), c.packing, c.gamma0, c.sr, c.stop_reason, r.cycles,
                        f"{c.eta_prime[0]:.6g}", f"{r.n_half_bound:.4g}", int(r.censored), f"{r.n_absorbing_bound:.0f}",
                        int(not math.isfinite(r.n_absorbing)), f"{4 * c.gamma0 * r.n_half_bound:.4g}",
                        f"{4 * c.gamma0 * r.n_absorbing_bound:.4g}", f"{r.remaining:.3g}", f"{reached(c):.3g}",
                        f"{per_case_cpu.get(c.case, float('nan')):.0f}"])
    capped = [c for c in cases if c.stop_reason != "absorbing" and status.get(c.case) == "finished"]
    out_capped = [{"packing": c.packing, "gamma0": c.gamma0, "sr": c.sr, "cycles": c.relaxation.cycles,
                   "remaining": c.relaxation.remaining, "n_over_tau_reached": reached(c),
                   "n_half_censored": c.relaxation.censored} for c in capped]
    _write_cycles(args.out / "law_cycles.csv", cases, status)
    out: dict[str, Any] = {"capped": out_capped, "cases": len(cases), "finished": sum(status.get(c.case) == "finished" for c in cases),
                           "cpu_hours": {k: sum(per.values()) / 3600 for k, per in cpu.items()}}
    out["laws"] = laws
    # the collapse test with the exact limit
    try:
        col, used = exact_collapse(cases, n_bootstrap=200)
        out["collapse"] = {"alpha": col.alpha, "alpha_ci": list(col.alpha_ci) if hasattr(col, "alpha_ci") else None,
                           "beta": col.beta, "quality": col.quality, "noise_floor": col.noise_floor,
                           "collapsed": bool(col.collapsed), "series": len(used),
                           "quality_reference": {k: v for k, v in col.quality_reference.items()}}
    except (ValueError, AttributeError) as exc:
        out["collapse"] = {"error": str(exc)}
    if args.quick is not None:  # the quick study's series (one per configuration), limit now exact
        qrows, qcyc = load_tables([str(args.quick)])
        qcases = relaxation_cases(qrows, qcyc)
        out["quick_collapse"] = {}
        for label in sorted({c.packing for c in qcases}):
            sel = [c for c in qcases if c.packing == label]
            try:
                qc, used = exact_collapse(sel, n_bootstrap=200)
                out["quick_collapse"][label] = {"alpha": qc.alpha, "alpha_ci": list(qc.alpha_ci), "beta": qc.beta,
                                                "beta_ci": list(qc.beta_ci), "quality": qc.quality,
                                                "noise_floor": qc.noise_floor, "collapsed": bool(qc.collapsed),
                                                "series": len(used), "excluded": len(qc.excluded),
                                                "quality_reference": dict(qc.quality_reference)}
            except (ValueError, AttributeError) as exc:
                out["quick_collapse"][label] = {"error": str(exc)}
    # the law's slope at fixed n along the master curve, and where it is the paper's 1/5
    if law is not None:
        curve = master_curve_binned(cases, lambda c: float(law.predict(c.sr, c.gamma0)))
        e1 = float(np.median([c.relaxation.excess_first for c in cases]))
        s = law_slope(curve, law.a, e1, float(np.median([c.eta_inf for c in cases])))
        band = np.isfinite(s) & (s >= 0.15) & (s <= 0.25)
        out["master_curve"] = {"x": curve["x"].tolist(), "f": curve["f"].tolist(), "f16": curve["f16"].tolist(),
                               "f84": curve["f84"].tolist(), "law_slope": s.tolist(),
                               "slope_max": float(np.nanmax(s)), "x_at_slope_max": float(curve["x"][np.nanargmax(s)]),
                               "x_window_slope_0.15_0.25": ([float(curve["x"][band].min()), float(curve["x"][band].max())]
                                                            if band.any() else None)}
    # Fig. 2 from the law: |eta*| after n cycles and its slope per (gamma0, n)
    # (per series: the random packings start from another state than the paper's file)
    for series, key in (("seeds", "fig2"), ("file", "fig2_file")):
        sel = [c for c in cases if c.packing.startswith("seed" if series == "seeds" else "file")]
        fig2 = viscosity_at_n(sel, FIG2_CYCLES)
        out[key] = fig2
        slopes = []
        for g in sorted({r["gamma0"] for r in fig2}):
            for n in FIG2_CYCLES:
                pts = [r for r in fig2 if r["gamma0"] == g and r["n"] == n and r["packings"] == r["of"] and r["of"] > 0]
                try:
                    p = fit_power_law([r["sr"] for r in pts], [r["eta_star"] for r in pts])
                    slopes.append({"gamma0": g, "n": n, "slope": p.slope, "err": p.slope_err, "points": p.n,
                                   "sr_max": max(r["sr"] for r in pts)})
                except FigureError:
                    pass
        out[key + "_slopes"] = slopes
    first = {}
    for c in cases:
        first.setdefault(("file" if c.packing.startswith("file") else "seeds", c.gamma0), []).append(float(c.eta_prime[0]))
    out["eta_prime_first_cycle"] = [{"series": s_, "gamma0": g, "mean": float(np.mean(v)), "min": float(np.min(v)),
                                     "max": float(np.max(v)), "runs": len(v)} for (s_, g), v in sorted(first.items())]
    (args.out / "law.json").write_text(json.dumps(_json(out), indent=1) + "\n")
    try:
        figure_relaxation_law(all_rows, args.out / "fig7_relaxation_law.png", cycles, cases=cases, laws=laws["all"],
                              n_bootstrap=min(args.bootstrap, 500))
        figure_viscosity_law(all_rows, args.out / "fig2l_viscosity_law.png", cycles, series="seeds", cases=cases)
    except FigureError as exc:
        print(f"figures: {exc}", file=sys.stderr)
    _print(out, cases)
    return 0


def _print(out: dict[str, Any], cases) -> None:
    print(f"cases: {out['cases']} ({out['finished']} finished); CPU hours: "
          + ", ".join(f"{k} {v:.2f}" for k, v in out["cpu_hours"].items()))
    if out["capped"]:
        print("\n| capped case | gamma0 | Sr_repl | cycles | f at the end | n / tau reached |")
        print("| --- | --- | --- | --- | --- | --- |")
        for c in out["capped"]:
            print(f"| {c['packing']} | {c['gamma0']:g} | {c['sr']:.3g} | {c['cycles']} | {c['remaining']:.3g} | "
                  f"{c['n_over_tau_reached']:.3g} |")
    print("\n| series | tau | C [cycles] | a (Sr) 95 % CI | b (gamma0) 95 % CI | scatter (log10) | runs used | censored |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for key, d in out["laws"].items():
        for name in ("n_half", "n_absorbing"):
            v = d.get(name)
            if not v or "error" in v:
                continue
            print(f"| {key} | {name} | {_f(v['prefactor'])} | {v['a']:.3f} [{v['a_ci'][0]:.3f}, {v['a_ci'][1]:.3f}] | "
                  f"{_f(v['b'], '{:.3f}')} [{_f(v['b_ci'][0], '{:.3f}')}, {_f(v['b_ci'][1], '{:.3f}')}] | "
                  f"{v['scatter_log10']:.3f} | {v['n_used']} | {v['censored']} |")
    pts = (out["laws"]["all"].get("n_half") or {}).get("points") or []
    if pts:
        print("\n| gamma0 | Sr_repl | runs | n_1/2 (geometric mean) | sd of log10 | censored |")
        print("| --- | --- | --- | --- | --- | --- |")
        for p in pts:
            m = p["log10_tau_mean"]
            print(f"| {p['gamma0']:g} | {p['sr']:.3g} | {p['runs']} | {_f(10 ** m if m is not None else None)} | "
                  f"{_f(p['log10_tau_sd'])} | {p['runs'] - p['uncensored']} (> {_f(p['tau_lower_bound'])}) |")
    mc = out.get("master_curve")
    if mc:
        print(f"\nlaw slope at fixed n: max {mc['slope_max']:.3f} at n/tau = {mc['x_at_slope_max']:.3g}; "
              f"0.15-0.25 for n/tau in {mc['x_window_slope_0.15_0.25']}")
    print("\ncollapse (exact eta_inf):", {k: v for k, v in out["collapse"].items() if k != "quality_reference"})
    for label, q in (out.get("quick_collapse") or {}).items():
        print(f"quick study, {label}, collapse (exact eta_inf):", q)
    print("\n| series | gamma0 | eta'(1): mean (min–max) | runs |")
    print("| --- | --- | --- | --- |")
    for e in out["eta_prime_first_cycle"]:
        print(f"| {e['series']} | {e['gamma0']:g} | {e['mean']:.3f} ({e['min']:.3f}–{e['max']:.3f}) | {e['runs']} |")
    for key in ("fig2_slopes", "fig2_file_slopes"):
        print(f"\n{key}: | gamma0 | n | slope of |eta*| vs Sr | points | Sr max |")
        print("| --- | --- | --- | --- | --- |")
        for s in out[key]:
            print(f"| {s['gamma0']:g} | {s['n']} | {s['slope']:+.3f} ± {_f(s['err'], '{:.3f}')} | {s['points']} | "
                  f"{s['sr_max']:.3g} |")


if __name__ == "__main__":
    raise SystemExit(main())
