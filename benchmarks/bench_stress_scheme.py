"""Imposed shear stress with ``heun_events`` against today's Euler, and against rate control.

One case (``--n``, ``--phi``, frictional ``--mu``, repulsion ``--force``, imposed ``--sigma``
in viscous units) is run four times from the same random packing, each in its own process (so
its peak memory is its own), in this call (1 and 2 side by side, then 3 and 4):

1. imposed stress, ``scheme = "euler"`` (the scheme stress runs had before);
2. imposed stress, ``scheme = "heun_events"``;
3. imposed rate at the mean rate run 2 gave, ``heun_events``;
4. the same rate, ``euler``.

Per run: eta_r and its block-average error over the steady window (strain after
``--discard``), the mean rate (stress runs) and its error, Sigma_xy, the stress budget (contact,
hydrodynamic, repulsion shares of Sigma_xy), the contact number Z, steps per unit strain, CG
iterations per solve, CPU and wall seconds per unit strain, peak RSS; and the ratios of the
cost (CPU seconds of the run's process, one thread: the machine is shared, so wall times
depend on the load) per unit strain: stress heun_events / rate heun_events (target <= 1.5) and stress heun_events /
stress Euler. Prints a table and writes ``benchmarks/results/stress_scheme.json``.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_stress_scheme.py            # N = 250, strain 3
    NUMBA_NUM_THREADS=1 python benchmarks/bench_stress_scheme.py --n 100 --strain 2 --quick
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]


def _raw(args, scheme: str, rate: float | None) -> dict:
    flow = ({"type": "steady", "shear_rate": rate, "strain": args.strain} if rate is not None
            else {"type": "stress", "shear_stress": args.sigma, "strain": args.strain})
    return {"system": {"n_particles": args.n, "volume_fraction": args.phi, "size_ratio": 1.4, "seed": args.seed},
            "flow": flow, "contact": {"friction": args.mu}, "repulsion": {"force": args.force},
            "integrator": {"scheme": scheme},
            "output": {"stress_samples_per_unit_strain": 50, "frames_per_unit_strain": 1.0,
                       "checkpoint_interval": 1e9}}


def _child(spec: dict) -> dict:
    """One run (in a fresh process): the numbers of the table."""
    import resource

    from rheodem.analysis.summary import analyze_run
    from rheodem.config import resolve_config
    from rheodem.simulation import Simulation

    out = Path(spec["out"])
    cfg = resolve_config(spec["raw"])
    sim = Simulation(cfg, out, quiet=True)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    sim.run()
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    a = analyze_run(out, discard_strain=spec["discard"], max_frames=20).to_dict()
    meta = json.loads((out / "run.json").read_text())["integrator"]
    strain = spec["raw"]["flow"]["strain"]
    budget = a.get("budget") or {}
    rate = a.get("rate", spec["raw"]["flow"].get("shear_rate"))
    return {"eta_r": a["eta_r"], "eta_r_err": a["eta_r_err"], "rate": rate, "rate_err": a.get("rate_err", 0.0),
            "shear_stress": a.get("shear_stress") or a["eta_r"] * rate, "budget": budget, "contact_number": a["contact_number"],
            "steady": a["steady"], "strain": strain, "steps_per_strain": meta["steps"] / strain,
            "solves_per_step": meta["solves_per_step"], "cg_iterations_per_solve": meta["cg_iterations_per_solve"],
            "rejected_steps": meta.get("rejected_steps", 0), "coulomb_resolves": meta["coulomb_resolves"],
            "max_landing_step_mismatch": meta.get("max_landing_step_mismatch"),
            "wall_s": wall, "wall_s_per_strain": wall / strain, "cpu_s": cpu, "s_per_strain": cpu / strain,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def _start(args, name: str, scheme: str, rate: float | None):
    spec = {"raw": _raw(args, scheme, rate), "out": str(Path(args.out) / name), "discard": args.discard}
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, __file__, "--child", json.dumps(spec)], env=env,
                            stdout=subprocess.PIPE, text=True)
    return proc, (name, scheme, rate)


def _finish(args, job) -> dict:
    proc, (name, scheme, rate) = job
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"{name} failed")
    row = json.loads(out.strip().splitlines()[-1])
    row.update(case=name, scheme=scheme, control="rate" if rate is not None else "stress",
               imposed_rate=rate, imposed_stress=None if rate is not None else args.sigma)
    print(f"  {name}: {row['s_per_strain']:.1f} CPU s/strain ({row['wall_s_per_strain']:.1f} wall), "
          f"eta_r {row['eta_r']:.3f} ± {row['eta_r_err']:.3f}", flush=True)
    return row


def _pair(args, a, b) -> list[dict]:
    """Two runs side by side (two processes: the machine's two cores)."""
    ja, jb = _start(args, *a), _start(args, *b)
    return [_finish(args, ja), _finish(args, jb)]


def _budget_text(b: dict) -> str:
    """The shares of Sigma_xy: Stokes, lubrication, contact (normal + tangential), repulsion."""
    if not b:
        return "-"
    c = b.get("contact_normal", 0.0) + b.get("contact_tangential", 0.0)
    return (f"S {b.get('stokes', 0.0):.2f} L {b.get('lubrication', 0.0):.2f} C {c:.2f} "
            f"R {b.get('repulsion', 0.0):.3f}")


def _table(args, rows: list[dict], ratios: dict, agreement: dict) -> None:
    print("\n| case | eta_r | rate | Sigma_xy | budget | Z | steps/strain | solves/step | CG it/solve | "
          "CPU s/strain | wall s/strain | peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rate_txt = f"{r['rate']:.5f} ± {r['rate_err']:.5f}" if r["control"] == "stress" else f"{r['rate']:.5f} (imposed)"
        print(f"| {r['case']} | {r['eta_r']:.3f} ± {r['eta_r_err']:.3f} | {rate_txt} | {r['shear_stress']:.4f} | "
              f"{_budget_text(r['budget'])} | {r['contact_number']:.2f} | {r['steps_per_strain']:.0f} | "
              f"{r['solves_per_step']:.2f} | {r['cg_iterations_per_solve']:.2f} | {r['s_per_strain']:.1f} | "
              f"{r['wall_s_per_strain']:.1f} | {r['peak_rss_mb']:.0f} |")
    print(f"\nN = {args.n}, phi = {args.phi}, strain {args.strain}")
    for k, v in ratios.items():
        print(f"{k}: {v:.2f}")
    print(f"eta_r (stress) heun_events - euler: {agreement['eta_r_heun_events_minus_euler']:+.3f} (combined error "
          f"{agreement['combined_err']:.3f}); rate: {agreement['rate_heun_events_minus_euler']:+.5f} (combined "
          f"error {agreement['rate_combined_err']:.5f})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=250)
    p.add_argument("--phi", type=float, default=0.40)
    p.add_argument("--mu", type=float, default=0.5)
    p.add_argument("--force", type=float, default=0.001, help="repulsion F_r")
    p.add_argument("--sigma", type=float, default=0.05, help="imposed Sigma_xy [mu_f / time]")
    p.add_argument("--strain", type=float, default=3.0)
    p.add_argument("--discard", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="/tmp/bench_stress_scheme")
    p.add_argument("--quick", action="store_true", help="do not write the results file")
    p.add_argument("--table", action="store_true", help="print the table of the saved results file only")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child is not None:
        print(json.dumps(_child(json.loads(args.child))))
        return
    if args.table:
        d = json.loads((ROOT / "benchmarks" / "results" / "stress_scheme.json").read_text())
        _table(argparse.Namespace(**d["settings"]), d["rows"], d["ratios"], d["agreement"])
        return
    print(f"N = {args.n}, phi = {args.phi}, mu_c = {args.mu}, F_r = {args.force}, sigma = {args.sigma}, "
          f"strain {args.strain} (discard {args.discard})", flush=True)
    rows = _pair(args, ("stress_euler", "euler", None), ("stress_heun_events", "heun_events", None))
    rate = rows[1]["rate"]
    rows += _pair(args, ("rate_heun_events", "heun_events", rate), ("rate_euler", "euler", rate))
    by = {r["case"]: r for r in rows}
    se, sh, rh, re_ = by["stress_euler"], by["stress_heun_events"], by["rate_heun_events"], by["rate_euler"]
    ratios = {"stress_heun_events_over_rate_heun_events": sh["s_per_strain"] / rh["s_per_strain"],
              "stress_heun_events_over_stress_euler": sh["s_per_strain"] / se["s_per_strain"],
              "stress_euler_over_rate_euler": se["s_per_strain"] / re_["s_per_strain"],
              "stress_euler_over_rate_heun_events": se["s_per_strain"] / rh["s_per_strain"],
              "wall_stress_heun_events_over_rate_heun_events": sh["wall_s_per_strain"] / rh["wall_s_per_strain"],
              "wall_stress_heun_events_over_stress_euler": sh["wall_s_per_strain"] / se["wall_s_per_strain"]}
    d_eta = sh["eta_r"] - se["eta_r"]
    e_eta = math.hypot(sh["eta_r_err"], se["eta_r_err"])
    d_rate = sh["rate"] - se["rate"]
    e_rate = math.hypot(sh["rate_err"], se["rate_err"])
    agreement = {"eta_r_heun_events_minus_euler": d_eta, "combined_err": e_eta,
                 "rate_heun_events_minus_euler": d_rate, "rate_combined_err": e_rate,
                 "eta_r_stress_minus_rate_heun_events": sh["eta_r"] - rh["eta_r"],
                 "combined_err_vs_rate": math.hypot(sh["eta_r_err"], rh["eta_r_err"])}
    _table(args, rows, ratios, agreement)
    if not args.quick:
        res = {"benchmark": "stress_scheme", "settings": {k: v for k, v in vars(args).items() if k != "child"},
               "rows": rows, "ratios": ratios, "agreement": agreement,
               "note": "one call; the two stress runs side by side, then the two rate runs; costs are the "
                       "runs' CPU seconds (user + sys, one thread), the ratios of those (wall times too, "
                       "noisy on a shared machine)"}
        path = ROOT / "benchmarks" / "results" / "stress_scheme.json"
        path.write_text(json.dumps(res, indent=1, default=float) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
