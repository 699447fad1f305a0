"""The reversibility threshold of the model at phi = 0.40, the phase map and the adhesive long
run (issue: "Above the reversibility threshold").

    python examples/threshold/threshold.py examples/threshold/threshold_repulsive \
        examples/threshold/threshold_none examples/threshold/threshold_repulsive_long \
        examples/threshold/threshold_none_long --adhesive examples/threshold/adhesive_long \
        --out examples/threshold/results

Reads the sweep directories (``rheodem collect`` is run on them, caches used; running cases
count with their whole cycles, as still relaxing unless they are steady; a run of a later
directory supersedes one of the same kind, amplitude and packing from an earlier one once it
has run at least as many cycles: the long-window runs of the bracket), the relaxation
law's table (``examples/paper/results/law_cases.csv``) and the quick study's adhesive OS
table for the phase map, and writes to ``--out``:

- ``threshold_cases.csv``: one row per run: kind, Sr_repl, gamma0, packing, how it stopped,
  cycles, state (absorbing / quiet / relaxing / active), tau of D_yy (censored: a lower bound),
  the last window's active fraction and D_yy, last-window eta' and contact share, the cost (steps
  per cycle, CPU seconds per cycle) and the largest overlap;
- ``threshold_cycles.csv``: the per-cycle series of every run (eta', |eta*|, contact share
  and the activity columns);
- ``adhesive_long_cycles.csv``: the same for the adhesive long runs, every cycle;
- ``threshold.json``: gamma_c per kind (bracket, share-of-packings crossing, onset fit with
  its interval, relaxation exponents), the per-amplitude ensembles, the cost per cycle
  against gamma0, the adhesive long runs' saturation verdicts, the phase-map points;
- ``fig8_threshold.png``, ``fig9_phase_map.png``, ``fig10_adhesive_long.png``, and with
  ``--steady`` the steady-state Fig. 2 (``fig11_steady_viscosity.png``, its points and fits in
  ``threshold.json``),

and prints the tables of the README. Nothing is fitted toward the paper.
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

from rheodem.analysis.saturation import Saturation
from rheodem.figures.threshold import figure_phase_map, figure_steady_viscosity, figure_threshold
from rheodem.sweep.collect import collect_tables
from rheodem.sweep.series import load_tables
from rheodem.sweep.tables import CycleTable
from rheodem.sweep.threshold_study import (amplitude_table, estimate_threshold, phase_points, steady_fits,
                                           steady_viscosity, threshold_cases)

HERE = Path(__file__).resolve().parent
PAPER_RESULTS = HERE.parent / "paper" / "results"
ACT_COLS = ("active_fraction", "msd", "msd_y", "interacting_fraction", "max_contacts", "max_forced_pairs", "absorbing")


def _json(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _json(x) for k, x in v.items() if not str(k).startswith("_")}
    if isinstance(v, (list, tuple)):
        return [_json(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _f(v: Any, fmt: str = "{:.3g}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return fmt.format(v)


def case_costs(sweep_dirs: list[Path]) -> dict[str, dict[str, Any]]:
    """Per case: steps, cycles, CPU seconds (all attempts), the largest overlap [a]."""
    out: dict[str, dict[str, Any]] = {}
    for d in sweep_dirs:
        for cdir in sorted((d / "cases").glob("*")):
            rec: dict[str, Any] = {}
            try:
                j = json.loads((cdir / "run.json").read_text())
                rec["steps"] = j.get("integrator", {}).get("steps")
                rec["cycles"] = (j.get("progress") or {}).get("cycles")
                rec["rejected_steps"] = j.get("integrator", {}).get("rejected_steps")
            except (OSError, ValueError):
                pass
            try:
                o = json.loads((cdir / "outcome.json").read_text())
                prev = o.get("previous")
                rec["cpu_seconds"] = float(o.get("cpu_seconds") or 0.0) + (
                    float(prev.get("cpu_seconds") or 0.0) if isinstance(prev, dict) else 0.0)
            except (OSError, ValueError):
                rec["cpu_seconds"] = None
            try:
                with (cdir / "stress.csv").open() as fh:
                    head = fh.readline().strip().split(",")
                    k = head.index("max_overlap")
                    rec["max_overlap"] = max((float(line.split(",")[k]) for line in fh if line.count(",") == len(head) - 1),
                                             default=None)
            except (OSError, ValueError):
                rec["max_overlap"] = None
            out[cdir.name] = rec
    return out


def _read_csv(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _write_cycles(path: Path, cases) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "kind", "sr", "gamma0", "packing", "n", "gamma_tot", "eta_prime", "eta_star", "contact_share",
                    *ACT_COLS])
        for c in sorted(cases, key=lambda c: (c.kind, c.gamma0, c.packing)):
            for k in range(c.eta_prime.size):
                act = [c.activity.get(col) for col in ACT_COLS]
                w.writerow([c.case, c.kind, _f(c.sr, "{:g}") if c.sr is not None else "", c.gamma0, c.packing, k + 1,
                            f"{4 * c.gamma0 * (k + 1):.6g}", f"{c.eta_prime[k]:.8g}", f"{c.eta_star[k]:.8g}",
                            _f(float(c.contact_share[k]), "{:.5g}"),
                            *("" if a is None or k >= a.size or not np.isfinite(a[k]) else f"{a[k]:.6g}" for a in act)])


def adhesive_long(rows: list[dict[str, Any]], cyc: CycleTable, out_dir: Path,
                  quick_cycles: Path | None) -> list[dict[str, Any]]:
    """The saturation verdict of each adhesive long run (its sweep's rows and cycle table),
    its per-cycle table and figure."""
    by_row = {r["case"]: r for r in rows}
    res = []
    series = []
    for case, idx in cyc.by_case().items():
        meta = cyc.case_constants(idx)
        n = np.asarray(cyc["n"][idx], float)
        order = np.argsort(n)
        n = n[order]
        es = np.asarray(cyc["eta_star"][idx], float)[order]
        e1 = np.asarray(cyc["eta_prime"][idx], float)[order]
        sat = Saturation().compute(n, es)
        row = by_row.get(case, {})
        res.append({"case": case, "gamma0": meta.get("strain_amplitude"), "sr_attr": row.get("sr_attr"),
                    "hamaker": meta.get("attraction.hamaker"), "status": row.get("status"), **sat.to_dict()})
        series.append((meta.get("strain_amplitude"), n, es, e1, case))
    with (out_dir / "adhesive_long_cycles.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "gamma0", "n", "eta_prime", "eta_star"])
        for g, n, es, e1, case in sorted(series, key=lambda s: s[0]):
            for k in range(n.size):
                w.writerow([case, g, int(n[k]), f"{e1[k]:.8g}", f"{es[k]:.8g}"])
    _figure_adhesive_long(series, res, out_dir / "fig10_adhesive_long.png", quick_cycles)
    return res


def _figure_adhesive_long(series, res, out: Path, quick_cycles: Path | None) -> None:
    from rheodem.figures.base import _new_figure, _save

    fig, axes = _new_figure(1, 1, width=5.6, height=4.0)
    ax = axes[0, 0]
    quick = None
    if quick_cycles is not None and quick_cycles.exists():
        quick = _read_csv(quick_cycles)
    for (g, n, es, _e1, case), colour in zip(sorted(series, key=lambda s: s[0]), ("C0", "C1", "C2", "C3")):
        r = next(x for x in res if x["case"] == case)
        ax.plot(n, es, color=colour, lw=0.8, label=f"γ0 = {g:g}, Sr_attr = {_f(r['sr_attr'])}: {r['verdict']}")
        fit = r["fit"]
        if fit.get("y_inf") is not None and math.isfinite(fit["y_inf"]):
            ax.axhline(fit["y_inf"], color=colour, lw=0.6, ls=":")
        if quick:
            ham = r.get("hamaker")
            q = [x for x in quick if x.get("attraction.hamaker") and ham is not None
                 and abs(float(x["attraction.hamaker"]) - float(ham)) < 1e-9 * max(abs(float(ham)), 1e-30)]
            if q:
                ax.plot([float(x["n"]) for x in q], [float(x["eta_star"]) for x in q], ".", color=colour, ms=2,
                        label=f"quick study (200-cycle cap), γ0 = {g:g}")
    ax.set_xscale("log")
    ax.set_xlabel("cycle n")
    ax.set_ylabel("|η*|_R")
    ax.set_title("adhesive OS at the middle Sr_attr, 1000 cycles (dotted: fitted limit)", fontsize=8)
    ax.legend(fontsize=6)
    _save(fig, out)


def _latest_runs(cases, order: dict[str, int]):
    """One run per (kind, gamma0, packing): the one from the latest sweep directory on the
    command line that has it (a long-window run, threshold_*_long, supersedes the screen's
    21-cycle run) once it has run at least as many cycles; returns (the kept runs, the
    superseded runs' case hashes)."""
    best: dict[tuple, Any] = {}
    for c in cases:
        key = (c.kind, c.gamma0, c.packing)
        b = best.get(key)
        if b is None:
            best[key] = c
            continue
        later, earlier = (c, b) if order.get(c.case, 0) > order.get(b.case, 0) else (b, c)
        best[key] = later if later.relaxation.cycles >= earlier.relaxation.cycles else earlier
    kept = [c for c in cases if best[(c.kind, c.gamma0, c.packing)] is c]
    return kept, sorted(c.case for c in cases if best[(c.kind, c.gamma0, c.packing)] is not c)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweeps", nargs="+", type=Path, help="threshold sweep directories")
    ap.add_argument("--adhesive", type=Path, default=None, help="the adhesive long-run sweep directory")
    ap.add_argument("--steady", type=Path, nargs="*", default=[],
                    help="the Fig. 2-in-the-steady-state sweep directories (steady_os_*, steady_ss_*)")
    ap.add_argument("--law", type=Path, default=PAPER_RESULTS / "law_cases.csv")
    ap.add_argument("--quick-adhesive", type=Path, default=PAPER_RESULTS / "quick_os_adhesive.csv")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--bootstrap", type=int, default=1000)
    ap.add_argument("--no-collect", action="store_true", help="use the tables as they are")
    args = ap.parse_args()
    dirs = [d for d in args.sweeps if (d / "cases").exists()]
    if not args.no_collect:
        for d in dirs + ([args.adhesive] if args.adhesive else []) + [d for d in args.steady if (d / "cases").exists()]:
            subprocess.run([sys.executable, "-m", "rheodem.cli", "collect", str(d), "--quiet"], check=True)
    tables = [collect_tables(d) for d in dirs]
    rows = [r for rows_, _ in tables for r in rows_]
    cycles = CycleTable.concat([t for _, t in tables])
    cases, superseded = _latest_runs(threshold_cases(rows, cycles), {r["case"]: k for k, (rs, _) in enumerate(tables)
                                                                      for r in rs})
    status = {r["case"]: r.get("status") for r in rows}
    costs = case_costs(dirs)
    args.out.mkdir(parents=True, exist_ok=True)
    est = {k: estimate_threshold(cases, k, n_bootstrap=args.bootstrap) for k in ("repulsive", "none")}
    est_d = {k: (e.to_dict() if e is not None else None) for k, e in est.items()}

    with (args.out / "threshold_cases.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "status", "kind", "sr_repl", "gamma0", "packing", "stop_reason", "cycles", "state", "tau",
                    "tau_err", "tau_censored", "f_first", "f_last", "d_yy", "eta_prime_last", "eta_prime_last_err",
                    "eta_star_last", "contact_share_last", "steps_per_cycle", "cpu_s_per_cycle", "cpu_seconds",
                    "rejected_steps", "max_overlap"])
        for c in sorted(cases, key=lambda c: (c.kind, c.gamma0, c.packing)):
            r = c.relaxation
            co = costs.get(c.case, {})
            cyc_run = co.get("cycles") or r.cycles
            spc = co["steps"] / cyc_run if co.get("steps") and cyc_run else None
            cpc = co["cpu_seconds"] / cyc_run if co.get("cpu_seconds") and cyc_run else None
            m1, e1 = c.last(c.eta_prime)
            w.writerow([c.case, status.get(c.case), c.kind, _f(c.sr, "{:g}") if c.sr else "", c.gamma0, c.packing,
                        c.stop_reason, r.cycles, r.state, _f(r.tau, "{:.4g}"), _f(r.tau_err, "{:.2g}"), int(r.tau_censored),
                        _f(r.f_first, "{:.4g}"), _f(r.f_last, "{:.4g}"), _f(r.d_yy, "{:.4g}"), _f(m1, "{:.5g}"),
                        _f(e1, "{:.2g}"), _f(c.last(c.eta_star)[0], "{:.5g}"), _f(c.last(c.contact_share)[0], "{:.3g}"),
                        _f(spc, "{:.0f}"), _f(cpc, "{:.3g}"), _f(co.get("cpu_seconds"), "{:.0f}"),
                        co.get("rejected_steps"), _f(co.get("max_overlap"), "{:.3g}")])
    _write_cycles(args.out / "threshold_cycles.csv", cases)

    # the cost per cycle against gamma0 (per kind: median over packings)
    cost_table = []
    for kind in ("repulsive", "none"):
        for g in sorted({c.gamma0 for c in cases if c.kind == kind}):
            cs = [costs.get(c.case, {}) for c in cases if c.kind == kind and c.gamma0 == g]
            spc = [x["steps"] / x["cycles"] for x in cs if x.get("steps") and x.get("cycles")]
            cpc = [x["cpu_seconds"] / x["cycles"] for x in cs if x.get("cpu_seconds") and x.get("cycles")]
            ov = [x["max_overlap"] for x in cs if x.get("max_overlap") is not None]
            cost_table.append({"kind": kind, "gamma0": g, "runs": len(cs),
                               "steps_per_cycle": float(np.median(spc)) if spc else None,
                               "cpu_s_per_cycle": float(np.median(cpc)) if cpc else None,
                               "max_overlap": float(max(ov)) if ov else None})

    out: dict[str, Any] = {"threshold": est_d,
                           "amplitudes": {k: amplitude_table(cases, k) for k in ("repulsive", "none")},
                           "cost_per_cycle": cost_table,
                           "runs": len(cases), "superseded_runs": superseded,
                           "finished": sum(status.get(c.case) == "finished" for c in cases),
                           "cpu_hours": sum((x.get("cpu_seconds") or 0.0) for x in costs.values()) / 3600.0}
    long_rows: list[dict[str, Any]] = []
    if args.adhesive is not None and (args.adhesive / "cases").exists():
        long_rows, long_cyc = collect_tables(args.adhesive)
        quick_cyc = args.quick_adhesive.with_name(args.quick_adhesive.stem + "_cycles.csv")
        out["adhesive_long"] = adhesive_long(long_rows, long_cyc, args.out, quick_cyc)
    steady_dirs = [d for d in args.steady if (d / "cases").exists()]
    steady_cases = []
    if steady_dirs:
        stables = [collect_tables(d) for d in steady_dirs]
        srows = [r for rows_, _ in stables for r in rows_]
        steady_cases = threshold_cases(srows, CycleTable.concat([t for _, t in stables]))
        pts = {(k, f): steady_viscosity(srows, k, f) for k in ("repulsive", "adhesive") for f in ("oscillatory", "steady")}
        fits = {k: steady_fits(v) for k, v in pts.items()}
        g0 = sorted({float(r["strain_amplitude"]) for r in srows if r.get("flow") == "oscillatory"
                     and r.get("strain_amplitude") is not None})
        out["steady_fig2"] = {"gamma0": g0, "points": {f"{k}/{f}": v for (k, f), v in pts.items()},
                              "fits": {f"{k}/{f}": v for (k, f), v in fits.items()}}
        if any(pts.values()):
            figure_steady_viscosity(pts, fits, args.out / "fig11_steady_viscosity.png", g0[0] if len(g0) == 1 else None)
    law_rows = _read_csv(args.law)
    law_msd: dict[str, tuple[list[float], list[float]]] = {}
    for r in _read_csv(args.law.with_name("law_cycles.csv")):
        if r.get("msd"):
            nn, mm = law_msd.setdefault(r["case"], ([], []))
            nn.append(float(r["n"]))
            mm.append(float(r["msd"]))
    adh_rows = load_tables([str(args.quick_adhesive)])[0] if args.quick_adhesive.exists() else []
    adh_rows = adh_rows + [r for r in long_rows if r.get("status") == "finished"]
    # the phase map: the threshold runs, the steady-state runs above gamma_c (their own OS
    # cases), the law's runs and the adhesive ones
    points = phase_points(cases + steady_cases, law_rows, adh_rows, law_msd)
    out["phase_map"] = {"points": len(points),
                        "by_state": {s: sum(p["state"] == s for p in points) for s in sorted({p["state"] for p in points})}}
    (args.out / "threshold.json").write_text(json.dumps(_json(out), indent=1) + "\n")
    if cases:
        figure_threshold(cases, args.out / "fig8_threshold.png", est_d)
    figure_phase_map(points, args.out / "fig9_phase_map.png", est_d)
    _print(out, cases)
    return 0


def _print(out: dict[str, Any], cases) -> None:
    print(f"{out['runs']} runs ({out['finished']} finished), {out['cpu_hours']:.2f} CPU-hours")
    for kind in ("repulsive", "none"):
        t = out["threshold"].get(kind)
        if not t:
            continue
        print(f"\n## {kind}: gamma_c = {_f(t['gamma_c'])}  interval {t['gamma_c_ci']}  bracket {t['bracket']}  "
              f"share-1/2 crossing {_f(t['gamma_half'])}  packings {t['packings']}")
        print(f"   onset fit {t['onset']}\n   exponents {t['exponents']}")
        print("| gamma0 | runs | absorbing / quiet / relaxing / active | cycles | eta' last | contact share | f (0.01 a) | D_yy [a^2/cycle] | log10 tau |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in out["amplitudes"][kind]:
            s = r["states"]
            print(f"| {r['gamma0']:g} | {r['runs']} | {s['absorbing']} / {s['quiet']} / {s['relaxing']} / {s['active']} | "
                  f"{','.join(str(c) for c in r['cycles'])} | {_f(r['eta_prime'], '{:.3f}')} ± {_f(r['eta_prime_err'], '{:.2g}')} | "
                  f"{_f(r['contact_share'], '{:.2f}')} | {_f(r['f_last'], '{:.3f}')} | {_f(r['d_yy'], '{:.3g}')} | "
                  f"{_f(r['log10_tau'], '{:.2f}')} ({r['tau_censored']} censored) |")
    print("\n| kind | gamma0 | runs | steps/cycle | CPU s/cycle | max overlap [a] |\n|---|---|---|---|---|---|")
    for r in out["cost_per_cycle"]:
        print(f"| {r['kind']} | {r['gamma0']:g} | {r['runs']} | {_f(r['steps_per_cycle'], '{:.0f}')} | "
              f"{_f(r['cpu_s_per_cycle'], '{:.3g}')} | {_f(r['max_overlap'], '{:.2g}')} |")
    for key, fit in (out.get("steady_fig2") or {}).get("fits", {}).items():
        pts = out["steady_fig2"]["points"][key]
        if pts:
            print(f"\nsteady Fig. 2 {key}: " + ", ".join(f"Sr {p['sr']:.3g}: {_f(p['eta'], '{:.3f}')} ± {_f(p['err'], '{:.2g}')} "
                                                   f"({p['packings']}/{p['of']})" for p in pts))
            print(f"   power law {fit.get('power_law')}\n   two-regime {fit.get('two_regime')}")
    for r in out.get("adhesive_long", []):
        print(f"\nadhesive long, gamma0 {r['gamma0']}: {r['cycles']} cycles, {r['verdict']}; drift/cycle "
              f"{_f(r['drift_per_cycle'])} ± {_f(r['drift_err'])}; fit {r['fit']}; values {r['values_at']}")


if __name__ == "__main__":
    raise SystemExit(main())
