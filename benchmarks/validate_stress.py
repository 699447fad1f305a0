"""Validation of imposed shear stress and shear reversal.

Three parts (``--part``, default all):

- ``rate-vs-stress``: a frictional suspension at phi = 0.50 (N = 500 bidisperse 1.4, the
  paper's seed configuration, mu_c = 1) without critical load and with the critical-load
  model (F_CL > 0, in the shear-thickening range): a rate-controlled run at gamma_dot
  measures eta_r and Sigma_xy; a stress-controlled run from the same configuration at that
  Sigma_xy must give the same eta_r within the combined block errors (and a mean rate
  sigma / eta_r equal to gamma_dot within its error).
- ``lfdem``: one stress-controlled case against LF_DEM itself (built from its public
  repository into a scratch folder, ``--lfdem PATH`` to the binary; never part of rheodem):
  LF_DEM's own check configuration (N = 200, phi = 0.45, bidisperse 1.4) with repulsion
  (F_R, Debye length 0.05 a), mu_c = 1, k_n = 10^4 F_R/a, sigma = 5 F_R/a^2 (``-s 5r``), with
  an LF_DEM parameter file chosen to match rheodem's model: full Stokes drag
  (``sd_coeff = 1``), lubrication to a reduced gap of 0.5 regularised at 1e-3
  (rheodem ``outer_cutoff = 0.5``, ``inner_cutoff = 1e-3``), in-contact resistance equal to
  lubrication at contact (``contact_relaxation_time = 0``: LF_DEM then takes 1/eps, as
  rheodem keeps lubrication at h_in), Euler steps with ``disp_max = 1e-3`` (rheodem
  ``max_displacement``). Units: LF_DEM's repulsion is F_R exp(-h/lambda) a_i a_j/(a_i + a_j),
  rheodem's F_r exp(-kappa h) 2 a_i a_j/(a_i + a_j), so F_r = F_R / 2. LF_DEM's stress is
  2 mu E + particles (no Einstein term, ``Stress.cpp``: ``2*E_infinity/(6*M_PI)`` in its
  units), rheodem's 2 mu E (1 + 2.5 phi) + particles (MODEL.md): the same particle dynamics
  under stress control need sigma_rheodem = sigma_LFDEM + 2.5 phi <gamma_dot>, and then
  eta_r(rheodem) = eta_r(LF_DEM) + 2.5 phi. LF_DEM's units: force F_R, length a and
  6 pi mu a = 1, so its time unit is 6 pi mu a^2 / F_R and mu = 1/(6 pi); ``-s 5r`` sets the
  internal target to 5 / (6 pi) (``SimulationInit.cpp``: ``target_stress_input/6/M_PI``), i.e.
  sigma = (5 / 6 pi) F_R / a^2, and the rate it reports is gamma_dot 6 pi mu a^2 / F_R: in
  rheodem's code units (mu = a = F_R = 1) sigma = 5 / (6 pi) and gamma_dot = rate(LF_DEM) /
  (6 pi); viscosities compare directly. Both runs are timed (wall seconds per unit
  strain, one thread: NUMBA_NUM_THREADS=1, OMP_THREAD_LIMIT=1 for CHOLMOD's OpenMP).
- ``reversal``: a frictional suspension at phi = 0.50 (N = 500, mu_c = 0.5, weak
  repulsion) sheared at gamma_dot = 0.01, then reversed several times (a ``sequence`` flow,
  each segment a strain of 4): eta_r against the strain since each reversal, averaged over
  the reversals, against the shape of the experiments and simulations (Gadala-Maria &
  Acrivos 1980; Blanc, Peters & Lemaire 2011; Ness & Sun 2016; Peters et al. 2016): a sudden
  drop at the reversal, a minimum at a small strain, and a recovery to the steady value over
  a strain of order one, with the contact stress rebuilding more slowly than the
  hydrodynamic one.

Prints a table per part and writes ``benchmarks/results/validation_stress.json``.

    python benchmarks/validate_stress.py --part rate-vs-stress --strain 20
    python benchmarks/validate_stress.py --part lfdem --lfdem /tmp/lfdem/LF_DEM/LF_DEM
    python benchmarks/validate_stress.py --part reversal
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
SEED_050 = "D3N500VF0.5Bidi1.4_0.5Cubic_1_.dat"


REUSE = False  # --reuse: keep finished runs of the same configuration


def _same_config(a: dict, b: dict) -> bool:
    return json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)


def _run(cfg: dict, out: Path) -> tuple[dict, float]:
    """Run a resolved configuration into ``out`` (fresh; with ``--reuse`` a finished run of the
    same configuration there is kept, its wall time from run.json); returns ({}, wall s)."""
    from datetime import datetime

    from rheodem.simulation import Simulation

    meta = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else {}
    if REUSE and meta.get("status") == "finished" and _same_config(meta["config"], json.loads(json.dumps(cfg))):
        print(f"reusing the finished run in {out}")
        return {}, (datetime.fromisoformat(meta["finished"]) - datetime.fromisoformat(meta["started"])).total_seconds()
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    Simulation(cfg, out, quiet=True).run()
    return {}, time.perf_counter() - t0


def _analysis(out: Path, discard: float) -> dict:
    from rheodem.analysis.summary import analyze_run

    return analyze_run(out, discard_strain=discard, max_frames=1).to_dict()


# --------------------------------------------------------------------------- part (a)
def rate_vs_stress(args) -> list[dict]:
    from rheodem.config import resolve_config

    shared = Path(args.shared)
    system = ({"configuration": str(shared / SEED_050), "configuration_axes": "hlgd"} if (shared / SEED_050).is_file() and not args.random
              else {"n_particles": 500, "volume_fraction": 0.50, "size_ratio": 1.4, "seed": 1})
    rate = 0.01
    rows = []
    for name, f_cl in (("frictional, F_CL = 0", 0.0), ("CLM, F_CL > 0", args.critical_load)):
        base = {"system": dict(system), "contact": {"friction": 1.0, "critical_load": f_cl},
                "output": {"stress_samples_per_unit_strain": 50, "frames_per_unit_strain": 0.5,
                           "checkpoint_interval": 1e9}}
        tag = "clm" if f_cl > 0 else "fric"
        rcfg = resolve_config({**base, "flow": {"type": "steady", "shear_rate": rate, "strain": args.strain}})
        _, wall_r = _run(rcfg, Path(args.out) / f"rate_{tag}")
        a = _analysis(Path(args.out) / f"rate_{tag}", args.discard)
        sigma = a["eta_r"] * rate
        scfg = resolve_config({**base, "flow": {"type": "stress", "shear_stress": sigma, "strain": args.strain}})
        _, wall_s = _run(scfg, Path(args.out) / f"stress_{tag}")
        b = _analysis(Path(args.out) / f"stress_{tag}", args.discard)
        err = math.hypot(a["eta_r_err"], b["eta_r_err"])
        rows.append({
            "case": name, "phi": a["volume_fraction"], "n_particles": a["n_particles"], "friction": 1.0,
            "critical_load": f_cl, "friction_scaled_rate": 6 * math.pi * rate / f_cl if f_cl > 0 else None,
            "strain": args.strain, "discard_strain": args.discard,
            "rate_imposed": rate, "eta_r_rate": a["eta_r"], "eta_r_rate_err": a["eta_r_err"],
            "sigma_imposed": sigma, "eta_r_stress": b["eta_r"], "eta_r_stress_err": b["eta_r_err"],
            "rate_measured": b["rate"], "rate_measured_err": b["rate_err"],
            "difference": b["eta_r"] - a["eta_r"], "combined_err": err,
            "within_2_sigma": abs(b["eta_r"] - a["eta_r"]) <= 2 * err,
            "s_per_unit_strain_rate": wall_r / args.strain, "s_per_unit_strain_stress": wall_s / args.strain,
            "steady_rate": a["steady"], "steady_stress": b["steady"],
        })
    print(f"\n(a) rate vs stress control, phi = {rows[0]['phi']:.3f}, N = {rows[0]['n_particles']}, mu_c = 1, "
          f"strain {args.strain:g} (discard {args.discard:g})")
    print(f"{'case':<22} {'eta_r (rate)':>16} {'sigma':>9} {'eta_r (stress)':>16} {'rate meas.':>18} "
          f"{'diff/err':>8} {'s/strain r, s':>14}")
    for r in rows:
        print(f"{r['case']:<22} {r['eta_r_rate']:>9.3f} ± {r['eta_r_rate_err']:<5.3f} {r['sigma_imposed']:>9.4f} "
              f"{r['eta_r_stress']:>9.3f} ± {r['eta_r_stress_err']:<5.3f} {r['rate_measured']:>10.5f} ± "
              f"{r['rate_measured_err']:<6.5f} {r['difference'] / r['combined_err']:>8.2f} "
              f"{r['s_per_unit_strain_rate']:>6.1f}, {r['s_per_unit_strain_stress']:<6.1f}")
    return rows


# --------------------------------------------------------------------------- part (b)
LFDEM_PARAMS = """\
/* LF_DEM parameters matched to rheodem's model (benchmarks/validate_stress.py) */
fixed_dt = false;
disp_max = 1e-3;
integration_method = {method};
time_end = {strain}h;
friction_model = 1;
mu_static = 1;
mu_dynamic = 1;
kn = 10000r;
kt = 0.5kn;
lubrication_model = tangential;
lub_max_gap = 0.5;
lub_reduce_parameter = 1e-3;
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


def _lfdem_columns(path: Path) -> tuple[list[str], "object"]:
    import numpy as np

    names = []
    for line in path.read_text().splitlines():
        m = re.match(r"#\s*(\d+):\s*(.*)", line)
        if m:
            names.append(m.group(2).strip())
    data = np.loadtxt(path, comments="#", ndmin=2)
    return names, data


def _lfdem_run(binary: Path, conf: Path, work: Path, strain: float, sigma: float, method: int,
               reuse: bool = False) -> dict:
    """Run LF_DEM in ``work`` (fresh); with ``reuse``, take a finished run of the same command and
    parameters found there (its record ``run_record.json``) instead of running it again."""
    record = work / "run_record.json"
    params_text = LFDEM_PARAMS.format(strain=strain, method=method)
    if reuse and record.is_file():
        rec = json.loads(record.read_text())
        if rec.get("params") == params_text and rec.get("sigma") == sigma and Path(rec["data_file"]).is_file():
            print(f"reusing the LF_DEM run in {work} (wall {rec['wall_s']:.1f} s)")
            return rec
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    params = work / "params_rheodem_match.txt"
    params.write_text(LFDEM_PARAMS.format(strain=strain, method=method))
    shutil.copy(conf, work / conf.name)
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_THREAD_LIMIT="1", OPENBLAS_NUM_THREADS="1")
    cmd = [str(binary), "-f", "-s", f"{sigma:g}r", conf.name, params.name]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    (work / "lfdem.log").write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        raise RuntimeError(f"LF_DEM failed ({proc.returncode}): see {work / 'lfdem.log'}")
    data_file = next(work.glob("data_*.dat"))
    rec = {"command": f"cd {work} && OMP_NUM_THREADS=1 OMP_THREAD_LIMIT=1 {' '.join(cmd)}", "wall_s": wall,
           "data_file": str(data_file), "params": params_text, "sigma": sigma}
    record.write_text(json.dumps(rec, indent=1) + "\n")
    return rec


def lfdem(args) -> list[dict]:

    from rheodem.analysis.statistics import block_average
    from rheodem.config import resolve_config

    binary = Path(args.lfdem).resolve()
    src = binary.parent
    conf = src / "check" / "confs" / "D3N200VF0.45Bidi1.4_0.5Cubic_1.dat"
    commit = args.lfdem_commit
    sigma_lf = 5.0
    work = Path(args.out) / "lfdem"
    rows = []
    # a short run first: start-up (reading, factorisation set-up) to subtract from the timing
    short = _lfdem_run(binary, conf, Path(args.out) / "lfdem_short", 0.2, sigma_lf, args.lfdem_method,
                       args.lfdem_reuse)
    run = _lfdem_run(binary, conf, work, args.lfdem_strain, sigma_lf, args.lfdem_method, args.lfdem_reuse)
    names, data = _lfdem_columns(Path(run["data_file"]))
    col = {n: k for k, n in enumerate(names)}
    strain = data[:, col["cumulated shear strain"] if "cumulated shear strain" in col else col["shear strain"]]
    eta = data[:, col["viscosity"]]
    rate = data[:, col["shear rate"]]
    keep = strain >= args.lfdem_discard
    ba = block_average(eta[keep])
    rb = block_average(rate[keep])
    phi = 0.45
    wall_lf = (run["wall_s"] - short["wall_s"]) / (args.lfdem_strain - 0.2)
    lf = {"code": "LF_DEM", "commit": commit, "command": run["command"], "sigma": sigma_lf,
          "eta_r": float(ba.mean), "eta_r_err": float(ba.err), "rate": float(rb.mean), "rate_err": float(rb.err),
          "eta_r_plus_einstein": float(ba.mean) + 2.5 * phi, "strain": args.lfdem_strain,
          "discard_strain": args.lfdem_discard, "wall_s": run["wall_s"], "startup_s": short["wall_s"],
          "s_per_unit_strain": wall_lf, "n_samples": int(keep.sum()),
          "viscosity_parts": {n: float(data[keep, col[n]].mean()) for n in names if n.startswith("Viscosity(")}}
    rows.append(lf)
    # rheodem on the same configuration, matched parameters
    # LF_DEM's units -> rheodem's code units (mu = a = F_R = 1): stress and rate / (6 pi)
    unit = 6.0 * math.pi
    lf["sigma_code_units"] = sigma_lf / unit
    lf["rate_code_units"] = lf["rate"] / unit
    lf["rate_code_units_err"] = lf["rate_err"] / unit
    for label, sig in (("rheodem, sigma + 2.5 phi <rate>", (sigma_lf + 2.5 * phi * lf["rate"]) / unit),
                       ("rheodem, same sigma", sigma_lf / unit)):
        raw = {
            "system": {"configuration": str(conf), "configuration_axes": "lfdem"},
            "flow": {"type": "stress", "shear_stress": sig, "strain": args.lfdem_strain},
            "lubrication": {"inner_cutoff": 1e-3, "outer_cutoff": 0.5},
            "contact": {"kn": 1e4, "kt": 5e3, "friction": 1.0},
            "repulsion": {"force": 0.5, "debye_length": 0.05, "cutoff": 0.5},
            "integrator": {"type": "overdamped", "scheme": "euler", "max_displacement": 1e-3},
            "output": {"stress_samples_per_unit_strain": 100, "frames_per_unit_strain": 0.1,
                       "checkpoint_interval": 1e9}}
        cfg = resolve_config(raw)
        tag = "corrected" if "2.5" in label else "same"
        _, wall_short = _run(resolve_config({**raw, "flow": {**raw["flow"], "strain": 0.2}}),
                             Path(args.out) / f"rheodem_lfdem_short_{tag}")
        _, wall = _run(cfg, Path(args.out) / f"rheodem_lfdem_{tag}")
        d = _analysis(Path(args.out) / f"rheodem_lfdem_{tag}", args.lfdem_discard)
        meta = json.loads((Path(args.out) / f"rheodem_lfdem_{tag}" / "run.json").read_text())
        rows.append({"code": label, "sigma": sig, "eta_r": d["eta_r"], "eta_r_err": d["eta_r_err"],
                     "eta_r_minus_einstein": d["eta_r"] - 2.5 * phi, "rate": d["rate"], "rate_err": d["rate_err"],
                     "strain": args.lfdem_strain, "discard_strain": args.lfdem_discard, "wall_s": wall,
                     "startup_s": wall_short, "s_per_unit_strain": (wall - wall_short) / (args.lfdem_strain - 0.2),
                     "steps": meta["integrator"]["steps"], "solves": meta["integrator"]["solves"],
                     "budget_values": {k: v["value"] for k, v in d["budget_values"].items()},
                     "command": f"rheodem run (config: see run.json in {Path(args.out) / f'rheodem_lfdem_{tag}'})"})
    c = rows[1]
    comb = math.hypot(c["eta_r_err"], lf["eta_r_err"])
    summary = {"eta_r_rheodem_corrected": c["eta_r"], "eta_r_lfdem_plus_einstein": lf["eta_r_plus_einstein"],
               "difference": c["eta_r"] - lf["eta_r_plus_einstein"], "combined_err": comb,
               "within_2_sigma": abs(c["eta_r"] - lf["eta_r_plus_einstein"]) <= 2 * comb,
               "rate_difference_code_units": c["rate"] - lf["rate_code_units"],
               "rate_combined_err_code_units": math.hypot(c["rate_err"] or 0.0, lf["rate_code_units_err"])}
    rows.append({"code": "comparison", **summary})
    print(f"\n(b) against LF_DEM {commit[:10]}: N = 200, phi = 0.45, repulsion + mu_c = 1, sigma = 5 F_R/a^2, "
          f"strain {args.lfdem_strain:g} (discard {args.lfdem_discard:g})")
    print(f"{'code':<34} {'sigma':>8} {'eta_r':>16} {'eta_r (LF_DEM conv.)':>21} {'rate':>18} {'s/strain':>9}")
    print(f"{'LF_DEM':<34} {lf['sigma']:>8.4f} {lf['eta_r']:>9.3f} ± {lf['eta_r_err']:<5.3f} {lf['eta_r']:>14.3f}"
          f"{'':>7} {lf['rate']:>9.5f} ± {lf['rate_err']:<6.5f} {lf['s_per_unit_strain']:>9.2f}")
    for r in rows[1:3]:
        print(f"{r['code']:<34} {r['sigma']:>8.4f} {r['eta_r']:>9.3f} ± {r['eta_r_err']:<5.3f} "
              f"{r['eta_r_minus_einstein']:>14.3f}{'':>7} {r['rate']:>9.5f} ± {r['rate_err']:<6.5f} "
              f"{r['s_per_unit_strain']:>9.2f}")
    print(f"eta_r: rheodem {c['eta_r']:.3f} vs LF_DEM + 2.5 phi {lf['eta_r_plus_einstein']:.3f}: difference "
          f"{summary['difference']:+.3f}, combined error {comb:.3f}; rate (code units): rheodem {c['rate']:.5f} vs "
          f"LF_DEM {lf['rate_code_units']:.5f} ± {lf['rate_code_units_err']:.5f}")
    return rows


# --------------------------------------------------------------------------- part (c)
def reversal(args) -> list[dict]:
    import numpy as np

    from rheodem.analysis.protocol import SegmentStatistics
    from rheodem.analysis.rundir import RunDir
    from rheodem.config import resolve_config

    shared = Path(args.shared)
    system = ({"configuration": str(shared / SEED_050), "configuration_axes": "hlgd"} if (shared / SEED_050).is_file() and not args.random
              else {"n_particles": 500, "volume_fraction": 0.50, "size_ratio": 1.4, "seed": 1})
    rate, seg_strain = 0.01, args.reversal_strain
    segs = [{"shear_rate": rate if k % 2 == 0 else -rate, "strain": seg_strain * (1.5 if k == 0 else 1.0),
             "label": "forward" if k % 2 == 0 else "reversed"} for k in range(args.reversals + 1)]
    cfg = resolve_config({"system": system, "flow": {"type": "sequence", "segments": segs},
                          "contact": {"friction": 0.5}, "repulsion": {"sr": 0.05},
                          "output": {"stress_samples_per_unit_strain": 200, "frames_per_unit_strain": 0.25,
                                     "checkpoint_interval": 1e9}})
    out = Path(args.out) / "reversal"
    _, wall = _run(cfg, out)
    run = RunDir(out)
    stress = run.budget_stress()
    stats = SegmentStatistics(run.segment_meta).compute(stress)
    res = stats.results
    grid = np.linspace(0.0, seg_strain, int(round(seg_strain * 200)) + 1)
    curves, parts = [], {"contact": [], "hydro": []}
    seg_col = np.asarray(stress["segment"])
    for r in res[1:]:
        sel = seg_col == r.index
        x = stress["strain_total"][sel] - r.strain_total0
        rr = stress["rate"][sel]
        curves.append(np.interp(grid, x, stress["sxy"][sel] / rr))
        contact = (stress["sxy_contact_normal"][sel] + stress["sxy_contact_tangential"][sel]) / rr
        hydro = (stress["sxy_lubrication"][sel] + stress["sxy_stokes"][sel]) / rr
        parts["contact"].append(np.interp(grid, x, contact))
        parts["hydro"].append(np.interp(grid, x, hydro))
    eta = np.mean(curves, axis=0)
    eta_err = np.std(curves, axis=0, ddof=1) / math.sqrt(len(curves)) if len(curves) > 1 else np.zeros_like(eta)
    contact = np.mean(parts["contact"], axis=0)
    hydro = np.mean(parts["hydro"], axis=0)
    steady = float(np.mean(eta[grid >= 0.6 * seg_strain]))
    # the first solve after the reversal still carries the forward contact springs (their stress
    # over the reversed rate is negative); the transient's minimum is taken once they have
    # unloaded (contact part >= 0 again), the instantaneous value is reported apart
    unloaded = np.nonzero(contact >= 0.0)[0]
    k_unload = int(unloaded[0]) if unloaded.size else 0
    k_min = k_unload + int(np.argmin(eta[k_unload:]))
    rec = {}
    for frac in (0.5, 0.9):
        lev = eta[k_min] + frac * (steady - eta[k_min])
        above = np.nonzero((np.arange(eta.size) > k_min) & (eta >= lev))[0]
        rec[frac] = float(grid[above[0]]) if above.size else None
    forward = res[0]
    k_c = int(np.argmin(contact))
    row = {"case": "reversal, phi = 0.50, mu_c = 0.5, Sr_repl = 0.05", "phi": run.volume_fraction,
           "n_particles": run.n_particles, "reversals": len(curves), "strain_per_segment": seg_strain,
           "eta_steady_forward": forward.eta_r, "eta_steady_forward_err": forward.eta_r_err,
           "eta_just_after": float(eta[0]), "eta_at_0.01": float(np.interp(0.01, grid, eta)),
           "strain_springs_unloaded": float(grid[k_unload]),
           "eta_min": float(eta[k_min]), "strain_min": float(grid[k_min]),
           "eta_min_over_steady": float(eta[k_min] / steady), "eta_steady_after": steady,
           "recovery_strain_50": rec[0.5], "recovery_strain_90": rec[0.9],
           "contact_steady": float(np.mean(contact[grid >= 0.6 * seg_strain])),
           "contact_min": float(contact[k_c]), "strain_contact_min": float(grid[k_c]),
           "hydro_just_after": float(hydro[0]), "hydro_steady": float(np.mean(hydro[grid >= 0.6 * seg_strain])),
           "wall_s": wall,
           "curve": {"strain": grid[::5].tolist(), "eta": eta[::5].tolist(), "eta_err": eta_err[::5].tolist(),
                     "contact": contact[::5].tolist(), "hydro": hydro[::5].tolist()},
           "literature_shape": "sudden drop at the reversal, minimum at a small strain, recovery over a strain "
                               "of order one (Gadala-Maria & Acrivos 1980; Blanc et al. 2011; Ness & Sun 2016)"}
    shape_ok = (row["eta_min"] < 0.8 * steady and row["strain_min"] < 0.5 and rec[0.9] is not None
                and 0.05 < rec[0.9] < 3.0)
    row["shape_as_literature"] = bool(shape_ok)
    print(f"\n(c) shear reversal, phi = {row['phi']:.3f}, N = {row['n_particles']}, mu_c = 0.5, "
          f"{len(curves)} reversals averaged, gamma_dot = {rate}")
    print(f"  eta_r steady before: {forward.eta_r:.2f} ± {forward.eta_r_err:.2f}; just after the reversal "
          f"{eta[0]:.2f} (forward springs still loaded; unloaded by strain {grid[k_unload]:.3f}), at strain 0.01 "
          f"{row['eta_at_0.01']:.2f}; minimum {eta[k_min]:.2f} "
          f"({100 * row['eta_min_over_steady']:.0f} % of steady) at strain {grid[k_min]:.3f}")
    print(f"  recovered 50 % / 90 % of the way back at strain {rec[0.5]} / {rec[0.9]}; steady after "
          f"{steady:.2f}; contact part: {contact[0]:.2f} -> min {contact[k_c]:.2f} at {grid[k_c]:.3f} -> "
          f"{row['contact_steady']:.2f}; hydrodynamic part {hydro[0]:.2f} -> {row['hydro_steady']:.2f}")
    print("  strain  eta_r   ± err   contact  hydro")
    for g in (0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0):
        if g <= seg_strain:
            print(f"  {g:6.3f} {np.interp(g, grid, eta):7.2f} {np.interp(g, grid, eta_err):6.2f} "
                  f"{np.interp(g, grid, contact):8.2f} {np.interp(g, grid, hydro):6.2f}")
    print(f"  shape as in the literature: {shape_ok}")
    return [row]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("all", "rate-vs-stress", "lfdem", "reversal"), default="all")
    ap.add_argument("--strain", type=float, default=20.0, help="(a): strain of each run")
    ap.add_argument("--discard", type=float, default=3.0, help="(a): strain discarded as transient")
    ap.add_argument("--critical-load", type=float, default=0.1,
                    help="(a): F_CL of the critical-load case (6 pi gamma_dot / F_CL = 1.9 at 0.1)")
    ap.add_argument("--random", action="store_true", help="random packings instead of the paper's seed")
    ap.add_argument("--lfdem", default="/tmp/lfdem/LF_DEM/LF_DEM", help="(b): the LF_DEM binary")
    ap.add_argument("--lfdem-commit", default="unknown", help="(b): the LF_DEM commit built")
    ap.add_argument("--lfdem-strain", type=float, default=20.0)
    ap.add_argument("--lfdem-discard", type=float, default=2.0)
    ap.add_argument("--lfdem-reuse", action="store_true",
                    help="(b): reuse finished LF_DEM runs of the same parameters in --out (their wall times too)")
    ap.add_argument("--lfdem-method", type=int, default=0, help="(b): LF_DEM integration_method (0 Euler)")
    ap.add_argument("--reuse", action="store_true",
                    help="keep finished rheodem runs of the same configuration found in --out (and their wall times)")
    ap.add_argument("--reversals", type=int, default=4, help="(c): number of reversals averaged")
    ap.add_argument("--reversal-strain", type=float, default=4.0, help="(c): strain of each segment")
    ap.add_argument("--out", default="/tmp/rheodem-validate-stress")
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "configurations"))
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "validation_stress.json"))
    args = ap.parse_args()
    global REUSE
    REUSE = args.reuse
    Path(args.out).mkdir(parents=True, exist_ok=True)
    path = Path(args.json)
    ok = True
    parts = ("rate-vs-stress", "lfdem", "reversal") if args.part == "all" else (args.part,)
    for part in parts:
        rows = {"rate-vs-stress": rate_vs_stress, "lfdem": lfdem, "reversal": reversal}[part](args)
        if part == "rate-vs-stress":
            ok &= all(r["within_2_sigma"] for r in rows)
        elif part == "lfdem":
            ok &= bool(rows[-1]["within_2_sigma"])
        else:
            ok &= rows[0]["shape_as_literature"]
        # read, update, write per part (parts may run as separate processes into one file)
        doc = json.loads(path.read_text()) if path.is_file() else {"benchmark": "validation_stress", "results": {}}
        doc["results"][part] = {"settings": {k: v for k, v in vars(args).items() if k not in ("json",)},
                                "rows": rows}
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    print(f"wrote {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
