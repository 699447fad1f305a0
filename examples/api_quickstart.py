"""rheodem from Python: a small oscillatory run, its eta' and eta'' cycle by cycle, a plot.

    python examples/api_quickstart.py                 # writes runs/api_quickstart/ and eta_per_cycle.png
    python examples/api_quickstart.py --cycles 4 --out /tmp/api

The configuration is a dict of the TOML tables (every key, default and range is in
``rheodem.config.SCHEMA``); a path to a TOML file works the same way.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from rheodem import Simulation, open_run  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/api_quickstart"))
    ap.add_argument("--cycles", type=float, default=8)
    ap.add_argument("--particles", type=int, default=200)
    args = ap.parse_args()

    config = {
        "system": {"n_particles": args.particles, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 1},
        "flow": {"type": "oscillatory", "strain_amplitude": 0.05, "angular_frequency": 0.1, "cycles": args.cycles},
        "contact": {"friction": 0.5},
        "repulsion": {"sr": 0.1},        # Sr_repl = b gamma0 omega / F_r
        "attraction": {"hamaker": 1e-5},  # van der Waals: an adhesive suspension
        "output": {"stress_samples_per_cycle": 100, "frames_per_cycle": 4},
    }
    sim = Simulation(config, args.out, quiet=True)
    marks = []
    sim.run(progress=lambda r: marks.append(r))   # one report per compiled chunk
    last = marks[-1]
    print(f"ran {last.value:g} cycles in {last.wall:.1f} s ({1.0 / last.rate:.3f} s per cycle)")

    run = open_run(args.out)
    cycles = run.cycles_frame()
    print(cycles[["cycle", "gamma_tot", "eta_prime", "eta_double_prime"]].to_string(index=False))
    rheo = run.rheology()
    p = rheo.eta_prime_plateau
    print(f"eta' = {p.mean:.4f} +- {p.err:.4f} over the last {rheo.window_cycles} cycles "
          f"({'steady' if rheo.steady else 'still drifting'})")

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(cycles["cycle"], cycles["eta_prime"], "o-", label="eta'")
    ax.plot(cycles["cycle"], cycles["eta_double_prime"], "s-", label="eta''")
    ax.set_xlabel("cycle n")
    ax.set_ylabel("relative viscosity")
    ax.legend()
    fig.tight_layout()
    png = args.out / "eta_per_cycle.png"
    fig.savefig(png, dpi=120)
    print(f"plot: {png}")


if __name__ == "__main__":
    main()
