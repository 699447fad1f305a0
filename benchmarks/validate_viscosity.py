"""Validation: frictionless steady-shear viscosity against the fit of Mari et al. (2014).

Case: N = 500, bidisperse 1.4 (equal volumes), the paper's own initial
configurations (``shared/configurations``) at phi = 0.40 and 0.50, or random
packings with ``--random``; frictionless contacts (mu_c = 0), lubrication + contact
only (rate-independent, hard-sphere regime: stiffness-scaled rate 1e-4),
gamma_dot = 0.01, inertial integrator with the authors' dt = 2e-4 (St = 0.01).
The first ``--discard`` strain units are the transient; eta_r and its error bar are
block averages (rheodem.analysis) over the rest.

Reference: eta_r = 1.4 (1 - phi/0.66)^-1.6 (6.2 at 0.40, 13.5 at 0.50). Target: within 15 %.
Prints a table and writes ``benchmarks/results/validation_viscosity.json``.

    python benchmarks/validate_viscosity.py --strain 10 --discard 2
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
SEEDS = {0.40: "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat", 0.50: "D3N500VF0.5Bidi1.4_0.5Cubic_1_.dat"}


def mari_fit(phi: float) -> float:
    return 1.4 * (1.0 - phi / 0.66) ** -1.6


def run_one(phi: float, strain: float, discard: float, out: Path, random: bool, shared: Path) -> dict:

    from rheodem.analysis.rheology import SteadyShearRheology
    from rheodem.analysis.rundir import RunDir
    from rheodem.config import resolve_config
    from rheodem.simulation import Simulation

    system = ({"n_particles": 500, "volume_fraction": phi, "size_ratio": 1.4, "seed": 1} if random
              else {"configuration": str(shared / SEEDS[phi])})
    cfg = resolve_config({
        "system": system,
        "flow": {"type": "steady", "shear_rate": 0.01, "strain": strain},
        "contact": {"friction": 0.0},
        "integrator": {"type": "inertial", "dt": 2e-4},
        "output": {"stress_samples_per_unit_strain": 200, "frames_per_unit_strain": 1},
    })
    run_dir = out / f"phi{phi:.2f}"
    t0 = time.perf_counter()
    sim = Simulation(cfg, run_dir, quiet=True)
    sim.run()
    wall = time.perf_counter() - t0
    stress = RunDir(run_dir).stress
    auto = SteadyShearRheology().compute(stress)
    fixed = SteadyShearRheology(discard_strain=discard).compute(stress)
    ref = mari_fit(phi)
    return {
        "phi": sim.system.phi, "N": 500, "case": "SS frictionless, gamma_dot = 0.01, dt = 2e-4",
        "strain": strain, "discard_strain": discard, "steps": sim.integrator.total_steps,
        "wall_s": wall, "s_per_step": wall / sim.integrator.total_steps,
        "s_per_unit_strain": wall / strain,
        "eta_r": fixed.eta_r.mean, "eta_r_err": fixed.eta_r.err,
        "eta_r_auto_transient": auto.eta_r.mean, "eta_r_auto_err": auto.eta_r.err,
        "N1": fixed.n1.mean, "N1_err": fixed.n1.err, "N2": fixed.n2.mean, "N2_err": fixed.n2.err,
        "mari_fit": ref, "relative_deviation": fixed.eta_r.mean / ref - 1.0,
        "within_15_percent": abs(fixed.eta_r.mean / ref - 1.0) <= 0.15,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "run_dir": str(run_dir),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phi", type=float, nargs="+", default=[0.40, 0.50])
    ap.add_argument("--strain", type=float, default=10.0)
    ap.add_argument("--discard", type=float, default=2.0)
    ap.add_argument("--random", action="store_true", help="random packings instead of the paper's seeds")
    ap.add_argument("--out", default="/tmp/rheodem-validation")
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "configurations"))
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "validation_viscosity.json"))
    args = ap.parse_args()
    rows = [run_one(phi, args.strain, args.discard, Path(args.out), args.random, Path(args.shared))
            for phi in args.phi]
    print(f"{'phi':>5} {'strain':>6} {'eta_r':>8} {'± err':>7} {'Mari fit':>8} {'dev':>7} {'N1':>8} {'N2':>8} "
          f"{'s/strain':>9} {'us/step':>8}")
    for r in rows:
        print(f"{r['phi']:>5.2f} {r['strain']:>6g} {r['eta_r']:>8.3f} {r['eta_r_err']:>7.3f} {r['mari_fit']:>8.2f} "
              f"{100 * r['relative_deviation']:>6.1f}% {r['N1']:>8.3f} {r['N2']:>8.3f} "
              f"{r['s_per_unit_strain']:>9.1f} {1e6 * r['s_per_step']:>8.1f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"benchmark": "validation_viscosity", "results": rows}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0 if all(r["within_15_percent"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
