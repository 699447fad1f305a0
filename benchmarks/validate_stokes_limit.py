"""Validation: the overdamped integrator is the St -> 0 limit of the inertial one.

The paper's oscillatory case: N = 500, phi = 0.40 bidisperse 1.4 (the paper's seed file),
gamma0 = 0.05, omega = 0.1, adhesive (repulsion Sr_repl = 0.1 + van der Waals A = 1e-5),
mu_c = 0.5, from the same initial configuration. Runs the overdamped integrator and the
inertial one at St = rho gamma0 omega = 5e-3 (rho = 1, dt = 2e-4) and 1e-3 (rho = 0.2,
dt = 4e-5), both started from the force-balanced velocities, and compares eta', eta''
cycle by cycle (rheodem.analysis projection).
Prints a table, writes ``benchmarks/results/validation_stokes_limit.json``.

    python benchmarks/validate_stokes_limit.py --cycles 5
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]


def config(integrator: dict, cycles: float, shared: Path) -> dict:
    from rheodem.config import resolve_config

    return resolve_config({
        "system": {"configuration": str(shared / "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat")},
        "flow": {"type": "oscillatory", "strain_amplitude": 0.05, "angular_frequency": 0.1, "cycles": cycles},
        "contact": {"friction": 0.5},
        "repulsion": {"sr": 0.1},
        "attraction": {"hamaker": 1e-5},
        "integrator": integrator,
        "output": {"stress_samples_per_cycle": 200, "frames_per_cycle": 0},
    })


def per_cycle(run_dir: Path):
    from rheodem.analysis.rheology import OscillatoryShearRheology
    from rheodem.analysis.rundir import RunDir

    osr = OscillatoryShearRheology(0.05, 0.1, window=1).compute(RunDir(run_dir).stress)
    return osr


def main() -> int:
    import numpy as np

    from rheodem.simulation import Simulation

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=float, default=5)
    ap.add_argument("--out", default="/tmp/rheodem-stokes-limit")
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "configurations"))
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "validation_stokes_limit.json"))
    args = ap.parse_args()
    cases = {
        "overdamped": {"type": "overdamped"},
        # force-balanced start: the authors' affine start kicks the structure (a t = 0 stress
        # spike and displacements of the same size at every St), which is not inertia
        "inertial_St5e-3": {"type": "inertial", "density": 1.0, "dt": 2e-4, "initial_velocities": "force_balanced"},
        "inertial_St1e-3": {"type": "inertial", "density": 0.2, "dt": 4e-5, "initial_velocities": "force_balanced"},
    }
    out = {}
    for name, integ in cases.items():
        run_dir = Path(args.out) / name
        cfg = config(integ, args.cycles, Path(args.shared))
        meta_path = run_dir / "run.json"
        done = meta_path.exists() and json.loads(meta_path.read_text()).get("status") == "finished"
        if done and json.loads(meta_path.read_text())["config"] == json.loads(json.dumps(cfg)):
            # a finished run of exactly this configuration: reuse it (the inertial ones are slow)
            meta = json.loads(meta_path.read_text())
            from datetime import datetime
            wall = (datetime.fromisoformat(meta["finished"]) - datetime.fromisoformat(meta["started"])).total_seconds()
        else:
            t0 = time.perf_counter()
            if run_dir.exists():
                import shutil
                shutil.rmtree(run_dir)
            Simulation(cfg, run_dir, quiet=True).run()
            wall = time.perf_counter() - t0
        osr = per_cycle(run_dir)
        out[name] = {"wall_s": wall, "s_per_cycle": wall / args.cycles,
                     "eta_prime": [float(x) for x in osr.eta_prime],
                     "eta_double_prime": [float(x) for x in osr.eta_double_prime]}
        print(f"{name}: {wall:.0f} s", flush=True)
    ref = np.array(out["overdamped"]["eta_prime"])
    ref2 = np.array(out["overdamped"]["eta_double_prime"])
    print(f"{'cycle':>5} " + " ".join(f"{n + ' eta_p':>24}" for n in cases) + "   rel. diff to overdamped")
    for k in range(len(ref)):
        cells = " ".join(f"{out[n]['eta_prime'][k]:>24.5f}" for n in cases)
        diffs = " ".join(f"{out[n]['eta_prime'][k] / ref[k] - 1:+.2e}" for n in list(cases)[1:])
        print(f"{k + 1:>5} {cells}   {diffs}")
    for n in list(cases)[1:]:
        e = np.array(out[n]["eta_prime"])
        e2 = np.array(out[n]["eta_double_prime"])
        out[n]["max_rel_diff_eta_prime"] = float(np.abs(e / ref - 1).max())
        out[n]["max_abs_diff_eta_double_prime"] = float(np.abs(e2 - ref2).max())
        print(f"{n}: max |eta'/eta'_od - 1| = {out[n]['max_rel_diff_eta_prime']:.2e}, "
              f"max |eta'' - eta''_od| = {out[n]['max_abs_diff_eta_double_prime']:.3e}, {out[n]['s_per_cycle']:.1f} s/cycle")
    print(f"overdamped: {out['overdamped']['s_per_cycle']:.2f} s/cycle")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"benchmark": "validation_stokes_limit", "results": out}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
