"""Cost of an oscillatory cycle: the new scheme against today's, side by side in one run.

The paper's OS case (its bidisperse seed configuration, N = 500, phi = 0.40, radius ratio 1.4,
omega = 0.1, mu_c = 0.5, overdamped), gamma0 in {0.05, 0.1}, with
``rep``: repulsion Sr_repl = 1e-2, or ``adh``: adhesion A = F_r = 3e-4. Each (case, scheme)
runs in its own process for ``--cycles`` cycles (default 200, as the speed target is stated),
alternating the schemes case by case so that both see the same machine load. Reported per
run: N, phi, case, scheme, cycles, steps, wall time of the cycles (compilation and start-up
excluded: from the t = 0 state to the last cycle), s per cycle (mean over all cycles, and over
the first / last tenth), steps per cycle, ms per step, solves per step, CG iterations per
solve, rejected steps, cutoff crossings per cycle, peak RSS; per case the ratio of s per cycle
heun / heun_events. Prints a table and writes ``benchmarks/results/cycle.json``.

    python benchmarks/bench_cycle.py                      # 4 cases x 2 schemes x 200 cycles (~20 min)
    python benchmarks/bench_cycle.py --cycles 20 --cases g0.05-rep
    python benchmarks/bench_cycle.py --schemes heun_events --cycles 10000 --cases g0.05-rep   # a 10^4-cycle run
    python benchmarks/bench_cycle.py --particles 4000 32000 --cycles 2 --cases g0.05-rep --out \
        benchmarks/results/cycle_scaling.json   # scaling: random packings (phi 0.40, lambda 1.4, seed 1)

With ``--particles``, each N is a random packing at the same phi and radius ratio instead of
the seed file (the paper has no larger configuration); the first cycles of a fresh packing
cost more than later ones, so scaling figures are upper bounds of the long-run cost.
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
CASES = {
    "g0.05-rep": (0.05, {"repulsion": {"sr": 1e-2}}),
    "g0.1-rep": (0.1, {"repulsion": {"sr": 1e-2}}),
    "g0.05-adh": (0.05, {"repulsion": {"force": 3e-4}, "attraction": {"hamaker": 3e-4}}),
    "g0.1-adh": (0.1, {"repulsion": {"force": 3e-4}, "attraction": {"hamaker": 3e-4}}),
}


def case_config(case: str, scheme: str, cycles: float, seed_file: Path, particles: int = 0) -> dict:
    """The run configuration; ``particles > 0``: a random packing of that many spheres."""
    g0, forces = CASES[case]
    system = ({"n_particles": particles, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 1} if particles
              else {"configuration": str(seed_file)})
    raw = {
        "system": system,
        "flow": {"type": "oscillatory", "strain_amplitude": g0, "angular_frequency": 0.1, "cycles": cycles},
        "contact": {"friction": 0.5},
        "integrator": {"type": "overdamped", "scheme": scheme},
        "output": {"stress_samples_per_cycle": 100, "frames_per_cycle": 0, "checkpoint_interval": 1e9},
    }
    raw.update(forces)
    return raw


def run_one(case: str, scheme: str, cycles: float, seed_file: Path, out: Path, particles: int = 0) -> dict:
    """One run in this process: per-cycle wall times from the progress reports."""
    import numpy as np

    from rheodem.simulation import Simulation

    sim = Simulation(case_config(case, scheme, cycles, seed_file, particles), out, quiet=True)
    marks: list[tuple[float, float]] = []
    t0 = time.perf_counter()
    sim.run(progress=lambda r: marks.append((r.value, time.perf_counter())))
    wall_total = time.perf_counter() - t0
    v = np.array([m[0] for m in marks])
    w = np.array([m[1] for m in marks])
    # wall time at each whole cycle (the driver reports at every cycle end); cycle 0 = the
    # first report after the t = 0 solve, so start-up and compilation are excluded
    if cycles >= 1:
        whole = np.arange(0, int(round(cycles)) + 1)
        at = np.interp(whole, v, w)
        at[0] = w[0]
        per = np.diff(at)
        n = len(per)
    else:  # part of a cycle (large N): its cost scaled to a whole cycle, from t = 0 (the largest rate)
        at = np.array([w[0], w[-1]])
        n = float(v[-1] - v[0])
        per = np.array([(w[-1] - w[0]) / n])
    work = sim.integrator.work()
    tenth = max(len(per) // 10, 1)
    return {
        "case": case, "scheme": scheme, "n_particles": sim.system.n, "volume_fraction": sim.system.phi,
        "strain_amplitude": CASES[case][0], "cycles": n, "wall_cycles_s": float(at[-1] - at[0]),
        "wall_process_s": wall_total, "s_per_cycle": float(per.mean()),
        "s_per_cycle_first_tenth": float(per[:tenth].mean()), "s_per_cycle_last_tenth": float(per[-tenth:].mean()),
        "steps": work["steps"], "steps_per_cycle": work["steps"] / n,
        "ms_per_step": 1e3 * float(at[-1] - at[0]) / max(work["steps"], 1),
        "solves_per_step": work["solves"] / max(work["steps"], 1),
        "cg_iterations_per_solve": work["cg_iterations"] / max(work["solves"], 1),
        "rejected_steps": work["rejected_steps"], "crossings_per_cycle": work["cutoff_crossings"] / n,
        "per_cycle_s": per.tolist(),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=float, default=200)
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--schemes", nargs="*", default=["heun", "heun_events"])
    ap.add_argument("--seed-file", type=Path, default=SEED)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "cycle.json")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/rheodem-bench-cycle"))
    ap.add_argument("--particles", nargs="*", type=int, default=[0],
                    help="N of random packings instead of the seed file (0: the seed file)")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "SCHEME"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:  # worker: one run, JSON on stdout
        case, scheme = args.one
        n = args.particles[0]
        out = args.workdir / f"{case}-{scheme}-{n}"
        if out.exists():
            import shutil
            shutil.rmtree(out)
        print(json.dumps(run_one(case, scheme, args.cycles, args.seed_file, out, n)))
        return
    results = []
    for n, case, scheme in ((n, c, s) for n in args.particles for c in args.cases for s in args.schemes):
        cmd = [sys.executable, __file__, "--one", case, scheme, "--cycles", str(args.cycles),
               "--seed-file", str(args.seed_file), "--workdir", str(args.workdir), "--particles", str(n)]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        results.append(res)
        print(f"N={res['n_particles']:<6d} {case:10s} {scheme:12s} {res['cycles']:6g} cycles  {res['s_per_cycle']:.4f} s/cycle "
              f"({res['steps_per_cycle']:.0f} steps/cycle, {res['ms_per_step']:.3f} ms/step, "
              f"{res['cg_iterations_per_solve']:.1f} CG it/solve)", flush=True)
    by = {(r["n_particles"], r["case"], r["scheme"]): r for r in results}
    print()
    print("| case | N | phi | scheme | cycles | wall s | s/cycle (1-10 %, 90-100 %) | steps/cycle | ms/step "
          "| solves/step | CG it/solve | rejected | crossings/cycle | peak RSS MB | heun / new |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in results:
        base = by.get((r["n_particles"], r["case"], "heun"))
        ratio = f"{base['s_per_cycle'] / r['s_per_cycle']:.1f}x" if base is not None and r["scheme"] != "heun" else ""
        print(f"| {r['case']} | {r['n_particles']} | {r['volume_fraction']:.3f} | {r['scheme']} | {r['cycles']} | "
              f"{r['wall_cycles_s']:.1f} | {r['s_per_cycle']:.4f} ({r['s_per_cycle_first_tenth']:.4f}, "
              f"{r['s_per_cycle_last_tenth']:.4f}) | {r['steps_per_cycle']:.0f} | {r['ms_per_step']:.3f} | "
              f"{r['solves_per_step']:.2f} | {r['cg_iterations_per_solve']:.1f} | {r['rejected_steps']:.0f} | "
              f"{r['crossings_per_cycle']:.0f} | {r['peak_rss_mb']:.0f} | {ratio} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": os.uname().nodename, "numba_threads": os.environ["NUMBA_NUM_THREADS"],
                                    "date": time.strftime("%Y-%m-%d %H:%M"), "results": results}, indent=1) + "\n")
    print(f"\nwritten {args.out}")


if __name__ == "__main__":
    main()
