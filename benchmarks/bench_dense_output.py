"""Steps freed from the sampling grid: heun_events with dense output against exact sample times.

``[output] sample_times = "exact"`` lands a step on every stress sample (100 per cycle);
``"interpolated"`` lands steps only on cycle starts (and frames, the end), writes the rows
between two solves by linear interpolation and gives each row the exact integrals of
Sxy cos / sin over every step, from which eta' and eta'' per cycle follow.

Part A, accuracy (the case of the cycle-speed accuracy study): a random packing, N = 500,
phi = 0.40, radius ratio 1.4, seed 1, gamma0 = 0.1, omega = 0.1, mu_c = 0.5, Debye length
0.05, Sr_repl = 1e-3, cycles 1-4. Reference: the Heun scheme with max_displacement and
gap_fraction at ``--ref-fraction`` of their defaults (1/8: the finest reference that covered
cycles 1-4), CG 1e-10, 2 000 exact sample times per cycle (the trapezoid on 100 samples is
itself off by up to ~1e-4 in eta': the stress has kinks at every contact and cutoff event).
Reported per cycle: |eta' - eta'_ref| / eta'_ref and |eta'' - eta''_ref| for heun_events with
exact samples (100 and 2 000 per cycle: today's per-cycle values, and today's trajectory
integrated finely) and with interpolated samples (100 per cycle), the reference's own values,
steps per cycle, CPU time.

Part B, cost (the paper's OS case, its bidisperse seed configuration, N = 500, phi = 0.40,
omega = 0.1, mu_c = 0.5, Sr_repl = 1e-2; ``--cases`` gamma0 0.05 and 0.1): steps per cycle,
CPU seconds per cycle and the ratio exact / interpolated, both in this call, alternating;
with ``--baseline-src`` the runs of an older checkout (``today``) too, in the same call.

Each run is its own process (peak RSS per run). Prints a table and writes
``benchmarks/results/dense_output.json``.

    python benchmarks/bench_dense_output.py                       # A (4 cycles) + B (20 cycles), ~15 min
    python benchmarks/bench_dense_output.py --baseline-src /path/to/older/checkout/src   # and its runs
    python benchmarks/bench_dense_output.py --parts B --cycles 50
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
HERE = Path(__file__).resolve().parent
SEED = HERE.parent.parent / "shared" / "configurations" / "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat"


def config(run: str, cycles: float, g0: float, ref_fraction: float, seed_file: Path) -> dict:
    """The configuration of one run: ``A-ref``, ``A-exact``, ``A-exactfine``, ``A-interp``
    (part A), ``B-exact``, ``B-interp`` (part B, amplitude ``g0``). The reference and
    ``exactfine`` sample 2 000 times per cycle (exact times), so that their trapezoid is the
    integral of their trajectory to ~1e-7; the others 100."""
    part, kind = run.split("-")
    if part == "A":
        system = {"n_particles": 500, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 1}
        forces = {"repulsion": {"sr": 1e-3, "debye_length": 0.05}}
        g0 = 0.1
    else:
        system = {"configuration": str(seed_file)}
        forces = {"repulsion": {"sr": 1e-2}}
    integ: dict = {"type": "overdamped", "scheme": "heun_events"}
    sample_times = "interpolated" if kind == "interp" else "exact"
    samples = 2000 if kind in ("ref", "exactfine") else 100
    if kind == "ref":
        integ = {"type": "overdamped", "scheme": "heun", "max_displacement": 1e-3 * ref_fraction,
                 "gap_fraction": 0.2 * ref_fraction, "cg_tolerance": 1e-10}
    raw = {"system": system,
           "flow": {"type": "oscillatory", "strain_amplitude": g0, "angular_frequency": 0.1, "cycles": cycles},
           "contact": {"friction": 0.5}, "integrator": integ,
           "output": {"stress_samples_per_cycle": samples, "frames_per_cycle": 0, "checkpoint_interval": 1e9,
                      "sample_times": sample_times}}
    if kind == "today":  # the baseline checkout (--baseline-src) has no sample_times: exact times
        del raw["output"]["sample_times"]
    raw.update(forces)
    return raw


def run_one(run: str, cycles: float, g0: float, ref_fraction: float, seed_file: Path, out: Path) -> dict:
    """One run in this process: per-cycle eta', eta'' (``rheodem``'s own per-cycle analysis of
    stress.csv: exact integrals with dense output, trapezoid on the rows otherwise), work, CPU."""
    from rheodem.analysis.cycles import CycleViscosity, read_stress_columns
    from rheodem.simulation import Simulation

    sim = Simulation(config(run, cycles, g0, ref_fraction, seed_file), out, quiet=True)
    marks: list[tuple[float, float]] = []
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run(progress=lambda r: marks.append((time.perf_counter(), time.process_time())))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # CPU from the first progress report (after the t = 0 solve and compilation) to the end
    cpu_cycles = cpu - (marks[0][1] - c0) if marks else cpu
    wall_cycles = wall - (marks[0][0] - t0) if marks else wall
    cv = CycleViscosity(sim.config.flow.strain_amplitude, sim.config.flow.angular_frequency).compute(
        read_stress_columns(out / "stress.csv"))
    w = sim.integrator.work()
    return {"run": run, "n_particles": sim.system.n, "volume_fraction": sim.system.phi,
            "strain_amplitude": sim.config.flow.strain_amplitude, "cycles": cycles,
            "sample_times": getattr(sim.integrator, "sample_times", "exact"), "scheme": sim.integrator.scheme,
            "eta_prime": cv.eta_prime.tolist(), "eta_double_prime": cv.eta_double_prime.tolist(),
            "steps": w["steps"], "steps_per_cycle": w["steps"] / cycles, "rejected_steps": w["rejected_steps"],
            "solves_per_step": w["solves"] / max(w["steps"], 1.0),
            "cg_iterations_per_solve": w["cg_iterations"] / max(w["solves"], 1.0),
            "wall_s": wall, "cpu_s": cpu, "cpu_s_per_cycle": cpu_cycles / cycles,
            "wall_s_per_cycle": wall_cycles / cycles, "ms_cpu_per_step": 1e3 * cpu_cycles / max(w["steps"], 1.0),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def _spawn(args, run: str, cycles: float, g0: float) -> dict:
    out = args.workdir / f"{run}-g{g0:g}"
    subprocess.run(["rm", "-rf", str(out)], check=True)
    cmd = [sys.executable, __file__, "--one", run, str(cycles), str(g0), "--ref-fraction", str(args.ref_fraction),
           "--seed-file", str(args.seed_file), "--workdir", str(args.workdir)]
    env = dict(os.environ)
    if run.endswith("-today"):
        env["PYTHONPATH"] = str(args.baseline_src)
    res = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    rec = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"  {run:9s} g0 {g0:<5g} {rec['steps_per_cycle']:8.1f} steps/cycle  {rec['cpu_s_per_cycle']:.3f} CPU s/cycle",
          flush=True)
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="*", default=["A", "B"], choices=["A", "B"])
    ap.add_argument("--cycles", type=float, default=20, help="part B: cycles per run")
    ap.add_argument("--cases", nargs="*", type=float, default=[0.05, 0.1], help="part B: gamma0")
    ap.add_argument("--repeats", type=int, default=2, help="part B: runs per (case, sampling)")
    ap.add_argument("--ref-fraction", type=float, default=0.125)
    ap.add_argument("--baseline-src", type=Path, default=None,
                    help="the src/ of a checkout before dense output: its runs (A-today, B-today) side by side")
    ap.add_argument("--seed-file", type=Path, default=SEED)
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/rheodem-bench-dense"))
    ap.add_argument("--out", type=Path, default=HERE / "results" / "dense_output.json")
    ap.add_argument("--one", nargs=3, metavar=("RUN", "CYCLES", "G0"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        run, cyc, g0 = args.one
        args.workdir.mkdir(parents=True, exist_ok=True)
        rec = run_one(run, float(cyc), float(g0), args.ref_fraction, args.seed_file,
                      args.workdir / f"{run}-g{float(g0):g}")
        print(json.dumps(rec))
        return
    import numpy as np

    result: dict = {"machine_cores": os.cpu_count(), "threads": os.environ.get("NUMBA_NUM_THREADS")}
    if "A" in args.parts:
        print("part A: accuracy, cycles 1-4 (random packing N 500, gamma0 0.1, Sr_repl 1e-3)")
        names = ("A-ref",) + (("A-today",) if args.baseline_src else ()) + ("A-exact", "A-exactfine", "A-interp")
        recs = {r: _spawn(args, r, 4, 0.1) for r in names}
        ref = recs["A-ref"]
        e1r, e2r = np.array(ref["eta_prime"]), np.array(ref["eta_double_prime"])
        acc = {}
        for r in names[1:]:
            e1, e2 = np.array(recs[r]["eta_prime"]), np.array(recs[r]["eta_double_prime"])
            acc[r] = {"eta_prime_rel_dev": (np.abs(e1 - e1r) / e1r).tolist(), "eta_double_prime_abs_dev":
                      np.abs(e2 - e2r).tolist()}
        result["A"] = {"runs": recs, "deviation_from_reference": acc, "ref_fraction": args.ref_fraction}
    if "B" in args.parts:
        print(f"part B: cost, the paper's OS case, {args.cycles:g} cycles, {args.repeats} repeats, alternating")
        rows = []
        for g0 in args.cases:
            kinds = (("B-today",) if args.baseline_src else ()) + ("B-exact", "B-interp")
            per = {r: [] for r in kinds}
            for _ in range(args.repeats):
                for r in kinds:
                    per[r].append(_spawn(args, r, args.cycles, g0))
            med = {r: float(np.median([x["cpu_s_per_cycle"] for x in v])) for r, v in per.items()}
            rows.append({"strain_amplitude": g0, "runs": per,
                         "steps_per_cycle": {r: v[0]["steps_per_cycle"] for r, v in per.items()},
                         "median_cpu_s_per_cycle": med, "cpu_ratio_exact_over_interp": med["B-exact"] / med["B-interp"],
                         "cpu_ratio_today_over_interp":
                             (med["B-today"] / med["B-interp"]) if "B-today" in med else None,
                         "eta_prime_last": {r: v[0]["eta_prime"][-1] for r, v in per.items()}})
        result["B"] = rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    _print(result)


def _print(result: dict) -> None:
    if "A" in result:
        a = result["A"]
        print("\nA: cycles 1-4 against the reference (Heun at", a["ref_fraction"], "of the step bounds, CG 1e-10)")
        print("| run | steps/cycle | CPU s/cycle | eta' n=1..4 | |d eta'|/eta' n=1..4 | |d eta''| n=1..4 |")
        print("| --- | --- | --- | --- | --- | --- |")
        for r, rec in a["runs"].items():
            d = a["deviation_from_reference"].get(r)
            dev1 = ", ".join(f"{v:.1e}" for v in d["eta_prime_rel_dev"]) if d else "-"
            dev2 = ", ".join(f"{v:.1e}" for v in d["eta_double_prime_abs_dev"]) if d else "-"
            print(f"| {r} ({rec['sample_times']}) | {rec['steps_per_cycle']:.0f} | {rec['cpu_s_per_cycle']:.3f} | "
                  + ", ".join(f"{v:.5f}" for v in rec["eta_prime"]) + f" | {dev1} | {dev2} |")
    for row in result.get("B", []):
        if row.get("cpu_ratio_today_over_interp"):
            print(f"\nB: gamma0 {row['strain_amplitude']:g}: baseline checkout {row['steps_per_cycle']['B-today']:.1f} "
                  f"steps/cycle, median CPU s/cycle {row['median_cpu_s_per_cycle']['B-today']:.4f} "
                  f"(ratio to interpolated {row['cpu_ratio_today_over_interp']:.2f})")
        print(f"\nB: gamma0 {row['strain_amplitude']:g}: steps/cycle exact {row['steps_per_cycle']['B-exact']:.1f}, "
              f"interpolated {row['steps_per_cycle']['B-interp']:.1f}; median CPU s/cycle "
              f"{row['median_cpu_s_per_cycle']['B-exact']:.4f} / {row['median_cpu_s_per_cycle']['B-interp']:.4f} "
              f"(ratio {row['cpu_ratio_exact_over_interp']:.2f}); last eta' {row['eta_prime_last']}")
        rss = max(x["peak_rss_mb"] for v in row["runs"].values() for x in v)
        print(f"   N 500, phi 0.40, peak RSS {rss:.0f} MB")


if __name__ == "__main__":
    main()
