"""The paper's claims, one by one, measured on the study's tables.

    python examples/paper/claims.py examples/paper/results [--variant quick] [--json FILE]

Reads ``<variant>_{ss,os}_{repulsive,adhesive}.csv`` (the ``rheodem collect`` tables) and
``<variant>_os_*_cycles.csv`` (per-cycle eta', eta'') from the results directory, and
prints, for each statement of the paper, the number this model gives with its error and the
run length behind it (a markdown table per claim); ``--json`` writes the same numbers.
Nothing here is fitted toward the paper: slopes are those of
:class:`rheodem.analysis.regimes.TwoRegimeFit` (power law below Sr_crit, plateau above,
Sr_crit fitted; model chosen by AICc) and of an ordinary power law over all Sr.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rheodem.sweep.cycle_series import case_cycle_series, viscosity_at_cycles
from rheodem.sweep.series import fit_power_law, load_tables, series_key
from rheodem.sweep.tables import _is_os, case_kind, relative_rate

KINDS = ("repulsive", "adhesive")


def _f(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}g}"


def _pm(v: Any, e: Any, digits: int = 3) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    if e is None or not math.isfinite(e):
        return f"{v:+.{digits}f}"
    return f"{v:+.{digits}f} ± {e:.{digits}f}"


def _config_label(row: dict[str, Any]) -> str:
    cfg = str(row.get("system.configuration") or "")
    if "Mono" in cfg:
        return "λ = 1"
    if "Bidi1.4" in cfg:
        return "λ = 1.4"
    lam = row.get("system.size_ratio")
    return f"λ = {lam:g}" if isinstance(lam, (int, float)) else "random packing"


def _clean_label(label: str) -> str:
    """A series label of the figures without TeX, paths and the keys every case shares."""
    import re

    label = (label.replace("$\\gamma_0$", "γ0").replace("$\\omega$", "ω").replace("$\\lambda$", "λ"))
    label = re.sub(r"configuration=\S*Mono\S*", "λ = 1", label)
    label = re.sub(r"configuration=\S*Bidi1\.4\S*", "λ = 1.4", label)
    label = re.sub(r"\s*(max_cycles|ω)=\S+", "", label)
    return label.strip()


def _os_label(row: dict[str, Any]) -> str:
    return f"γ0 = {row.get('strain_amplitude'):g}, {_config_label(row)}"


def _series(rows: list[dict[str, Any]], kind: str, flow: str) -> dict[tuple, list[dict[str, Any]]]:
    out: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        if case_kind(r) == kind and r.get("flow") == flow and relative_rate(r):
            out.setdefault(series_key(r), []).append(r)
    return {k: sorted(v, key=relative_rate) for k, v in sorted(out.items(), key=lambda kv: str(kv[0]))}


def steady_shear(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """SS eta_R over Sr: power-law slope over all points and the spread of eta_R."""
    out = []
    for kind in KINDS:
        for key, g in _series(rows, kind, "steady").items():
            sr = np.array([relative_rate(r) for r in g], float)
            eta = np.array([r["eta_r"] for r in g], float)
            err = np.array([_num(r.get("eta_r_err")) for r in g], float)
            fit = fit_power_law(sr, eta)
            out.append({"kind": kind, "series": _config_label(g[0]), "n_cases": len(g), "sr_min": sr.min(),
                        "sr_max": sr.max(), "slope": fit.slope, "slope_err": fit.slope_err,
                        "eta_min": eta.min(), "eta_max": eta.max(), "eta_err_median": float(np.nanmedian(err)),
                        "strain": float(np.nanmedian([_num(r.get("strain")) for r in g]))})
    return out


def oscillatory_slopes(rows, cycles, ns=(40, 400)) -> list[dict[str, Any]]:
    """Two-regime fits of |eta*| vs Sr per OS series at n = 40, 400, the longest common n and the end."""
    out = []
    for s in viscosity_at_cycles(rows, cycles, ns):
        f = s.fit
        row = {"kind": s.kind, "series": _clean_label(s.label), "n": s.n, "n_cases": int(s.sr.size),
               "states": {k: s.state.count(k) for k in sorted(set(s.state))}}
        if f is not None:
            lo, hi = f.slope_ci
            row.update(preferred=f.preferred, slope=f.slope, slope_err=f.slope_err, slope_ci=(lo, hi),
                       sr_crit=f.sr_crit, sr_crit_ci=f.sr_crit_ci,
                       power_law_slope=f.power_law.slope, power_law_slope_err=f.power_law.slope_err)
        out.append(row)
    return out


def slope_vs_n(rows, cycles, ns=(10, 20, 30, 40, 60, 100, 150, 200)) -> list[dict[str, Any]]:
    """Two-regime slope of |eta*| vs Sr of each OS series after n cycles (where the whole series
    has a value): does the paper's +-1/5 hold, and at which run lengths."""
    from rheodem.sweep.cycle_series import slopes_vs_cycles

    out = []
    for s in slopes_vs_cycles(rows, cycles, ns=list(ns)):
        out.append({"kind": s.kind, "series": _clean_label(s.label), "n": [int(v) for v in s.n],
                    "slope": [float(v) for v in s.slope], "err": [float(v) for v in s.err],
                    "ci_low": [float(v) for v in s.ci_low], "ci_high": [float(v) for v in s.ci_high],
                    "preferred": list(s.preferred)})
    return out


def _fraction(r: dict[str, Any], names: tuple[str, ...]) -> float:
    tot = sum((r.get(f"budget_values.{c}.value") or 0.0) for c in
              ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction"))
    part = sum((r.get(f"budget_values.{c}.value") or 0.0) for c in names)
    return part / tot if tot else math.nan


def _num(v: Any) -> float:
    """A table value as a float; nan where it is missing (but 0 stays 0)."""
    return math.nan if v is None or v == "" else float(v)


def _by_flow_and_kind(rows) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """(flow, kind, rows) for each non-empty combination, SS before OS, repulsive first."""
    out = []
    for flow in ("steady", "oscillatory"):
        for kind in KINDS:
            g = [r for r in rows if r.get("flow") == flow and case_kind(r) == kind]
            if g:
                out.append((flow, kind, g))
    return out


def budgets(rows) -> list[dict[str, Any]]:
    """Share of the viscosity (eta_R in SS, eta'_R in OS) carried by contacts and by the
    interparticle forces, per (flow, kind): median and largest over the cases."""
    out = []
    for flow, kind, g in _by_flow_and_kind(rows):
        con = np.array([_fraction(r, ("contact_normal", "contact_tangential")) for r in g])
        ipf = np.array([_fraction(r, ("repulsion", "attraction")) for r in g])
        lub = np.array([_fraction(r, ("lubrication",)) for r in g])
        out.append({"flow": flow, "kind": kind, "n_cases": len(g),
                    "contact_median": float(np.nanmedian(con)), "contact_max": float(np.nanmax(np.abs(con))),
                    "interparticle_median": float(np.nanmedian(ipf)),
                    "interparticle_max": float(np.nanmax(np.abs(ipf))),
                    "lubrication_median": float(np.nanmedian(lub))})
    return out


def microstructure(rows) -> list[dict[str, Any]]:
    """Mean overlap, <rr>_xy at gamma = 0 (OS), median gap vs Sr_attr, hydroclusters."""
    out = []
    for flow, kind, g in _by_flow_and_kind(rows):
        ov = np.array([_num(r.get("mean_overlap")) for r in g], float)
        d = {"flow": flow, "kind": kind, "n_cases": len(g), "mean_overlap_median": float(np.nanmedian(ov)),
             "mean_overlap_max": float(np.nanmax(ov))}
        if flow == "oscillatory":
            fx = np.array([_num(r.get("fabric_xy_zero_strain")) for r in g], float)
            fe = np.array([_num(r.get("fabric_xy_zero_strain_err")) for r in g], float)
            ok = np.isfinite(fx) & np.isfinite(fe)
            d.update(fabric_xy_abs_median=float(np.nanmedian(np.abs(fx))),
                     fabric_xy_abs_max=float(np.nanmax(np.abs(fx))),
                     fabric_within_2err=int(np.sum(np.abs(fx[ok]) <= 2 * fe[ok])), fabric_n=int(ok.sum()))
        out.append(d)
    return out


def median_gap_vs_sr(rows) -> list[dict[str, Any]]:
    """<h> against Sr (OS, per series): Kendall rank correlation and the range of <h>."""
    from scipy import stats

    out = []
    for kind in KINDS:
        for _key, g in _series(rows, kind, "oscillatory").items():
            sr = np.array([relative_rate(r) for r in g], float)
            h = np.array([_num(r.get("median_gap")) for r in g], float)
            ok = np.isfinite(h)
            if ok.sum() < 3:
                continue
            tau, p = stats.kendalltau(sr[ok], h[ok])   # exact p for small samples without ties
            out.append({"kind": kind, "series": _os_label(g[0]), "n_cases": int(ok.sum()),
                        "h_at_lowest_sr": float(h[ok][0]), "h_at_highest_sr": float(h[ok][-1]),
                        "kendall_tau": float(tau), "p": float(p)})
    return out


def clusters(rows) -> list[dict[str, Any]]:
    """Largest hydrocluster (last frame) and spanning at the lowest and highest Sr_attr (OS adhesive)."""
    out = []
    for _key, g in _series(rows, "adhesive", "oscillatory").items():
        lo, hi = g[0], g[-1]
        out.append({"series": _os_label(g[0]), "sr_lowest": relative_rate(lo),
                    "largest_lowest": lo.get("largest_cluster_fraction_last"),
                    "spanning_lowest": lo.get("spanning_cluster"), "sr_highest": relative_rate(hi),
                    "largest_highest": hi.get("largest_cluster_fraction_last"),
                    "spanning_highest": hi.get("spanning_cluster"),
                    "n_spanning": sum(bool(r.get("spanning_cluster")) for r in g), "n_cases": len(g)})
    return out


def transients(rows, cycles, window: int = 10) -> list[dict[str, Any]]:
    """Collapse of eta*(n) per group (series differing in gamma0 and force only) onto
    n Sr^alpha gamma0^beta: exponents with 95 % bootstrap intervals, quality Q against its noise
    floor and against the plain variables n, n/Sr, n*Sr, and the long-time values reached."""
    from rheodem.sweep.cycle_series import transient_collapses

    out = []
    for label, g, tc in transient_collapses(rows, cycles, window=window, n_bootstrap=100):
        eta_end = np.array([float(np.mean(c.eta_star[-window:])) for c in g])
        row = {"group": _clean_label(label), "n_cases": len(g), "states": {s: sum(c.state == s for c in g)
                                                            for s in sorted({c.state for c in g})},
               "eta_end_min": float(eta_end.min()), "eta_end_max": float(eta_end.max()),
               "n_max": int(max(c.n[-1] for c in g))}
        if isinstance(tc, str):
            row["error"] = tc
        else:
            row.update({"alpha": tc.alpha, "alpha_ci": list(tc.alpha_ci), "beta": tc.beta,
                        "beta_fitted": tc.beta_fitted, "beta_ci": list(tc.beta_ci) if tc.beta_fitted else None,
                        "quality": tc.quality, "noise_floor": tc.noise_floor, "coverage": tc.coverage,
                        "collapsed": tc.collapsed, "quality_reference": tc.quality_reference,
                        "n_included": int(np.size(tc.included)), "excluded": {str(k): v for k, v in tc.excluded.items()}})
        out.append(row)
    return out


def run_lengths(rows, cycles) -> list[dict[str, Any]]:
    """Per OS sweep kind: cases, how many stopped steady / at the cap, cycles run."""
    out = []
    cs = case_cycle_series(rows, cycles) if cycles is not None else []
    for kind in KINDS:
        g = [c for c in cs if c.kind == kind]
        if not g:
            continue
        ncyc = np.array([c.n[-1] for c in g])
        out.append({"kind": kind, "n_cases": len(g), "steady": sum(c.state == "steady" for c in g),
                    "capped": sum(c.state == "capped" for c in g),
                    "other": sum(c.state not in ("steady", "capped") for c in g),
                    "cycles_min": int(ncyc.min()), "cycles_median": float(np.median(ncyc)),
                    "cycles_max": int(ncyc.max())})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", type=Path, help="the results directory (tables of make_results.sh)")
    ap.add_argument("--variant", default="quick")
    ap.add_argument("--json", type=Path, help="write the numbers as JSON")
    args = ap.parse_args()
    tables = sorted(args.results.glob(f"{args.variant}_*.csv"))
    tables = [t for t in tables if not t.stem.endswith("_cycles")]
    if not tables:
        raise SystemExit(f"no {args.variant}_*.csv tables in {args.results}")
    rows, cycles = load_tables(tables)
    rows_os = [r for r in rows if _is_os(r)]
    res = {"run_lengths": run_lengths(rows_os, cycles), "steady_shear": steady_shear(rows),
           "oscillatory_slopes": oscillatory_slopes(rows, cycles) if cycles is not None else [],
           "budgets": budgets(rows), "microstructure": microstructure(rows),
           "median_gap": median_gap_vs_sr(rows), "clusters": clusters(rows),
           "transients": transients(rows, cycles) if cycles is not None else [],
           "slope_vs_n": slope_vs_n(rows, cycles) if cycles is not None else []}

    print("## Run lengths (OS)\n\n| kind | cases | steady | at cap | other | cycles min / median / max |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in res["run_lengths"]:
        print(f"| {r['kind']} | {r['n_cases']} | {r['steady']} | {r['capped']} | {r['other']} | "
              f"{r['cycles_min']} / {r['cycles_median']:.0f} / {r['cycles_max']} |")
    print("\n## SS: eta_R against Sr\n\n| kind | series | cases | Sr | power-law slope | eta_R min–max | "
          "median error |\n| --- | --- | --- | --- | --- | --- | --- |")
    for r in res["steady_shear"]:
        print(f"| {r['kind']} | {r['series']} | {r['n_cases']} | {_f(r['sr_min'], 2)}–{_f(r['sr_max'], 2)} | "
              f"{_pm(r['slope'], r['slope_err'])} | {r['eta_min']:.3f}–{r['eta_max']:.3f} | {_f(r['eta_err_median'])} |")
    print("\n## OS: |eta*| against Sr (two-regime fit; power law below Sr_crit)\n\n| kind | series | n | cases | "
          "states | preferred model | 2-regime slope ± SE | 95 % CI | Sr_crit (95 % CI) | power law, all Sr |\n"
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in res["oscillatory_slopes"]:
        ci = r.get("slope_ci", (math.nan, math.nan))
        sc = r.get("sr_crit_ci", (math.nan, math.nan))
        states = ", ".join(f"{k} {v}" for k, v in r["states"].items())
        print(f"| {r['kind']} | {r['series']} | {r['n']} | {r['n_cases']} | {states} | {r.get('preferred', '–')} | "
              f"{_pm(r.get('slope', math.nan), r.get('slope_err'))} | [{_f(ci[0])}, {_f(ci[1])}] | "
              f"{_f(r.get('sr_crit'))} [{_f(sc[0])}, {_f(sc[1])}] | "
              f"{_pm(r.get('power_law_slope', math.nan), r.get('power_law_slope_err'))} |")
    print("\n## OS: two-regime slope against the run length n (slope ± SE, model; only n where the whole "
          "series has a value)\n")
    for r in res["slope_vs_n"]:
        cells = ", ".join(f"n={n}: {_pm(v, e, 2)}{'' if m == 'two_regime' else ' (' + m + ')'}"
                          for n, v, e, m in zip(r["n"], r["slope"], r["err"], r["preferred"]))
        print(f"- {r['kind']} {r['series']}: {cells}")
    print("\n## Stress budget: share of the viscosity\n\n| flow | kind | cases | contacts median (max) | "
          "interparticle forces median (max) | lubrication median |\n| --- | --- | --- | --- | --- | --- |")
    for r in res["budgets"]:
        print(f"| {r['flow']} | {r['kind']} | {r['n_cases']} | {r['contact_median']:.2%} ({r['contact_max']:.2%}) | "
              f"{r['interparticle_median']:.2%} ({r['interparticle_max']:.2%}) | {r['lubrication_median']:.1%} |")
    print("\n## Overlaps and fabric\n\n| flow | kind | cases | mean overlap median (max) [a] | "
          "|<rr>_xy| at gamma = 0 median (max) | within 2 SE of 0 |\n| --- | --- | --- | --- | --- | --- |")
    for r in res["microstructure"]:
        fab = (f"{_f(r['fabric_xy_abs_median'])} ({_f(r['fabric_xy_abs_max'])}) | {r['fabric_within_2err']} of "
               f"{r['fabric_n']}" if "fabric_n" in r else "– | –")
        print(f"| {r['flow']} | {r['kind']} | {r['n_cases']} | {_f(r['mean_overlap_median'])} "
              f"({_f(r['mean_overlap_max'])}) | {fab} |")
    print("\n## Median gap <h> against Sr (OS)\n\n| kind | series | cases | <h> at lowest / highest Sr | Kendall τ "
          "(p) |\n| --- | --- | --- | --- | --- |")
    for r in res["median_gap"]:
        print(f"| {r['kind']} | {r['series']} | {r['n_cases']} | {r['h_at_lowest_sr']:.4f} / "
              f"{r['h_at_highest_sr']:.4f} | {r['kendall_tau']:+.2f} ({r['p']:.2g}) |")
    print("\n## Hydroclusters (OS adhesive, last frame)\n\n| series | lowest Sr_attr: largest (spans) | "
          "highest Sr_attr: largest (spans) | spanning cases |\n| --- | --- | --- | --- |")
    for r in res["clusters"]:
        print(f"| {r['series']} | Sr {_f(r['sr_lowest'], 2)}: {_f(r['largest_lowest'], 2)} ({r['spanning_lowest']}) | "
              f"Sr {_f(r['sr_highest'], 2)}: {_f(r['largest_highest'], 2)} ({r['spanning_highest']}) | "
              f"{r['n_spanning']} of {r['n_cases']} |")
    print("\n## Transient: collapse of eta*(n) onto n Sr^alpha gamma0^beta\n\n| group | cases | states | alpha "
          "(95 % CI) | beta (95 % CI) | Q / noise floor | Q of n, n/Sr, n*Sr | collapsed | eta* at the end |\n"
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in res["transients"]:
        states = ", ".join(f"{k} {v}" for k, v in r["states"].items())
        if "error" in r:
            print(f"| {r['group']} | {r['n_cases']} | {states} | {r['error']} | | | | | |")
            continue
        q = r["quality_reference"]
        beta = (f"{_f(r['beta'])} [{_f(r['beta_ci'][0])}, {_f(r['beta_ci'][1])}]" if r["beta_fitted"]
                else "0 (fixed)")
        print(f"| {r['group']} | {r['n_included']} of {r['n_cases']} | {states} | {_f(r['alpha'])} "
              f"[{_f(r['alpha_ci'][0])}, {_f(r['alpha_ci'][1])}] | {beta} | {_f(r['quality'])} / "
              f"{_f(r['noise_floor'])} | {_f(q.get('n'))}, {_f(q.get('n/Sr'))}, {_f(q.get('n*Sr'))} | "
              f"{r['collapsed']} | {r['eta_end_min']:.3f}–{r['eta_end_max']:.3f} |")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, default=lambda o: o if not isinstance(o, np.generic)
                                        else o.item()) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
