"""Speed and memory of the inertial engine.

Cases (phi = 0.40, bidisperse 1.4 with equal volumes, all forces on: lubrication,
frictional contact mu_c = 0.5, repulsion Sr_repl = 0.1, van der Waals A = 1e-4):

- ``ss500``  steady shear,      N = 500,    gamma_dot = 0.01, dt = 2e-4
- ``os500``  oscillatory shear, N = 500,    gamma0 = 0.05, omega = 0.1, dt = 2e-4
- ``ss4000`` / ``ss32000``: scaling of the steady case with N.

Each case runs in its own process (so its peak memory is its own): set-up, a
warm-up chunk (compilation excluded), then ``--steps`` timed steps in chunks as
the driver runs them. Reported: N, phi, case, steps, wall time, time per step,
per particle-step, per unit strain (SS) or per cycle (OS), rebuilds, peak RSS.
Prints a table and writes JSON (``benchmarks/results/engine.json``).

    python benchmarks/bench_engine.py                 # all cases
    python benchmarks/bench_engine.py --cases ss500 os500 --repeat 5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

CASES = {
    "ss500": dict(n=500, flow="steady"),
    "os500": dict(n=500, flow="oscillatory"),
    "ss4000": dict(n=4000, flow="steady"),
    "ss32000": dict(n=32000, flow="steady"),
}


def case_config(n: int, flow: str) -> dict:
    from rheodem.config import resolve_config

    raw = {
        "system": {"n_particles": n, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 1},
        "contact": {"friction": 0.5},
        "repulsion": {"sr": 0.1},
        "attraction": {"hamaker": 1e-4},
        "integrator": {"type": "inertial", "dt": 2e-4},
        "output": {"stress_samples_per_unit_strain": 10000, "stress_samples_per_cycle": 1000},
    }
    if flow == "steady":
        raw["flow"] = {"type": "steady", "shear_rate": 0.01, "strain": 100.0}
    else:
        raw["flow"] = {"type": "oscillatory", "strain_amplitude": 0.05, "angular_frequency": 0.1, "cycles": 100}
    return resolve_config(raw)


def run_case(name: str, steps: int) -> dict:
    """Time one case in this process."""
    import numpy as np

    from rheodem.simulation import Simulation

    spec = CASES[name]
    cfg = case_config(spec["n"], spec["flow"])
    t0 = time.perf_counter()
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st = sim.initial_state()
    integ = sim.integrator
    setup = time.perf_counter() - t0
    integ.advance(st, np.inf, 50)  # compile / load the kernels
    chunk = max(1, min(steps, 20000 if spec["n"] <= 500 else 2000))
    done = 0
    rebuilds0 = st.rebuilds
    t0 = time.perf_counter()
    while done < steps:
        k = min(chunk, steps - done)
        integ.advance(st, np.inf, k)
        done += k
    wall = time.perf_counter() - t0
    per_step = wall / steps
    unit = sim.schedule.unit_time / integ.dt
    return {
        "case": name, "N": spec["n"], "phi": round(sim.system.phi, 6), "flow": spec["flow"], "steps": steps,
        "wall_s": wall, "s_per_step": per_step, "us_per_particle_step": 1e6 * per_step / spec["n"],
        "steps_per_unit": unit,
        "s_per_unit": per_step * unit,  # per unit strain (SS) or per cycle (OS)
        "unit": "cycle" if spec["flow"] == "oscillatory" else "unit strain",
        "pairs_in_list": int(len(st.pair_i)), "rebuilds": st.rebuilds - rebuilds0, "setup_s": setup,
        # arrays of the state (what grows with N; RSS adds ~160 MB of interpreter + Numba)
        "state_mb": sum(v.nbytes for v in vars(st).values() if isinstance(v, np.ndarray)) / 2**20,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--repeat", type=int, default=3, help="processes per case; the median is reported")
    ap.add_argument("--steps", type=int, default=0, help="timed steps (default: 20000 for N=500, 500 above)")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "engine.json"))
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        steps = args.steps or (20000 if CASES[args.one]["n"] <= 500 else 500)
        print(json.dumps(run_case(args.one, steps)))
        return 0
    results = []
    for name in args.cases:
        runs = []
        for _ in range(args.repeat):
            cmd = [sys.executable, __file__, "--one", name]
            if args.steps:
                cmd += ["--steps", str(args.steps)]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            runs.append(json.loads(out.strip().splitlines()[-1]))
        med = dict(runs[len(runs) // 2])
        for key in ("wall_s", "s_per_step", "us_per_particle_step", "s_per_unit", "peak_rss_mb"):
            med[key] = statistics.median(r[key] for r in runs)
        med["s_per_step_all"] = [r["s_per_step"] for r in runs]
        results.append(med)
    hdr = (f"{'case':8} {'N':>6} {'phi':>5} {'steps':>6} {'wall s':>7} {'us/step':>9} {'ns/part-step':>12} "
           f"{'per unit':>12} {'pairs':>7} {'rebuilds':>8} {'RSS MB':>7} {'state MB':>8}")
    print(hdr)
    print("-" * len(hdr))
    for r in results:
        print(f"{r['case']:8} {r['N']:>6} {r['phi']:>5.2f} {r['steps']:>6} {r['wall_s']:>7.2f} "
              f"{1e6 * r['s_per_step']:>9.1f} {1e3 * r['us_per_particle_step']:>12.1f} "
              f"{r['s_per_unit']:>8.1f} s/{'cyc' if r['flow'] == 'oscillatory' else 'γ'} "
              f"{r['pairs_in_list']:>7} {r['rebuilds']:>8} {r['peak_rss_mb']:>7.0f} {r['state_mb']:>8.2f}")
    print(f"(median of {args.repeat} processes; per unit = per unit strain (SS) or per cycle (OS); "
          "the authors' code: ~5.9 ms/step at N = 500 on this machine kind)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"benchmark": "engine", "results": results}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
