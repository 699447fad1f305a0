"""The cost of an oscillatory cycle against the amplitude, and the choice of the contact
stiffness kn for the reversibility-threshold study (examples/threshold/README.md, "kn").

Case: ``examples/threshold/case_threshold.toml`` (N = 500, phi = 0.40, bidisperse 1.4, mu_c =
0.5, Sr_repl = 1e-2, heun_events, gamma0 omega = 0.01 so omega = 0.01 / gamma0) from random
packing 1, the first ``--cycles`` cycles (default 2) of each (gamma0, kn) pair, each in its
own process (its peak memory is its own). Reported per pair: steps, rejected steps, solves
per step and CG iterations per solve per cycle, their product (the work of a cycle, which
does not depend on the machine's load), the largest overlap and the contacts per particle
(2 x mean contacts / N over the cycles), eta' per cycle (mean and spread), the wall and CPU
seconds per cycle and per step, and the peak RSS. Prints a table and writes JSON
(``benchmarks/results/threshold_cost.json``).

    python benchmarks/bench_threshold_cost.py                       # kn at gamma0 = 2
    python benchmarks/bench_threshold_cost.py --pairs 0.2:1e4 0.5:1e4 1:1e4 2:1e4 4:1e4 2:2000 2:500
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
HERE = Path(__file__).resolve().parent
BASE = HERE.parent / "examples" / "threshold" / "case_threshold.toml"
RATE = 0.01  # gamma0 omega


def run_pair(gamma0: float, kn: float, cycles: int) -> dict:
    """Run one (gamma0, kn) probe in this process."""
    import numpy as np

    from rheodem.config import read_toml, resolve_config, with_overrides
    from rheodem.simulation import Simulation
    from rheodem.sweep.collect import case_cycles

    raw = with_overrides(read_toml(BASE), {
        "flow.strain_amplitude": gamma0, "flow.angular_frequency": RATE / gamma0, "flow.cycles": float(cycles),
        "flow.until_steady": False, "flow.absorbing_stop": False, "contact.kn": kn, "repulsion.sr": 0.01,
        "system.seed": 1})
    raw["flow"].pop("max_cycles", None)  # a fixed number of cycles, not a cap
    raw = resolve_config(raw, base_dir=BASE.parent)
    tmp = Path(tempfile.mkdtemp(prefix="rheodem-bench-threshold-"))
    try:
        sim = Simulation(raw, tmp / "run", quiet=True)
        t0, c0 = time.perf_counter(), time.process_time()
        sim.run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        meta = json.loads((tmp / "run" / "run.json").read_text())
        work = meta["integrator"]
        data = np.genfromtxt(tmp / "run" / "stress.csv", delimiter=",", names=True)
        cyc = case_cycles(tmp / "run", gamma0, RATE / gamma0)
        eta = [float(x) for x in cyc["eta_prime"]] if cyc is not None else []
        steps = float(work["steps"])
        return {
            "gamma0": gamma0, "kn": kn, "cycles": cycles, "N": int(sim.system.n), "phi": round(sim.system.phi, 6),
            "kn_scaled": kn / (6.0 * np.pi * RATE),
            "steps_per_cycle": steps / cycles, "rejected_per_cycle": float(work["rejected_steps"]) / cycles,
            "solves_per_step": float(work["solves"]) / max(steps, 1.0),
            "cg_per_solve": float(work["cg_iterations"]) / max(float(work["solves"]), 1.0),
            "work_per_cycle": float(work["cg_iterations"]) / cycles,
            "max_overlap": float(np.nanmax(data["max_overlap"])),
            "contacts_per_particle": 2.0 * float(np.mean(data["n_contacts"])) / sim.system.n,
            "eta_prime": eta, "eta_prime_mean": statistics.fmean(eta) if eta else None,
            "eta_prime_spread": (max(eta) - min(eta)) / 2.0 if len(eta) > 1 else None,
            "wall_s": wall, "cpu_s": cpu, "wall_per_cycle": wall / cycles, "cpu_per_cycle": cpu / cycles,
            "s_per_step": wall / max(steps, 1.0),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", nargs="+", default=["2:1e4", "2:2000", "2:500"], metavar="GAMMA0:KN")
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--json", default=str(HERE / "results" / "threshold_cost.json"))
    ap.add_argument("--one", nargs=3, metavar=("GAMMA0", "KN", "CYCLES"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_pair(float(args.one[0]), float(args.one[1]), int(args.one[2]))))
        return 0
    results = []
    for pair in args.pairs:
        g, k = (float(x) for x in pair.split(":"))
        out = subprocess.run([sys.executable, __file__, "--one", str(g), str(k), str(args.cycles)], check=True,
                             capture_output=True, text=True).stdout
        results.append(json.loads(out.strip().splitlines()[-1]))
        r = results[-1]
        print(f"  gamma0 {g:g} kn {k:g}: {r['steps_per_cycle']:.0f} steps/cycle, {r['wall_per_cycle']:.1f} s/cycle",
              file=sys.stderr, flush=True)
    hdr = (f"{'gamma0':>6} {'kn':>6} {'steps/cyc':>9} {'rej/cyc':>7} {'solves/st':>9} {'CG/solve':>8} "
           f"{'CG/cyc':>9} {'max ovl':>8} {'Z':>5} {'eta_prime':>14} {'wall/cyc':>8} {'cpu/cyc':>8} "
           f"{'ms/step':>7} {'RSS MB':>6}")
    print(hdr)
    print("-" * len(hdr))
    for r in results:
        eta = (f"{r['eta_prime_mean']:.2f} ± {r['eta_prime_spread']:.2f}" if r["eta_prime_spread"] is not None
               else "-")
        print(f"{r['gamma0']:>6g} {r['kn']:>6g} {r['steps_per_cycle']:>9.0f} {r['rejected_per_cycle']:>7.0f} "
              f"{r['solves_per_step']:>9.2f} {r['cg_per_solve']:>8.1f} {r['work_per_cycle']:>9.2e} "
              f"{r['max_overlap']:>8.1e} {r['contacts_per_particle']:>5.2f} {eta:>14} {r['wall_per_cycle']:>8.1f} "
              f"{r['cpu_per_cycle']:>8.1f} {1e3 * r['s_per_step']:>7.2f} {r['peak_rss_mb']:>6.0f}")
    print(f"(N = 500, phi = 0.40, OS, gamma0 omega = {RATE}, packing 1, cycles 1..{args.cycles} from the packing; "
          "CG/cyc = CG iterations per cycle, the load-independent work; Z = 2 x mean contacts / N; "
          "eta_prime: mean ± half-range of the cycles)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"benchmark": "threshold_cost", "base": str(BASE.relative_to(HERE.parent)),
                                           "results": results}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
