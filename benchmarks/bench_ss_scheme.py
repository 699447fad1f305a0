"""Steady shear: the position update schemes against a tight reference, side by side.

Three parts (``--part``, default ``schemes``):

- ``schemes``: frictional (mu_c = 0.5) bidisperse suspensions from the paper's seed files (N = 500,
  radius ratio 1.4, phi = 0.40 and 0.50), steady shear at gamma_dot = 0.01, k_n = 10^4 (the
  defaults), with ``rep``: repulsion Sr_repl = 1e-2 and no critical load, or ``clm``: the
  critical-load model F_CL = ``--critical-load`` (0.1 by default: friction-scaled rate
  6 pi mu a^2 gamma_dot / F_CL = 1.9, inside the shear-thickening range) and no repulsion.
  Each case runs every variant of ``--variants``:

  - ``euler``: ``scheme = "euler"`` at its defaults (max_displacement 1e-3, the steady-shear
    default before this benchmark);
  - ``heun_events``: at its defaults (error_tolerance 1e-4, gap_tolerance 1e-2, max_strain_step
    2.5e-3, cg_tolerance 1e-4);
  - ``tight`` / ``tighter``: ``heun_events`` with every step bound halved / quartered
    (max_strain_step 1.25e-3 / 6.25e-4, gap_tolerance 5e-3 / 2.5e-3, and error_tolerance 2.5e-5 /
    6.25e-6, a quarter / a sixteenth as the local error estimate is of order h^2) and the solves
    tighter (cg_tolerance 1e-5 / 1e-6). ``tight`` is the reference (run over ``--strain``):
    heun_events is second order between the cutoff crossings it corrects, so halving its bounds
    buys more accuracy per cost than Euler's first-order steps (an Euler run 4x tighter than its
    default costs 4x); ``tighter`` runs over the first ``--check-strain`` only and shows that the
    reference is converged: its deviation from ``tight`` there is smaller than the defaults' (the
    runs from one state track each other over that strain, then decorrelate, so longer runs
    compare only statistically; with ``--check-strain 0`` it runs the whole strain and becomes
    the reference);
  - ``euler_fine`` (not in the default list): Euler with max_displacement 2.5e-4, an
    independent, first-order check of the reference.

  Per run: N, phi, case, variant, strain, eta_r = Sigma_xy / (mu gamma_dot) with its block-average
  error (Flyvbjerg-Petersen, :func:`rheodem.analysis.statistics.block_average`) over the samples
  at strain >= ``--discard``, the stress budget by origin (the stress.csv columns sxy_stokes,
  sxy_lubrication, sxy_contact_normal + sxy_contact_tangential, sxy_repulsion, each / gamma_dot,
  with block errors), the contact number Z = 2 n_contacts / N and the frictional one
  2 n_frictional / N, the deviation from the reference over the first strain (RMS of eta_r(strain)
  - eta_r,ref(strain) over strain (0, 0.25] and (0, ``--early``], relative to eta_r,ref: the runs
  start from one state and still track each other there, a deterministic measure of the step
  error before the dynamics decorrelate), whether eta_r, Z and the hydrodynamic, contact and
  repulsion parts are within two combined block errors of the reference's, steps,
  steps per unit strain, solves per step, CG iterations per solve, rejected steps, wall time of
  the strain (compilation and start-up excluded: from the first progress report after the t = 0
  solve to the end), ms per step, s and CPU s per unit strain (CPU time: a load-independent cost
  on a shared machine), peak RSS. Each run is its own process;
  variants alternate within a case, so they see the same machine load.

- ``cost``: the cost in the steady state, load-independent: per case, the last frame of its
  ``euler`` run in ``--from-dirs`` (a whole strain, no Lees–Edwards offset) is the start of short
  runs (``--cost-strain``, 0.5) of each variant, alternating, ``--repeats`` times; CPU and wall
  seconds per unit strain, steps, solves, CG iterations (medians), and euler / variant in CPU time.

- ``lfdem``: LF_DEM's own case side by side (``--lfdem PATH`` to a binary built from its public
  repository; never part of rheodem, and this part only is needing it): the paper's bidisperse file
  (phi = 0.40, N = 500; read by both codes in LF_DEM's axes, flow x, gradient z), LF_DEM's defaults
  (k_n = 2000 F_R/a, k_t = 0.5 k_n, lubrication to a reduced gap of 0.5 regularised at 1e-3,
  disp_max 1e-3) with repulsion (F_R, Debye length 0.05 a), mu_c = 0.5, rate control ``-r
  {rate}r``; the parameter mapping of ``benchmarks/validate_stress.py`` (its docstring):
  ``sd_coeff = 1``, ``contact_relaxation_time = 0``, rheodem F_r = F_R / 2, code units mu = a =
  F_R = 1 so gamma_dot = rate / (6 pi), and eta_r(rheodem) = eta_r(LF_DEM) + 2.5 phi (LF_DEM's
  stress has no Einstein term). LF_DEM runs with ``integration_method`` 0 (Euler, one solve per
  step: its faster method; ``--lfdem-methods 0 1`` adds its default predictor-corrector, two
  solves per step); rheodem with the steady-shear default and with ``euler``. Wall time per unit
  strain is that of a strain-``--lfdem-strain`` run minus a
  strain-0.2 run (start-up, reading and compilation cancel), over ``--lfdem-strain`` - 0.2; one
  thread (NUMBA_NUM_THREADS=1, OMP_NUM_THREADS=1); eta_r over strain >= ``--lfdem-discard``.
  The ratio reported is LF_DEM's faster method over rheodem's run.

Prints a table per part and writes ``benchmarks/results/ss_scheme.json`` (each part its own key).

    python benchmarks/bench_ss_scheme.py                          # 4 cases, strain 3 (tighter: 1), ~20 CPU min
    python benchmarks/bench_ss_scheme.py --strain 20 --discard 2  # longer: smaller errors
    python benchmarks/bench_ss_scheme.py --part cost --from-dirs /tmp/rheodem-bench-ss   # CPU s/strain, steady state
    python benchmarks/bench_ss_scheme.py --cases 0.40-rep --variants euler heun_events --n 2000
    python benchmarks/bench_ss_scheme.py --part lfdem --lfdem /tmp/lfdem/LF_DEM/LF_DEM

With ``--n`` other than 500, each case is a random packing at the same phi and radius ratio
(seed 1) instead of the paper's file (the paper has no larger configuration).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "configurations"
RATE = 0.01
CASES = {f"{phi}-{kind}": (phi, kind) for phi in ("0.40", "0.50") for kind in ("rep", "clm")}
VARIANTS = {
    "euler": {"scheme": "euler"},
    "heun_events": {"scheme": "heun_events"},
    "tight": {"scheme": "heun_events", "error_tolerance": 2.5e-5, "gap_tolerance": 5e-3, "max_strain_step": 1.25e-3,
              "cg_tolerance": 1e-5},
    "tighter": {"scheme": "heun_events", "error_tolerance": 6.25e-6, "gap_tolerance": 2.5e-3,
                "max_strain_step": 6.25e-4, "cg_tolerance": 1e-6},
    "euler_fine": {"scheme": "euler", "max_displacement": 2.5e-4},
}
REFERENCE = "tighter"
#: stress.csv columns of the budget, by origin (each / gamma_dot: its share of eta_r)
BUDGET = {"hydrodynamic": ("sxy_stokes", "sxy_lubrication"), "stokes": ("sxy_stokes",),
          "lubrication": ("sxy_lubrication",), "contact": ("sxy_contact_normal", "sxy_contact_tangential"),
          "contact_normal": ("sxy_contact_normal",), "contact_tangential": ("sxy_contact_tangential",),
          "repulsion": ("sxy_repulsion",)}


def case_config(case: str, variant: str, strain: float, n: int, critical_load: float,
                samples: int = 100) -> dict:
    """The run configuration of one case and variant (n = 500: the paper's seed file)."""
    phi, kind = CASES[case]
    seed = SHARED / f"D3N500VF{float(phi):g}Bidi1.4_0.5Cubic_1_.dat"
    system = ({"configuration": str(seed), "configuration_axes": "hlgd"} if n == 500 and seed.is_file()
              else {"n_particles": n, "volume_fraction": float(phi), "size_ratio": 1.4, "seed": 1})
    raw = {
        "system": system,
        "flow": {"type": "steady", "shear_rate": RATE, "strain": strain},
        "contact": {"friction": 0.5, "critical_load": critical_load if kind == "clm" else 0.0},
        "integrator": {"type": "overdamped", **VARIANTS[variant]},
        "output": {"stress_samples_per_unit_strain": samples, "frames_per_unit_strain": 0,
                   "checkpoint_interval": 1e9},
    }
    if kind == "rep":
        raw["repulsion"] = {"sr": 1e-2}
    return raw


def _timed_run(raw: dict, out: Path) -> dict:
    """Run ``raw`` into ``out`` (fresh) in this process; wall time from the first progress report."""
    from rheodem.simulation import Simulation

    if out.exists():
        shutil.rmtree(out)
    sim = Simulation(raw, out, quiet=True)
    marks: list[tuple[float, float, float]] = []
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run(progress=lambda r: marks.append((r.value, time.perf_counter(), time.process_time())))
    t1, c1 = time.perf_counter(), time.process_time()
    # the first report comes after the t = 0 solve (compilation, reading, list build before it)
    v0, w0, cpu0 = marks[0] if marks else (0.0, t0, c0)
    work = sim.integrator.work()
    meta = json.loads((out / "run.json").read_text())
    return {"sim": sim, "work": work, "wall_process_s": t1 - t0, "wall_s": t1 - w0, "cpu_s": c1 - cpu0,
            "cpu_process_s": c1 - c0, "strain_timed": meta_strain(out) - v0,
            "scheme": meta["integrator"]["scheme"], "integrator_meta": meta["integrator"]}


def meta_strain(out: Path) -> float:
    import numpy as np

    s = np.genfromtxt(out / "stress.csv", delimiter=",", names=True)
    return float(s["strain_total"][-1])


def _block(x) -> tuple[float, float]:
    from rheodem.analysis.statistics import block_average

    b = block_average(x)
    return float(b.mean), float(b.err)


def _skipped(case: str, variant: str, args) -> dict | None:
    """A placeholder row (NaN) when the file ``<workdir>/skip`` lists ``case variant``: a long call
    cut short without losing the rows it has (its table is rebuilt by a later ``--merge``)."""
    path = Path(args.workdir) / "skip"
    if not path.is_file() or f"{case} {variant}" not in path.read_text().splitlines():
        return None
    nan = float("nan")
    return {"case": case, "variant": variant, "skipped": True, "n_particles": 0, "volume_fraction": nan,
            "strain": nan, "eta_r": nan, "eta_r_err": nan, "z": nan, "z_err": nan, "early_strain": [],
            "early_eta": [], "budget": {k: {"value": nan, "err": nan} for k in BUDGET},
            "steps_per_unit_strain": nan, "solves_per_step": nan, "cg_iterations_per_solve": nan,
            "ms_per_step": nan, "s_per_unit_strain": nan, "peak_rss_mb": nan}


def run_one(case: str, variant: str, args) -> dict:
    """One run in this process; the analysis of its stress log."""
    import numpy as np

    skip = _skipped(case, variant, args)
    if skip is not None:
        return skip

    out = Path(args.workdir) / f"{case}-{variant}-{args.n}"
    r = _timed_run(case_config(case, variant, args.strain, args.n, args.critical_load), out)
    r["n"], r["phi"] = r["sim"].system.n, r["sim"].system.phi
    return _analyse(case, variant, args, out, r)


def row_from_dir(case: str, variant: str, args, out: Path) -> dict:
    """The row of a finished run directory of an earlier call that could not report (``--from-dirs``):
    counters from its run.json, wall time from its start and finish stamps (start-up included), no
    CPU time."""
    from datetime import datetime

    meta = json.loads((out / "run.json").read_text())
    integ = meta["integrator"]
    if meta.get("status") != "finished":  # --partial: a run stopped part-way (its statistics only)
        row = _analyse(case, variant, args, out, {
            "work": {k: float("nan") for k in ("steps", "solves", "cg_iterations", "rejected_steps",
                                              "cutoff_crossings")},
            "wall_s": float("nan"), "wall_process_s": float("nan"), "cpu_s": None, "strain_timed": meta_strain(out),
            "scheme": integ["scheme"], "n": meta["system"]["n_particles"], "phi": meta["system"]["volume_fraction"]})
        row.update(partial=True, timing=None, peak_rss_mb=None, load_average_at_end=None)
        return row
    wall = (datetime.fromisoformat(meta["finished"]) - datetime.fromisoformat(meta["started"])).total_seconds()
    work = {k: float(integ[k]) for k in ("steps", "solves", "cg_iterations", "rejected_steps", "cutoff_crossings")}
    r = {"work": work, "wall_s": wall, "wall_process_s": wall, "cpu_s": None, "strain_timed": meta_strain(out),
         "scheme": integ["scheme"], "n": meta["system"]["n_particles"], "phi": meta["system"]["volume_fraction"]}
    row = _analyse(case, variant, args, out, r)
    row.update(timing="run.json stamps (start-up included)", peak_rss_mb=None, load_average_at_end=None)
    return row


def _analyse(case: str, variant: str, args, out: Path, r: dict) -> dict:
    import numpy as np

    s = np.genfromtxt(out / "stress.csv", delimiter=",", names=True)
    keep = s["strain_total"] >= args.discard
    rate = s["rate"][keep]
    eta, eta_err = _block(s["sxy"][keep] / rate)
    budget = {}
    for name, cols in BUDGET.items():
        m, e = _block(sum(s[c][keep] for c in cols) / rate)
        budget[name] = {"value": m, "err": e}
    n = r["n"]
    z, z_err = _block(2.0 * s["n_contacts"][keep] / n)
    zf, zf_err = _block(2.0 * s["n_frictional"][keep] / n)
    w = r["work"]
    strain = r["strain_timed"]
    early = s["strain_total"] <= args.early
    return {
        "case": case, "variant": variant, "scheme": r["scheme"], "settings": VARIANTS[variant],
        "n_requested": args.n,
        "n_particles": n, "volume_fraction": r["phi"], "shear_rate": RATE,
        "critical_load": args.critical_load if CASES[case][1] == "clm" else 0.0,
        "strain": float(s["strain_total"][-1]), "discard_strain": args.discard, "samples": int(keep.sum()),
        "eta_r": eta, "eta_r_err": eta_err, "budget": budget, "z": z, "z_err": z_err,
        "z_frictional": zf, "z_frictional_err": zf_err,
        "early_strain": [float(x) for x in s["strain_total"][early]],
        "early_eta": [float(x) for x in (s["sxy"][early] / s["rate"][early])],
        "steps": w["steps"], "steps_per_unit_strain": w["steps"] / float(s["strain_total"][-1]),
        "solves_per_step": w["solves"] / max(w["steps"], 1.0),
        "cg_iterations_per_solve": w["cg_iterations"] / max(w["solves"], 1.0),
        "rejected_steps": w["rejected_steps"], "cutoff_crossings": w["cutoff_crossings"],
        "wall_s": r["wall_s"], "wall_process_s": r["wall_process_s"], "strain_timed": strain,
        "s_per_unit_strain": r["wall_s"] / strain, "ms_per_step": 1e3 * r["wall_s"] / max(w["steps"], 1.0),
        "cpu_s": r["cpu_s"], "cpu_s_per_unit_strain": None if r["cpu_s"] is None else r["cpu_s"] / strain,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "load_average_at_end": os.getloadavg()[0],
    }


def _reload_early(row: dict, dirs: list[Path], early: float) -> None:
    """Refresh a row's early eta_r(strain) series from its run directory (``<dir>/<case>-<variant>-<N>``
    in one of ``dirs``), so rows of earlier calls get the window of this one."""
    import numpy as np

    for d in dirs:
        path = Path(d) / f"{row['case']}-{row['variant']}-{row.get('n_requested', 500)}" / "stress.csv"
        if path.is_file():
            s = np.genfromtxt(path, delimiter=",", names=True)
            k = s["strain_total"] <= early + 1e-9
            row["early_strain"] = [float(x) for x in s["strain_total"][k]]
            row["early_eta"] = [float(x) for x in s["sxy"][k] / s["rate"][k]]
            return


def _early_deviation(run: dict, ref: dict, upto: float | None = None) -> float | None:
    """RMS of eta_r(strain) - eta_r,ref(strain) over the common early samples (same strains), up to
    strain ``upto`` (None: all of the stored window), relative to the reference's mean there."""
    import numpy as np

    a = dict(zip(np.round(run["early_strain"], 9), run["early_eta"]))
    b = dict(zip(np.round(ref["early_strain"], 9), ref["early_eta"]))
    common = sorted(k for k in set(a) & set(b) - {0.0} if upto is None or k <= upto + 1e-9)
    if not common:
        return None
    return float(np.sqrt(np.mean([(a[k] - b[k]) ** 2 for k in common])) / np.mean([b[k] for k in common]))


def _reference_of(by: dict, case: str) -> dict | None:
    """The case's reference run: the tightest variant it has run to the end (``tighter``, else
    ``tight``), else the tightest one stopped part-way (``--partial``)."""
    have = [by[(case, name)] for name in (REFERENCE, "tight") if (case, name) in by]
    whole = [r for r in have if not r.get("partial")]
    return (whole or have or [None])[0]


def schemes(args) -> dict:
    results = []
    for path in args.merge:  # rows of earlier calls (other cases or strains), replaced by this call's
        doc = json.loads(Path(path).read_text())
        rows = [r for r in doc["parts"]["schemes"]["results"] if not r.get("skipped")]
        results = [r for r in results if (r["case"], r["variant"]) not in {(x["case"], x["variant"]) for x in rows}]
        results += rows
    for case in args.cases:
        for variant in args.variants:
            done = [Path(d) / f"{case}-{variant}-{args.n}" for d in args.from_dirs]
            done = [d for d in done if (d / "run.json").is_file()
                    and (args.partial or json.loads((d / "run.json").read_text()).get("status") == "finished")]
            if done:
                res = row_from_dir(case, variant, args, done[0])
                results = [r for r in results if (r["case"], r["variant"]) != (case, variant)] + [res]
                print(f"{case:9s} {variant:12s} from {done[0]}", flush=True)
                continue
            if args.collect_only:
                continue
            check = variant == REFERENCE and args.check_strain > 0  # the reference's convergence check
            strain = args.check_strain if check else args.strain
            cmd = [sys.executable, __file__, "--one", case, variant, "--strain", str(strain), "--discard",
                   str(args.discard), "--early", str(args.early), "--n", str(args.n), "--critical-load",
                   str(args.critical_load), "--workdir", str(args.workdir)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-3000:], file=sys.stderr)
                raise SystemExit(f"{case} {variant} failed")
            res = json.loads(proc.stdout.strip().splitlines()[-1])
            if check:
                res["partial"] = True
            results = [r for r in results if (r["case"], r["variant"]) != (case, variant)] + [res]
            print(f"{case:9s} {variant:12s} N={res['n_particles']} strain {res['strain']:g}: eta_r "
                  f"{res['eta_r']:.3f} ± {res['eta_r_err']:.3f}, Z {res['z']:.3f}, {res['steps_per_unit_strain']:.0f} "
                  f"steps/strain, {res['cg_iterations_per_solve']:.1f} CG it/solve, {res['s_per_unit_strain']:.2f} "
                  f"s/strain", flush=True)
    order = {c: k for k, c in enumerate(CASES)}
    vorder = {v: k for k, v in enumerate(VARIANTS)}
    results.sort(key=lambda r: (order[r["case"]], vorder[r["variant"]]))
    by = {(r["case"], r["variant"]): r for r in results}
    for r in results:
        _reload_early(r, args.run_dirs + [args.workdir], args.early)
    for r in results:
        for key in ("early_rms_deviation_from_reference", "early_rms_deviation_from_reference_0.25", "vs_reference",
                    "within_2_sigma_of_reference",
                    "cost_vs_reference", "speedup_vs_euler", "cpu_speedup_vs_euler"):
            r.pop(key, None)
        ref = _reference_of(by, r["case"])
        r["reference"] = ref["variant"] if ref is not None else None
        if ref is None or r is ref:
            continue
        r["early_rms_deviation_from_reference"] = _early_deviation(r, ref)
        r["early_rms_deviation_from_reference_0.25"] = _early_deviation(r, ref, 0.25)
        comb = lambda a, b: math.hypot(a, b)  # noqa: E731
        r["vs_reference"] = {
            "eta_r": {"diff": r["eta_r"] - ref["eta_r"], "err": comb(r["eta_r_err"], ref["eta_r_err"])},
            "z": {"diff": r["z"] - ref["z"], "err": comb(r["z_err"], ref["z_err"])},
            **{k: {"diff": r["budget"][k]["value"] - ref["budget"][k]["value"],
                   "err": comb(r["budget"][k]["err"], ref["budget"][k]["err"])} for k in r["budget"]}}
        checked = [abs(v["diff"]) <= 2 * v["err"] for k, v in r["vs_reference"].items()
                   if k in ("eta_r", "z", "hydrodynamic", "contact", "repulsion")]
        r["within_2_sigma_of_reference"] = None if r.get("partial") else all(checked)
        r["cost_vs_reference"] = ref["s_per_unit_strain"] / r["s_per_unit_strain"]
    for r in results:
        eu = by.get((r["case"], "euler"))
        if eu is not None and r is not eu and not r.get("partial"):
            r["speedup_vs_euler"] = eu["s_per_unit_strain"] / r["s_per_unit_strain"]
            if r.get("cpu_s_per_unit_strain") and eu.get("cpu_s_per_unit_strain"):
                r["cpu_speedup_vs_euler"] = eu["cpu_s_per_unit_strain"] / r["cpu_s_per_unit_strain"]
    print()
    print(f"gamma_dot = {RATE}, mu_c = 0.5, k_n = 1e4, F_CL (clm) = {args.critical_load:g}; eta_r over strain >= "
          f"{args.discard:g} (each row: its strain window); reference: tight ({REFERENCE} when run to the end; "
          f"else it checks tight over the first strain); 'vs ref': eta_r, Z and the budget by origin within 2 "
          f"combined errors")
    print("| case | N | phi | variant | strain window | eta_r | hydro | contact | repulsion | Z "
          "| dev. from ref (0-0.25, 0-early) | steps/strain "
          "| solves/step | CG it/solve | ms/step | s/strain | CPU s/strain | euler/this (wall, CPU) | peak RSS MB "
          "| vs ref (2 sigma) |")
    print("| --- " * 20 + "|")
    for r in results:
        b = r["budget"]
        pm = lambda d: f"{d['value']:.3f} ± {d['err']:.3f}"  # noqa: E731
        dev = r.get("early_rms_deviation_from_reference")
        dev25 = r.get("early_rms_deviation_from_reference_0.25")
        sp = r.get("speedup_vs_euler")
        cs = r.get("cpu_speedup_vs_euler")
        cpu = r.get("cpu_s_per_unit_strain")
        rss = "" if r.get("peak_rss_mb") is None else f"{r['peak_rss_mb']:.0f}"
        ok = r.get("within_2_sigma_of_reference")
        print(f"| {r['case']} | {r['n_particles']} | {r['volume_fraction']:.3f} | {r['variant']} | "
              f"{r['discard_strain']:g}-{r['strain']:g} | "
              f"{r['eta_r']:.3f} ± {r['eta_r_err']:.3f} | {pm(b['hydrodynamic'])} | {pm(b['contact'])} | "
              f"{pm(b['repulsion'])} | {r['z']:.3f} ± {r['z_err']:.3f} | "
              f"{'' if dev is None else f'{dev25:.1e}, {dev:.1e}'} | {r['steps_per_unit_strain']:.0f} | "
              f"{r['solves_per_step']:.2f} | "
              f"{r['cg_iterations_per_solve']:.1f} | {r['ms_per_step']:.2f} | {r['s_per_unit_strain']:.2f} | "
              f"{'' if cpu is None else f'{cpu:.2f}'} | {'' if sp is None else f'{sp:.2f}x'}"
              f"{'' if cs is None else f', {cs:.2f}x'} | {rss} | {'' if ok is None else ok} |")
    return {"settings": {"strain": args.strain, "discard": args.discard, "early": args.early, "n": args.n,
                         "critical_load": args.critical_load, "shear_rate": RATE, "reference": REFERENCE,
                         "variants": {v: VARIANTS[v] for v in sorted({r["variant"] for r in results}, key=vorder.get)},
                         "merged_from": [str(p) for p in args.merge],
                         "note": "each row carries its own strain, discard and settings"},
            "results": results}


# --------------------------------------------------------------------------- cost in the steady state
def _steady_configuration(run_dir: Path, dest: Path) -> Path:
    """The last frame of a finished run (at a whole strain: no Lees–Edwards offset) as a
    configuration file in rheodem's axes."""
    import gsd.hoomd
    import numpy as np

    with gsd.hoomd.open(run_dir / "trajectory.gsd") as f:
        fr = f[-1]
        pos = np.array(fr.log["particles/position64"])
        strain = float(fr.log["rheodem/strain"][0])
        radii = 0.5 * np.array(fr.particles.diameter, float)
    box = [float(x) for x in json.loads((run_dir / "run.json").read_text())["system"]["box"]]  # gsd's is float32
    if abs(strain - round(strain)) > 1e-9:
        raise SystemExit(f"{run_dir}: its last frame is at strain {strain}, not a whole strain")
    small = int(np.sum(radii == radii.min()))
    lines = ["# np1 np2 vf lx ly lz vf1 vf2 disp",
             f"# {small} {len(radii) - small} 0 {box[0]!r} {box[1]!r} {box[2]!r} 0 0 0"]
    lines += [" ".join(repr(float(v)) for v in (x, y, z, r)) for (x, y, z), r in zip(pos, radii)]
    dest.write_text("\n".join(lines) + "\n")
    return dest


def _cost_one(args) -> dict:
    """Worker (``--cost-one CASE VARIANT``): CPU and wall time of ``--cost-strain`` from the steady
    configuration ``--cost-conf``."""
    case, variant = args.cost_one
    raw = case_config(case, variant, args.cost_strain, 500, args.critical_load)
    raw["system"] = {"configuration": str(args.cost_conf), "configuration_axes": "rheodem"}
    out = Path(args.workdir) / f"cost-{case}-{variant}"
    _timed_run(case_config(case, variant, 0.02, 500, args.critical_load) | {"system": raw["system"]},
               out.with_name(out.name + "-warmup"))
    r = _timed_run(raw, out)
    w = r["work"]
    return {"case": case, "variant": variant, "scheme": r["scheme"], "strain": r["strain_timed"],
            "cpu_s_per_unit_strain": r["cpu_s"] / r["strain_timed"],
            "s_per_unit_strain": r["wall_s"] / r["strain_timed"],
            "steps_per_unit_strain": w["steps"] / r["strain_timed"],
            "solves_per_step": w["solves"] / max(w["steps"], 1),
            "cg_iterations_per_solve": w["cg_iterations"] / max(w["solves"], 1), "rejected_steps": w["rejected_steps"],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "load_average_at_end": os.getloadavg()[0]}


def cost(args) -> dict:
    """Per case: the last frame of its euler run in ``--from-dirs`` (a steady state), then every
    variant run over ``--cost-strain`` from it, variants alternating, ``--repeats`` times."""
    import numpy as np

    rows = []
    for path in args.merge:  # runs of earlier calls (other cases)
        rows += json.loads(Path(path).read_text())["parts"]["cost"]["runs"]
    work = Path(args.workdir)
    for case in args.cases:
        src = next((Path(d) / f"{case}-euler-500" for d in args.from_dirs
                    if (Path(d) / f"{case}-euler-500" / "trajectory.gsd").is_file()), None)
        if src is None:
            print(f"{case}: no finished euler run in --from-dirs; skipped")
            continue
        conf = _steady_configuration(src, work / f"steady-{case}.dat")
        for rep in range(args.repeats):
            for variant in args.variants:
                cmd = [sys.executable, __file__, "--cost-one", case, variant, "--cost-strain", str(args.cost_strain),
                       "--cost-conf", str(conf), "--critical-load", str(args.critical_load),
                       "--workdir", str(args.workdir)]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    print(proc.stderr[-3000:], file=sys.stderr)
                    raise SystemExit(f"cost {case} {variant} failed")
                row = json.loads(proc.stdout.strip().splitlines()[-1])
                row["repeat"], row["from"] = rep, str(src)
                rows.append(row)
                print(f"{case:9s} {variant:12s} #{rep}: {row['cpu_s_per_unit_strain']:.2f} CPU s/strain "
                      f"({row['s_per_unit_strain']:.2f} wall), {row['steps_per_unit_strain']:.0f} steps/strain, "
                      f"{row['solves_per_step']:.2f} solves/step, {row['cg_iterations_per_solve']:.1f} CG it/solve",
                      flush=True)
    summary = []
    strains = [r["strain"] for r in rows] or [0.0]
    reps = sorted({sum(1 for x in rows if (x["case"], x["variant"]) == (r["case"], r["variant"])) for r in rows})
    print(f"\ncost from the steady state (last frame of the euler run), timed strain "
          f"{min(strains):.3g}-{max(strains):.3g} (from the first progress report), medians of {reps} runs")
    print("| case | variant | CPU s/strain | wall s/strain | steps/strain | solves/step | CG it/solve | "
          "euler / this (CPU) | peak RSS MB |")
    print("| --- " * 9 + "|")
    for case in [c for c in CASES if any(r["case"] == c for r in rows)]:
        med = {}
        for variant in args.variants:
            rs = [r for r in rows if r["case"] == case and r["variant"] == variant]
            if not rs:
                continue
            m = {k: float(np.median([r[k] for r in rs])) for k in ("cpu_s_per_unit_strain", "s_per_unit_strain",
                                                                   "steps_per_unit_strain", "solves_per_step",
                                                                   "cg_iterations_per_solve", "peak_rss_mb")}
            med[variant] = m
        for variant, m in med.items():
            ratio = med["euler"]["cpu_s_per_unit_strain"] / m["cpu_s_per_unit_strain"] if "euler" in med else None
            summary.append({"case": case, "variant": variant, **m, "euler_over_this_cpu": ratio})
            print(f"| {case} | {variant} | {m['cpu_s_per_unit_strain']:.2f} | {m['s_per_unit_strain']:.2f} | "
                  f"{m['steps_per_unit_strain']:.0f} | {m['solves_per_step']:.2f} | "
                  f"{m['cg_iterations_per_solve']:.1f} | "
                  f"{'' if ratio is None else f'{ratio:.2f}x'} | {m['peak_rss_mb']:.0f} |")
    return {"settings": {"strain": args.cost_strain, "repeats": args.repeats, "variants": args.variants,
                         "critical_load": args.critical_load}, "runs": rows, "summary": summary}


# --------------------------------------------------------------------------- LF_DEM's case
LFDEM_PARAMS = """\
/* LF_DEM's case for benchmarks/bench_ss_scheme.py: its defaults, mu 0.5, matched to rheodem's model */
integration_method = {method};
time_end = {strain}h;
friction_model = 1;
mu_static = 0.5;
mu_dynamic = 0.5;
kn = 2000r;
kt = 0.5kn;
lubrication_model = tangential;
lub_max_gap = 0.5;
lub_reduce_parameter = 1e-3;
disp_max = 1e-3;
sd_coeff = 1;
contact_relaxation_time = 0r;
contact_relaxation_time_tan = 0r;
repulsive_length = 0.05;
time_interval_output_config = 1000h;
time_interval_output_data = 1e-2h;
out_data_particle = false;
out_data_interaction = false;
origin_zero_flow = true;
out_particle_stress = "";
"""
LFDEM_SEED = "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat"


def _lfdem_once(binary: Path, conf: Path, work: Path, strain: float, rate: float, method: int) -> dict:
    """One LF_DEM run in ``work`` (fresh): wall time and its data file."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    params = work / "params_ss.txt"
    params.write_text(LFDEM_PARAMS.format(strain=strain, method=method))
    shutil.copy(conf, work / conf.name)
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_THREAD_LIMIT="1", OPENBLAS_NUM_THREADS="1")
    cmd = [str(binary), "-r", f"{rate:g}r", conf.name, params.name]
    t0 = time.perf_counter()
    with open(work / "lfdem.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak memory
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"LF_DEM failed ({proc.returncode}): see {work / 'lfdem.log'}")
    peak = usage.ru_maxrss / 1024.0
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "data_file": str(next(work.glob("data_*.dat"))),
            "peak_rss_children_mb": peak,
            "command": f"cd {work} && OMP_NUM_THREADS=1 {' '.join(cmd)}"}


def _lfdem_eta(data_file: str, discard: float) -> dict:
    import re

    import numpy as np

    names = []
    for line in Path(data_file).read_text().splitlines():
        m = re.match(r"#\s*(\d+):\s*(.*)", line)
        if m:
            names.append(m.group(2).strip())
    data = np.loadtxt(data_file, comments="#", ndmin=2)
    col = {nm: k for k, nm in enumerate(names)}
    strain = data[:, col["cumulated shear strain"] if "cumulated shear strain" in col else col["shear strain"]]
    keep = strain >= discard
    eta, err = _block(data[keep, col["viscosity"]])
    parts = {nm: float(data[keep, col[nm]].mean()) for nm in names if nm.startswith("Viscosity(")}
    # steps from its recorded dt: sum of (strain interval) / (rate dt) between the output rows
    dstrain = np.diff(np.concatenate([[0.0], strain]))
    steps = float(np.sum(dstrain / (data[:, col["shear rate"]] * data[:, col["dt"]])))
    return {"eta_r": eta, "eta_r_err": err, "strain": float(strain[-1]), "viscosity_parts": parts, "steps": steps,
            "n_samples": int(keep.sum())}


def _rheodem_lfdem_config(conf: Path, strain: float, rate: float, scheme: str | None) -> dict:
    integ = {"type": "overdamped"}
    if scheme is not None:
        integ["scheme"] = scheme
    return {"system": {"configuration": str(conf), "configuration_axes": "lfdem"},
            "flow": {"type": "steady", "shear_rate": rate / (6.0 * math.pi), "strain": strain},
            "lubrication": {"inner_cutoff": 1e-3, "outer_cutoff": 0.5},
            "contact": {"kn": 2000.0, "kt": 1000.0, "friction": 0.5},
            "repulsion": {"force": 0.5, "debye_length": 0.05, "cutoff": 0.5},
            "integrator": integ,
            "output": {"stress_samples_per_unit_strain": 100, "frames_per_unit_strain": 0,
                       "checkpoint_interval": 1e9}}


def _rheodem_lfdem_one(args) -> dict:
    """Worker: rheodem on LF_DEM's case (``--lfdem-one SCHEME``): a warm-up, the short and the full strain."""
    import numpy as np

    scheme = None if args.lfdem_one == "default" else args.lfdem_one
    conf = SHARED / LFDEM_SEED
    out = Path(args.workdir) / f"lfdem-rheodem-{args.lfdem_one}"
    walls, cpus = {}, {}
    # warm-up (loading the compiled kernels), then the short and the full run in this process
    _timed_run(_rheodem_lfdem_config(conf, 0.02, args.lfdem_rate, scheme), out / "warmup")
    for strain in (args.lfdem_short, args.lfdem_strain):
        cfg = _rheodem_lfdem_config(conf, strain, args.lfdem_rate, scheme)
        t0, c0 = time.perf_counter(), time.process_time()
        r = _timed_run(cfg, out / f"strain{strain:g}")
        walls[strain] = time.perf_counter() - t0
        cpus[strain] = time.process_time() - c0
    s = np.genfromtxt(out / f"strain{args.lfdem_strain:g}" / "stress.csv", delimiter=",", names=True)
    keep = s["strain_total"] >= args.lfdem_discard
    eta, err = _block(s["sxy"][keep] / s["rate"][keep])
    w = r["work"]
    return {"code": "rheodem", "variant": args.lfdem_one, "scheme": r["scheme"], "n_particles": r["sim"].system.n,
            "volume_fraction": r["sim"].system.phi, "strain": args.lfdem_strain, "eta_r": eta, "eta_r_err": err,
            "eta_r_minus_einstein": eta - 2.5 * r["sim"].system.phi, "wall_s": walls[args.lfdem_strain],
            "startup_s": walls[args.lfdem_short], "steps": w["steps"],
            "cg_iterations_per_solve": w["cg_iterations"] / max(w["solves"], 1.0),
            "solves_per_step": w["solves"] / max(w["steps"], 1.0),
            "s_per_unit_strain": (walls[args.lfdem_strain] - walls[args.lfdem_short]) /
                                 (args.lfdem_strain - args.lfdem_short),
            "cpu_s_per_unit_strain": (cpus[args.lfdem_strain] - cpus[args.lfdem_short]) /
                                     (args.lfdem_strain - args.lfdem_short),
            "ms_per_step": 1e3 * r["wall_s"] / max(w["steps"], 1.0),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "load_average_at_end": os.getloadavg()[0]}


def lfdem(args) -> dict:
    binary = Path(args.lfdem).resolve()
    if not binary.is_file():
        raise SystemExit(f"--part lfdem needs the LF_DEM binary (--lfdem), not found: {binary}")
    conf = SHARED / LFDEM_SEED
    rows = []
    work = Path(args.workdir)
    # alternate the codes, so that they see the same machine load
    for rep in range(max(args.lfdem_repeats, args.rheodem_repeats)):
        for method in (args.lfdem_methods if rep < args.lfdem_repeats else []):
            short = _lfdem_once(binary, conf, work / f"lfdem-m{method}-short", args.lfdem_short, args.lfdem_rate,
                                method)
            run = _lfdem_once(binary, conf, work / f"lfdem-m{method}", args.lfdem_strain, args.lfdem_rate, method)
            row = {"code": "LF_DEM", "variant": f"integration_method {method}", "repeat": rep,
                   "commit": args.lfdem_commit, "command": run["command"], "wall_s": run["wall_s"],
                   "startup_s": short["wall_s"], "peak_rss_mb": run["peak_rss_children_mb"],
                   "s_per_unit_strain": (run["wall_s"] - short["wall_s"]) / (args.lfdem_strain - args.lfdem_short),
                   "cpu_s": run["cpu_s"], "cpu_s_short": short["cpu_s"],
                   "cpu_s_per_unit_strain": (run["cpu_s"] - short["cpu_s"]) / (args.lfdem_strain - args.lfdem_short),
                   **_lfdem_eta(run["data_file"], args.lfdem_discard)}
            row["eta_r_plus_einstein"] = row["eta_r"] + 2.5 * 0.40
            rows.append(row)
            print(f"LF_DEM method {method}: {row['s_per_unit_strain']:.2f} s/strain, eta_r {row['eta_r']:.3f} ± "
                  f"{row['eta_r_err']:.3f} (+ 2.5 phi: {row['eta_r_plus_einstein']:.3f})", flush=True)
        for variant in (args.lfdem_schemes if rep < args.rheodem_repeats else []):
            cmd = [sys.executable, __file__, "--lfdem-one", variant, "--lfdem-strain", str(args.lfdem_strain),
                   "--lfdem-short", str(args.lfdem_short),
                   "--lfdem-discard", str(args.lfdem_discard), "--lfdem-rate", str(args.lfdem_rate),
                   "--workdir", str(args.workdir)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-3000:], file=sys.stderr)
                raise SystemExit(f"rheodem {variant} failed")
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            row["repeat"] = rep
            rows.append(row)
            print(f"rheodem {variant} ({row['scheme']}): {row['s_per_unit_strain']:.2f} s/strain, {row['steps']:.0f} "
                  f"steps, {row['cg_iterations_per_solve']:.1f} CG it/solve, eta_r {row['eta_r']:.3f} ± "
                  f"{row['eta_r_err']:.3f}", flush=True)
    import numpy as np

    def med(code, variant, key="s_per_unit_strain"):
        v = [r[key] for r in rows if r["code"] == code and r["variant"] == variant]
        return float(np.median(v)) if v else None

    lf = {m: med("LF_DEM", f"integration_method {m}") for m in args.lfdem_methods}
    lf_fast = min(lf.values()) if lf else None
    lfc = {m: med("LF_DEM", f"integration_method {m}", "cpu_s_per_unit_strain") for m in args.lfdem_methods}
    lf_fast_cpu = min(lfc.values()) if lfc else None
    summary = []
    print(f"\nLF_DEM's case: N = 500, phi = 0.40, -r {args.lfdem_rate:g}r, k_n 2000 F_R/a, h_out 0.5, mu_c 0.5, "
          f"strain {args.lfdem_strain:g} minus {args.lfdem_short:g}; medians of {args.lfdem_repeats} (LF_DEM) / "
          f"{args.rheodem_repeats} "
          f"(rheodem) runs, one thread")
    print("| code | variant | s/unit strain (median) | CPU s/unit strain (median) | steps to strain | CG it/solve "
          "| eta_r (rheodem convention) | LF_DEM fastest / this (wall, CPU) | peak RSS MB |")
    print("| --- " * 9 + "|")
    for key in [("LF_DEM", f"integration_method {m}") for m in args.lfdem_methods] + \
               [("rheodem", v) for v in args.lfdem_schemes]:
        rs = [r for r in rows if (r["code"], r["variant"]) == key]
        t = med(*key)
        last = rs[-1]
        eta = last["eta_r_plus_einstein"] if key[0] == "LF_DEM" else last["eta_r"]
        tc = med(*key, "cpu_s_per_unit_strain")
        ratio = lf_fast / t if lf_fast is not None else float('nan')
        ratio_cpu = lf_fast_cpu / tc if lf_fast_cpu is not None else float('nan')
        summary.append({"code": key[0], "variant": key[1], "scheme": last.get("scheme"), "s_per_unit_strain": t,
                        "cpu_s_per_unit_strain": tc, "steps": last.get("steps"),
                        "eta_r_rheodem_convention": eta, "eta_r_err": last["eta_r_err"],
                        "lfdem_fastest_over_this": ratio, "lfdem_fastest_over_this_cpu": ratio_cpu,
                        "peak_rss_mb": last["peak_rss_mb"], "wall_s_of_runs": [r["s_per_unit_strain"] for r in rs],
                        "cpu_s_of_runs": [r["cpu_s_per_unit_strain"] for r in rs]})
        print(f"| {key[0]} | {key[1]}{' (' + last['scheme'] + ')' if key[0] == 'rheodem' else ''} | {t:.2f} | "
              f"{tc:.2f} | {last.get('steps') or 0:.0f} | {last.get('cg_iterations_per_solve', float('nan')):.1f} | "
              f"{eta:.3f} ± {last['eta_r_err']:.3f} | {ratio:.1f}x, {ratio_cpu:.1f}x | {last['peak_rss_mb']:.0f} |")
    return {"settings": {"strain": args.lfdem_strain, "short_strain": args.lfdem_short, "discard": args.lfdem_discard,
                         "rate_lfdem": args.lfdem_rate,
                         "methods": args.lfdem_methods, "schemes": args.lfdem_schemes, "repeats": args.lfdem_repeats,
                         "rheodem_repeats": args.rheodem_repeats,
                         "lfdem": str(binary), "lfdem_commit": args.lfdem_commit,
                         "params": LFDEM_PARAMS.format(strain=args.lfdem_strain, method="{0|1}")},
            "runs": rows, "summary": summary}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("schemes", "cost", "lfdem"), default="schemes")
    ap.add_argument("--strain", type=float, default=3.0, help="strain of each run")
    ap.add_argument("--check-strain", type=float, default=1.0,
                    help="strain of the tighter run (0: the full --strain): it checks that the tight reference is "
                         "converged by its deviation over the first strain, where the runs still track each other")
    ap.add_argument("--discard", type=float, default=1.0, help="strain discarded as the start-up transient")
    ap.add_argument("--early", type=float, default=1.0, help="strain of the early-deviation window")
    ap.add_argument("--run-dirs", nargs="*", default=[], type=Path,
                    help="work directories of earlier calls (their runs' early series are re-read with this --early)")
    ap.add_argument("--n", type=int, default=500, help="particles (500: the paper's files; else random packings)")
    ap.add_argument("--critical-load", type=float, default=0.1, help="F_CL of the clm cases")
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--variants", nargs="*", default=["euler", "heun_events", "tight", "tighter"],
                    choices=list(VARIANTS))
    ap.add_argument("--from-dirs", nargs="*", default=[], type=Path,
                    help="work directories whose finished runs of the requested cases are read, not run again")
    ap.add_argument("--collect-only", action="store_true", help="run nothing: only --from-dirs and --merge rows")
    ap.add_argument("--partial", action="store_true",
                    help="--from-dirs also takes runs stopped part-way (statistics over the strain they reached)")
    ap.add_argument("--merge", nargs="*", default=[], type=Path,
                    help="JSON files of earlier calls whose rows join the table (this call's runs replace theirs)")
    ap.add_argument("--lfdem", default="/tmp/lfdem/LF_DEM/LF_DEM", help="lfdem: the LF_DEM binary")
    ap.add_argument("--lfdem-commit", default="unknown", help="lfdem: the LF_DEM commit built")
    ap.add_argument("--lfdem-strain", type=float, default=1.0)
    ap.add_argument("--lfdem-short", type=float, default=0.2, help="lfdem: strain of the run whose wall time is "
                    "subtracted (start-up)")
    ap.add_argument("--lfdem-discard", type=float, default=0.75)
    ap.add_argument("--lfdem-rate", type=float, default=1.0, help="lfdem: rate in LF_DEM's units (-r Xr)")
    ap.add_argument("--lfdem-methods", type=int, nargs="*", default=[0],
                    help="lfdem: LF_DEM integration_method (0 Euler, one solve per step; 1 its default "
                         "predictor-corrector, two)")
    ap.add_argument("--lfdem-schemes", nargs="*", default=["default", "euler"],
                    help="lfdem: rheodem schemes (default: what the steady-shear default resolves to)")
    ap.add_argument("--lfdem-repeats", type=int, default=1, help="lfdem: LF_DEM runs of each method")
    ap.add_argument("--rheodem-repeats", type=int, default=3, help="lfdem: rheodem runs of each scheme")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/rheodem-bench-ss"))
    ap.add_argument("--out", type=Path, default=HERE / "results" / "ss_scheme.json")
    ap.add_argument("--cost-strain", type=float, default=0.5, help="cost: strain of each timed run")
    ap.add_argument("--repeats", type=int, default=3, help="cost: runs of each variant (medians)")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "VARIANT"), help=argparse.SUPPRESS)
    ap.add_argument("--cost-one", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--cost-conf", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--lfdem-one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:  # worker: one run, JSON on stdout
        print(json.dumps(run_one(*args.one, args)))
        return
    if args.lfdem_one:
        print(json.dumps(_rheodem_lfdem_one(args)))
        return
    if args.cost_one:
        print(json.dumps(_cost_one(args)))
        return
    args.workdir.mkdir(parents=True, exist_ok=True)
    part = {"schemes": schemes, "cost": cost, "lfdem": lfdem}[args.part](args)
    doc = json.loads(args.out.read_text()) if args.out.is_file() else {"benchmark": "ss_scheme", "parts": {}}
    doc["parts"][args.part] = {"machine": os.uname().nodename, "numba_threads": os.environ["NUMBA_NUM_THREADS"],
                               "date": time.strftime("%Y-%m-%d %H:%M"), "load_average": os.getloadavg(), **part}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"\nwritten {args.out}")


if __name__ == "__main__":
    main()
