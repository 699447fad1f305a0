"""The reversibility threshold of the model at phi = 0.40, the phase map and the adhesive long
run (issue: "Above the reversibility threshold").

    python examples/threshold/threshold.py examples/threshold/threshold_repulsive \
        examples/threshold/threshold_none examples/threshold/threshold_repulsive_long \
        examples/threshold/threshold_none_long --adhesive examples/threshold/adhesive_long \
        --out examples/threshold/results

(the directories shown are the defaults). Reads the sweep directories that exist
(``rheodem collect`` is run on them, caches used; running cases count with their whole
cycles, as still relaxing unless they are steady; a run of a later directory supersedes one of
the same kind, amplitude and packing from an earlier one once it has run at least as many
cycles: the long-window runs of the bracket), the relaxation law's table
(``examples/paper/results/law_cases.csv``) and the quick study's adhesive OS table for the
phase map, and writes to ``--out``.

The tables in ``--out`` are the study's record: before anything is written the record in
``--archive`` (default: ``--out`` itself; ``--no-archive``: none) is read, and what it holds
and the sweep directories do not is carried forward:

- the runs (``threshold_cases.csv`` + ``threshold_cycles.csv``, rebuilt by
  :func:`rheodem.sweep.threshold_study.archived_cases`, their costs by ``archived_costs``): a
  live run with the same case hash replaces the archived one once it has at least as many
  cycles (else the archived one stays, and the printout says so); the other archived runs take
  part in the supersession above as the earliest directory. Costs and CPU-hours are the live
  ones of live runs and the archived ones of archived runs; ``threshold.json`` lists the runs
  whose raw data is not present in ``archived_runs``;
- without the adhesive long-run directory: its runs from ``adhesive_long_cycles.csv``, their
  saturation verdicts recomputed (Sr_attr, A and status from the archived ``threshold.json``);
- the steady-state Fig. 2 runs (``steady_runs.csv``, a row per run): a live run replaces the
  archived run of the same case hash unless it is unfinished and the archived one finished;
  the points and fits are computed from the merged runs. A record written before
  ``steady_runs.csv`` kept only the points and fits: they are carried per kind and flow
  without a run. The phase map keeps the steady-state OS runs' points (in ``threshold.json``,
  merged by case hash; a record written before those were stored keeps their states as
  counts per kind, carried and not drawn until that kind has a run).

Written to ``--out``:

- ``threshold_cases.csv``: one row per run: kind, Sr_repl, gamma0, packing, how it stopped,
  cycles, state (absorbing / quiet / relaxing / active), tau of D_yy (censored: a lower bound),
  the last window's active fraction and D_yy, last-window eta' and contact share, the cost (steps
  per cycle, CPU seconds per cycle) and the largest overlap;
- ``threshold_cycles.csv``: the per-cycle series of every run (eta', |eta*|, contact share
  and the activity columns);
- ``adhesive_long_cycles.csv``: the same for the adhesive long runs, every cycle;
- ``threshold.json``: gamma_c per kind (bracket, reversible bracket, share-of-packings
  crossing, onset fit with its interval), the relaxation-time law per kind (the times on each
  side and tau ~ |gamma0 - gamma_c|^-nu), the per-amplitude ensembles, the stationarity of the
  long active runs (eta' of cycles 11-21 against the last 50), the cost per cycle
  against gamma0, the adhesive long runs' saturation verdicts, the phase-map counts, the
  superseded and archived runs;
- ``steady_runs.csv``: one row per steady Fig. 2 run (OS and SS): forces, Sr, |eta*| or
  eta_r with errors, the drift test, the stress budget, contacts, cost;
- ``fig8_threshold.png``, ``fig9_phase_map.png``, ``fig10_adhesive_long.png``, and the
  steady-state Fig. 2 (``fig11_steady_viscosity.png``, its points, per-packing values and fits
  in ``threshold.json``),

and prints the tables of the README. Nothing is fitted toward the paper.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rheodem.analysis.saturation import Saturation
from rheodem.figures.threshold import figure_phase_map, figure_steady_viscosity, figure_threshold
from rheodem.sweep.collect import collect_tables
from rheodem.sweep.series import load_tables
from rheodem.sweep.tables import CycleTable, case_kind
from rheodem.sweep.threshold_study import (active_stationarity, amplitude_table, archived_cases, archived_costs,
                                           archived_steady_rows, cost_per_cycle, estimate_threshold, phase_points,
                                           relaxation_law, steady_fits, steady_viscosity, threshold_cases,
                                           write_cases_csv, write_cycles_csv, write_steady_csv)
from rheodem.sweep.threshold_study import fmt as _f

HERE = Path(__file__).resolve().parent
PAPER_RESULTS = HERE.parent / "paper" / "results"
SWEEPS = ("threshold_repulsive", "threshold_none", "threshold_repulsive_long", "threshold_none_long")
STEADY = ("steady_os_repulsive", "steady_os_adhesive", "steady_ss_repulsive", "steady_ss_adhesive")
KEYS = [(k, f) for k in ("repulsive", "adhesive") for f in ("oscillatory", "steady")]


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


def adhesive_long(series: list[tuple], meta: dict[str, dict[str, Any]], out_dir: Path) -> list[dict[str, Any]]:
    """The saturation verdict of each adhesive long run and their per-cycle table.
    ``series``: per run (gamma0, n, |eta*|, eta', case hash); ``meta``: per case hash its
    ``sr_attr``, ``hamaker``, ``status``, ``stop_reason``, ``packing``."""
    res = []
    for g, n, es, _e1, case in series:
        m = meta.get(case, {})
        res.append({"case": case, "gamma0": g, "sr_attr": m.get("sr_attr"), "hamaker": m.get("hamaker"),
                    "status": m.get("status"), "stop_reason": m.get("stop_reason"), "packing": m.get("packing"),
                    **Saturation().compute(n, es).to_dict()})
    with (out_dir / "adhesive_long_cycles.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "gamma0", "n", "eta_prime", "eta_star"])
        for g, n, es, e1, case in sorted(series, key=lambda s: s[0]):
            for k in range(n.size):
                w.writerow([case, g, int(n[k]), f"{e1[k]:.8g}", f"{es[k]:.8g}"])
    return res


def _adhesive_live(rows: list[dict[str, Any]], cyc: CycleTable) -> tuple[list[tuple], dict[str, dict[str, Any]]]:
    """The adhesive long runs' series and constants from their sweep's rows and cycle table."""
    by_row = {r["case"]: r for r in rows}
    series, meta = [], {}
    for case, idx in cyc.by_case().items():
        m = cyc.case_constants(idx)
        n = np.asarray(cyc["n"][idx], float)
        order = np.argsort(n)
        series.append((m.get("strain_amplitude"), n[order], np.asarray(cyc["eta_star"][idx], float)[order],
                       np.asarray(cyc["eta_prime"][idx], float)[order], case))
        row = by_row.get(case, {})
        meta[case] = {"sr_attr": row.get("sr_attr"), "hamaker": m.get("attraction.hamaker"),
                      "status": row.get("status"), "stop_reason": row.get("stop_reason"), "packing": row.get("packing")}
    return series, meta


def _adhesive_archived(rows: list[dict[str, Any]], verdicts: list[dict[str, Any]]
                       ) -> tuple[list[tuple], dict[str, dict[str, Any]]]:
    """The same from the record: ``adhesive_long_cycles.csv`` rows and the archived verdicts
    (their Sr_attr, A, status; a record without ``stop_reason`` predates it, and the long
    runs have no steady stop)."""
    by_case: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_case.setdefault(r["case"], []).append(r)
    series = []
    for case, rs in by_case.items():
        rs = sorted(rs, key=lambda r: int(r["n"]))
        n, es, e1 = (np.array([float(r[c]) for r in rs]) for c in ("n", "eta_star", "eta_prime"))
        series.append((float(rs[0]["gamma0"]), n, es, e1, case))
    meta = {v["case"]: {k: v.get(k) for k in ("sr_attr", "hamaker", "status", "stop_reason", "packing")}
            for v in verdicts}
    return series, meta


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


def _adhesive_rows(verdicts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The adhesive long runs' verdicts as the sweep rows :func:`phase_points` reads."""
    return [{"strain_amplitude": v.get("gamma0"), "sr_attr": v.get("sr_attr"), "stop_reason": v.get("stop_reason"),
             "n_cycles": v.get("cycles"), "status": v.get("status"), "packing": v.get("packing")} for v in verdicts]


def _keep_figure(archive_dir: Path | None, out_dir: Path, name: str) -> None:
    """A figure drawn from raw data that is gone: the archived one stays (copied to ``out_dir``
    when that is another directory)."""
    if archive_dir is not None and (archive_dir / name).exists() and archive_dir.resolve() != out_dir.resolve():
        shutil.copy2(archive_dir / name, out_dir / name)


def _read_archive(d: Path | None) -> dict[str, Any]:
    """The study's record in ``d`` (an earlier ``--out``): its runs, their costs, threshold.json
    and the adhesive long runs' cycle rows, all read before anything is written."""
    arch: dict[str, Any] = {"cases": [], "costs": {}, "json": {}, "adhesive": [], "steady": []}
    if d is None:
        return arch
    cases_csv, cycles_csv = d / "threshold_cases.csv", d / "threshold_cycles.csv"
    if cases_csv.exists() and cycles_csv.exists():
        arch["cases"] = archived_cases(cases_csv, cycles_csv)
        arch["costs"] = archived_costs(cases_csv)
    if (d / "threshold.json").exists():
        arch["json"] = json.loads((d / "threshold.json").read_text())
    arch["adhesive"] = _read_csv(d / "adhesive_long_cycles.csv")
    if (d / "steady_runs.csv").exists():
        arch["steady"] = archived_steady_rows(d / "steady_runs.csv")
    return arch


def _merge_archive(live, archived, live_hashes: set[str]) -> tuple[list, list[str], list[str]]:
    """The live runs with the archived ones: a live run of the same case hash replaces the
    archived one when it has at least as many cycles. Returns (the runs, the hashes taken from
    the archive, notes for the printout)."""
    by_hash = {c.case: k for k, c in enumerate(live)}
    cases, taken, notes = list(live), [], []
    for a in archived:
        k = by_hash.get(a.case)
        if k is None:
            cases.append(a)
            taken.append(a.case)
            if a.case in live_hashes:
                notes.append(f"archived run {a.case} kept: its live run has fewer cycles than a window")
        elif cases[k].relaxation.cycles < a.relaxation.cycles:
            notes.append(f"archived run {a.case} kept: its live run has {cases[k].relaxation.cycles} cycles, "
                         f"the archived one {a.relaxation.cycles}")
            cases[k] = a
            taken.append(a.case)
    return cases, taken, notes


def _fig2_points(points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Steady Fig. 2 points read from threshold.json (its null values are nan)."""
    return [{k: (math.nan if v is None and k in ("sr", "eta", "err") else v) for k, v in p.items()} for p in points]


def _steady_rows(steady_dirs: list[Path], archived: list[dict[str, Any]], notes: list[str]
                 ) -> tuple[list[dict[str, Any]], list, set[str]]:
    """The steady Fig. 2 runs: the live sweep rows (and their cycle tables) and the archived
    rows of ``steady_runs.csv`` whose case has no live row, or whose live row is unfinished
    while the archived one finished. Returns (the rows, the live cycle tables, the hashes taken
    from the record)."""
    rows: list[dict[str, Any]] = []
    tables = []
    for d in steady_dirs:
        rows_, t = collect_tables(d)
        rows += rows_
        tables.append(t)
    live = {r["case"]: k for k, r in enumerate(rows)}
    taken: set[str] = set()
    for a in archived:
        k = live.get(a["case"])
        if k is None:
            rows.append(a)
        elif rows[k].get("status") != "finished" and a.get("status") == "finished":
            notes.append(f"steady run {a['case']}: the archived finished run kept, "
                         f"the live one is {rows[k].get('status')}")
            rows[k] = a
        else:
            continue
        taken.add(a["case"])
    return rows, tables, taken


def _steady_section(steady_dirs: list[Path], arch: dict[str, Any], out_dir: Path, archive_dir: Path | None,
                    notes: list[str]) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, int]]:
    """Fig. 2 in the steady state, from the runs of :func:`_steady_rows` (written back to
    ``steady_runs.csv``, their points and fits to threshold.json); per (kind, flow) without a
    run, the points and fits of a record that predates ``steady_runs.csv``. The phase map's
    steady OS points: the live runs', then the archived ones of other cases (by case hash); a
    record of the old kind gave only counts per kind, carried while that kind has no run.
    Returns (the threshold.json section, the phase points, those counts)."""
    old = arch["json"].get("steady_fig2") or {}
    rows, tables, taken = _steady_rows(steady_dirs, arch["steady"], notes)
    costs = case_costs(steady_dirs)
    costs.update({r["case"]: {"cpu_seconds": r.get("cpu_seconds"), "steps": r.get("steps")} for r in rows
                  if r["case"] in taken})
    if rows:
        write_steady_csv(out_dir / "steady_runs.csv", rows, costs)
    pts = {(k, f): steady_viscosity(rows, k, f) for k, f in KEYS}
    fits = {k: steady_fits(v) for k, v in pts.items()}
    g0 = {float(r["strain_amplitude"]) for r in rows if r.get("flow") == "oscillatory"
          and r.get("strain_amplitude") is not None}
    carried = []
    for k in KEYS:
        a = (old.get("points") or {}).get("/".join(k))
        if not pts[k] and a and not arch["steady"]:
            pts[k] = _fig2_points(a)
            fits[k] = (old.get("fits") or {}).get("/".join(k)) or steady_fits(pts[k])
            carried.append("/".join(k))
    if carried:
        g0 |= set(old.get("gamma0") or [])
        notes.append(f"steady Fig. 2 {', '.join(carried)}: archived points and fits (a record without steady_runs.csv)")
    live = any(r["case"] not in taken for r in rows)
    if rows and not live:
        notes.append(f"steady Fig. 2: all {len(rows)} runs from the record, figure kept")
    phase: dict[str, list[dict[str, Any]]] = {}
    if tables:
        for c in threshold_cases([r for r in rows if r["case"] not in taken], CycleTable.concat(tables)):
            phase.setdefault(c.kind, []).extend(phase_points([c]))
    have = {p.get("case") for v in phase.values() for p in v}
    for kind, ps in (old.get("phase_points") or {}).items():
        phase.setdefault(kind, []).extend(p for p in ps if p.get("case") is None or p["case"] not in have)
    os_kinds = {case_kind(r) for r in rows if r.get("flow") == "oscillatory"}
    counts = {kind: c for kind, c in (old.get("phase_counts") or {}).items() if kind not in phase
              and kind not in os_kinds}
    cpu = [x.get("cpu_seconds") for x in costs.values() if x.get("cpu_seconds") is not None]
    section = {"gamma0": sorted(g0), "runs": len(rows), "archived_runs": sorted(taken),
               "cpu_hours": sum(cpu) / 3600.0, "points": {"/".join(k): v for k, v in pts.items()},
               "fits": {"/".join(k): v for k, v in fits.items()}, "phase_points": phase}
    if counts:
        section["phase_counts"] = counts
    if live:
        figure_steady_viscosity(pts, fits, out_dir / "fig11_steady_viscosity.png", min(g0) if len(g0) == 1 else None)
    elif rows or carried:  # nothing live: the figure of the record stays
        _keep_figure(archive_dir, out_dir, "fig11_steady_viscosity.png")
    return section, [p for v in phase.values() for p in v], {s: n for c in counts.values() for s, n in c.items()}


def _legacy_phase_counts(arch: dict[str, Any], law_rows, quick_rows, law_msd) -> dict[str, dict[str, int]] | None:
    """A record written before threshold.json kept the steady OS runs' phase points has only
    the phase map's counts: their states are those counts less the points rebuilt from the
    same record (its runs, the law's and the adhesive runs). Per kind (one kind only), or None
    when they do not add up to the archived steady OS runs."""
    j = arch["json"]
    old = j.get("steady_fig2") or {}
    by_state = (j.get("phase_map") or {}).get("by_state")
    os_runs = {k.split("/")[0]: sum(p.get("of") or 0 for p in v) for k, v in (old.get("points") or {}).items()
               if k.endswith("/oscillatory") and v}
    if not os_runs:
        return {}
    if not by_state or len(os_runs) != 1:
        return None
    long_rows = [r for r in _adhesive_rows(j.get("adhesive_long") or []) if r["status"] == "finished"]
    rebuilt = phase_points(arch["cases"], law_rows, quick_rows + long_rows, law_msd)
    rest = {s: n - sum(p["state"] == s for p in rebuilt) for s, n in by_state.items()}
    (kind, runs), = os_runs.items()
    if any(n < 0 for n in rest.values()) or sum(rest.values()) != runs:
        return None
    return {kind: {s: n for s, n in rest.items() if n}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweeps", nargs="*", type=Path, default=[HERE / s for s in SWEEPS],
                    help="threshold sweep directories, earliest first (default: the study's four)")
    ap.add_argument("--adhesive", type=Path, default=HERE / "adhesive_long",
                    help="the adhesive long-run sweep directory")
    ap.add_argument("--steady", type=Path, nargs="*", default=[HERE / s for s in STEADY],
                    help="the Fig. 2-in-the-steady-state sweep directories (steady_os_*, steady_ss_*)")
    ap.add_argument("--law", type=Path, default=PAPER_RESULTS / "law_cases.csv")
    ap.add_argument("--quick-adhesive", type=Path, default=PAPER_RESULTS / "quick_os_adhesive.csv")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--archive", type=Path, default=None,
                    help="the study's record to carry forward (an earlier --out; default: --out)")
    ap.add_argument("--no-archive", action="store_true", help="the sweep directories only")
    ap.add_argument("--bootstrap", type=int, default=1000)
    ap.add_argument("--no-collect", action="store_true", help="use the tables as they are")
    args = ap.parse_args()
    archive_dir = None if args.no_archive else (args.archive or args.out)
    arch = _read_archive(archive_dir)
    dirs = [d for d in args.sweeps if (d / "cases").exists()]
    adhesive = args.adhesive if args.adhesive is not None and (args.adhesive / "cases").exists() else None
    steady_dirs = [d for d in args.steady if (d / "cases").exists()]
    if not args.no_collect:
        for d in dirs + ([adhesive] if adhesive else []) + steady_dirs:
            subprocess.run([sys.executable, "-m", "rheodem.cli", "collect", str(d), "--quiet"], check=True)
    tables = [collect_tables(d) for d in dirs]
    rows = [r for rows_, _ in tables for r in rows_]
    cycles = CycleTable.concat([t for _, t in tables])
    live_hashes = {r["case"] for r in rows}
    merged, taken, notes = _merge_archive(threshold_cases(rows, cycles), arch["cases"], live_hashes)
    # archived runs are the earliest directory (0); a run of the same hash keeps its live directory's place
    cases, superseded = _latest_runs(merged, {r["case"]: k + 1 for k, (rs, _) in enumerate(tables) for r in rs})
    cases.sort(key=lambda c: (c.kind, c.gamma0, c.packing))  # the record's order, wherever a run came from
    superseded = sorted(set(superseded) | (set(arch["json"].get("superseded_runs") or []) - live_hashes))
    kept = {c.case for c in cases}
    archived_runs = sorted(h for h in taken if h in kept)
    if archived_runs:
        notes.append(f"{len(archived_runs)} of {len(cases)} runs from the record in {archive_dir} "
                     "(raw data not present)")
    costs = case_costs(dirs)
    costs.update({h: arch["costs"].get(h, {}) for h in taken})
    args.out.mkdir(parents=True, exist_ok=True)
    est = {k: estimate_threshold(cases, k, n_bootstrap=args.bootstrap) for k in ("repulsive", "none")}
    est_d = {k: (e.to_dict() if e is not None else None) for k, e in est.items()}

    write_cases_csv(args.out / "threshold_cases.csv", cases, costs)
    write_cycles_csv(args.out / "threshold_cycles.csv", cases)

    # the cost per cycle against gamma0 (per kind: median over packings)
    cost_table = []
    for kind in ("repulsive", "none"):
        for g in sorted({c.gamma0 for c in cases if c.kind == kind}):
            cs = [c for c in cases if c.kind == kind and c.gamma0 == g]
            per = [cost_per_cycle(costs.get(c.case, {}), c.relaxation.cycles) for c in cs]
            spc = [x for x, _ in per if x is not None]
            cpc = [y for _, y in per if y is not None]
            ov = [costs[c.case]["max_overlap"] for c in cs if (costs.get(c.case) or {}).get("max_overlap") is not None]
            cost_table.append({"kind": kind, "gamma0": g, "runs": len(cs),
                               "steps_per_cycle": float(np.median(spc)) if spc else None,
                               "cpu_s_per_cycle": float(np.median(cpc)) if cpc else None,
                               "max_overlap": float(max(ov)) if ov else None})

    out: dict[str, Any] = {"threshold": est_d,
                           "amplitudes": {k: amplitude_table(cases, k) for k in ("repulsive", "none")},
                           "cost_per_cycle": cost_table,
                           "relaxation_law": {k: relaxation_law(cases, k, est[k]) for k in ("repulsive", "none")},
                           "active_stationarity": active_stationarity(cases),
                           "runs": len(cases), "superseded_runs": superseded, "archived_runs": archived_runs,
                           "finished": sum(c.status == "finished" for c in cases),
                           "cpu_hours": sum((x.get("cpu_seconds") or 0.0) for x in costs.values()) / 3600.0}
    long_rows: list[dict[str, Any]] = []
    if adhesive is not None:
        long_rows, long_cyc = collect_tables(adhesive)
        series, meta = _adhesive_live(long_rows, long_cyc)
        out["adhesive_long"] = adhesive_long(series, meta, args.out)
        _figure_adhesive_long(series, out["adhesive_long"], args.out / "fig10_adhesive_long.png",
                              args.quick_adhesive.with_name(args.quick_adhesive.stem + "_cycles.csv"))
    elif arch["adhesive"]:
        notes.append(f"adhesive long runs: from {archive_dir / 'adhesive_long_cycles.csv'}, verdicts recomputed, "
                     "figure kept")
        series, meta = _adhesive_archived(arch["adhesive"], arch["json"].get("adhesive_long") or [])
        out["adhesive_long"] = adhesive_long(series, meta, args.out)
        long_rows = _adhesive_rows(out["adhesive_long"])
        _keep_figure(archive_dir, args.out, "fig10_adhesive_long.png")
    law_rows = _read_csv(args.law)
    law_msd: dict[str, tuple[list[float], list[float]]] = {}
    for r in _read_csv(args.law.with_name("law_cycles.csv")):
        if r.get("msd"):
            nn, mm = law_msd.setdefault(r["case"], ([], []))
            nn.append(float(r["n"]))
            mm.append(float(r["msd"]))
    quick_rows = load_tables([str(args.quick_adhesive)])[0] if args.quick_adhesive.exists() else []
    adh_rows = quick_rows + [r for r in long_rows if r.get("status") == "finished"]
    old_steady = arch["json"].get("steady_fig2")
    if old_steady is not None and "phase_points" not in old_steady:
        legacy = _legacy_phase_counts(arch, law_rows, quick_rows, law_msd)
        if legacy is None:
            notes.append("phase map: the archived steady-state OS runs do not follow from the record's counts: "
                         "left out")
        else:
            old_steady["phase_counts"] = legacy
    if steady_dirs or arch["steady"] or old_steady is not None:
        out["steady_fig2"], steady_pts, not_drawn = _steady_section(steady_dirs, arch, args.out, archive_dir, notes)
    else:
        steady_pts, not_drawn = [], {}
    # the phase map: the threshold runs, the steady-state runs above gamma_c (their own OS
    # cases), the law's runs and the adhesive ones
    points = phase_points(cases) + steady_pts + phase_points((), law_rows, adh_rows, law_msd)
    states = sorted({p["state"] for p in points} | set(not_drawn))
    out["phase_map"] = {"points": len(points) + sum(not_drawn.values()),
                        "by_state": {s: sum(p["state"] == s for p in points) + not_drawn.get(s, 0) for s in states}}
    if not_drawn:
        out["phase_map"]["not_drawn"] = not_drawn
        notes.append(f"phase map: {sum(not_drawn.values())} steady-state OS runs known by state only "
                     f"({not_drawn}), counted, not drawn")
    (args.out / "threshold.json").write_text(json.dumps(_json(out), indent=1) + "\n")
    if cases:
        figure_threshold(cases, args.out / "fig8_threshold.png", est_d)
    figure_phase_map(points, args.out / "fig9_phase_map.png", est_d)
    _print(out, cases)
    for n in notes:
        print(f"note: {n}")
    return 0


def _print(out: dict[str, Any], cases) -> None:
    print(f"{out['runs']} runs ({out['finished']} finished), {out['cpu_hours']:.2f} CPU-hours")
    for kind in ("repulsive", "none"):
        t = out["threshold"].get(kind)
        if not t:
            continue
        print(f"\n## {kind}: gamma_c = {_f(t['gamma_c'])}  interval {t['gamma_c_ci']}  bracket {t['bracket']}  "
              f"share-1/2 crossing {_f(t['gamma_half'])}  packings {t['packings']}")
        print(f"   onset fit {t['onset']}")
        print("| gamma0 | runs | absorbing / quiet / relaxing / active | cycles | eta' last | contact share | f (0.01 a) | D_yy [a^2/cycle] | log10 tau | quiet after (cycles) |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in out["amplitudes"][kind]:
            s = r["states"]
            print(f"| {r['gamma0']:g} | {r['runs']} | {s['absorbing']} / {s['quiet']} / {s['relaxing']} / {s['active']} | "
                  f"{','.join(str(c) for c in r['cycles'])} | {_f(r['eta_prime'], '{:.3f}')} ± {_f(r['eta_prime_err'], '{:.2g}')} | "
                  f"{_f(r['contact_share'], '{:.2f}')} | {_f(r['f_last'], '{:.3f}')} | {_f(r['d_yy'], '{:.3g}')} | "
                  f"{_f(r['log10_tau'], '{:.2f}')} ({r['tau_censored']} censored) | "
                  + ",".join(str(q) if q is not None else f">{n}" for q, n in zip(r["quiet_cycle"], r["cycles"]))
                  + " |")
        law = (out.get("relaxation_law") or {}).get(kind)
        if law:
            print(f"\n   relaxation times about gamma_c = {_f(law['gamma_c'])} (interval {law['gamma_c_ci']})\n"
                  "| gamma0 | side | tau [cycles] | ± ln | bound | packings | per packing | used |\n|---|---|---|---|---|---|---|---|")
            for r, p in zip(law["times"], law["points"]):
                bound = ("yes" if r["bound"] else "no") + (f" ({r['undecided']} relaxing)" if r["undecided"] else "")
                print(f"| {r['gamma0']:g} | {r['side']} | {_f(r['tau'], '{:.3g}')} | {_f(r['log_tau_err'], '{:.2f}')} | {bound} | "
                      f"{len(r['packings'])} | {r['times'] if r['times'] is not None else ''} | {'yes' if p['used'] else ''} |")
            for side, fit in law["fits"].items():
                ends = law["nu_at_gamma_c_ends"][side]
                if fit is None:
                    print(f"   nu {side}: fewer than two amplitudes")
                    continue
                print(f"   nu {side} = {fit['nu']:.2f} (CI {fit['nu_ci']}, {len(fit['amplitudes'])} amplitudes "
                      f"{fit['amplitudes']}, dof {fit['dof']}); at the ends of gamma_c's interval: "
                      + ", ".join(_f(v, '{:.2f}') for v in ends))
                j = law["joint"][side]
                if j:
                    print(f"   gamma_c free too: gamma_c = {j['gamma_c']:.3f} ± {j['gamma_c_err']:.2g}, "
                          f"nu = {j['nu']:.2f} ± {j['nu_err']:.2g} (dof {j['dof']})")
    print("\nactive runs of 60+ cycles: eta' of cycles 11-21 against the last 50\n"
          "| kind | gamma0 | packing | cycles | cycles 11-21 | last 50 | change | slope after 21 [1/cycle] |\n"
          "|---|---|---|---|---|---|---|---|")
    for r in out["active_stationarity"]:
        print(f"| {r['kind']} | {r['gamma0']:g} | {r['packing']} | {r['cycles']} | {r['early']:.3f} ± {r['early_err']:.2g} | "
              f"{r['late']:.3f} ± {r['late_err']:.2g} | {100 * r['change']:+.1f} % | {r['slope']:+.1e} |")
    print("\n| kind | gamma0 | runs | steps/cycle | CPU s/cycle | max overlap [a] |\n|---|---|---|---|---|---|")
    for r in out["cost_per_cycle"]:
        print(f"| {r['kind']} | {r['gamma0']:g} | {r['runs']} | {_f(r['steps_per_cycle'], '{:.0f}')} | "
              f"{_f(r['cpu_s_per_cycle'], '{:.3g}')} | {_f(r['max_overlap'], '{:.2g}')} |")
    for key, fit in (out.get("steady_fig2") or {}).get("fits", {}).items():
        pts = out["steady_fig2"]["points"][key]
        if pts:
            print(f"\nsteady Fig. 2 {key}: " + ", ".join(f"Sr {p['sr']:.3g}: {_f(p['eta'], '{:.3f}')} ± {_f(p['err'], '{:.2g}')} "
                                                   f"({p['packings']}/{p['of']})" for p in pts))
            for p in pts:
                print(f"   Sr {p['sr']:.3g}: " + "; ".join(
                    f"{r['packing']}: {_f(r['eta'], '{:.3f}')} ± {_f(r['err'], '{:.2g}')}"
                    + ("" if r["counted"] else f" (not counted: {r['stop_reason']})")
                    + (f", drift bound {_f(r['drift_bound'], '{:.2g}')}/cycle" if r.get("drift_bound") is not None
                       else "")
                    + f", contacts {_f(r.get('contact_share'), '{:.2f}')}"
                    + (f", D_yy {_f(r['d_yy'], '{:.2g}')}" if r.get("d_yy") is not None else "")
                    for r in p.get("runs", [])))
            print(f"   power law {fit.get('power_law')}\n   two-regime {fit.get('two_regime')}")
    sec = out.get("steady_fig2") or {}
    for kind in ("repulsive", "adhesive"):
        os_ = {json.dumps(p["key"], sort_keys=True): p for p in sec.get("points", {}).get(f"{kind}/oscillatory", [])}
        ss_ = {json.dumps(p["key"], sort_keys=True): p for p in sec.get("points", {}).get(f"{kind}/steady", [])}
        if not os_ and not ss_:
            continue
        print(f"\n| Sr ({kind}) | OS \\|eta*\\| (packings) | SS eta_r (packings) | OS / SS |\n|---|---|---|---|")
        for key in sorted(set(os_) | set(ss_), key=lambda k: (os_.get(k) or ss_.get(k))["sr"]):
            o, q = os_.get(key), ss_.get(key)
            sr = (o or q)["sr"]
            cell = (lambda p: f"{_f(p['eta'], '{:.2f}')} ± {_f(p['err'], '{:.2f}')} ({p['packings']})" if p else "–")
            ratio = (o["eta"] / q["eta"]) if o and q and math.isfinite(o["eta"]) and math.isfinite(q["eta"]) else math.nan
            print(f"| {sr:.3g} | {cell(o)} | {cell(q)} | {_f(ratio, '{:.2f}')} |")
    for r in out.get("adhesive_long", []):
        print(f"\nadhesive long, gamma0 {r['gamma0']}: {r['cycles']} cycles, {r['verdict']}; drift/cycle "
              f"{_f(r['drift_per_cycle'])} ± {_f(r['drift_err'])}; fit {r['fit']}; values {r['values_at']}")


if __name__ == "__main__":
    raise SystemExit(main())
