"""``rheodem run CONFIG.toml [--out DIR] [--resume] [--quiet]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a simulation from a TOML configuration",
                       description="Run a simulation from a TOML configuration file. Output goes to "
                                   "--out (default runs/<config name>); see docs/OUTPUTS.md.")
    p.add_argument("config", help="TOML configuration file")
    p.add_argument("--out", help="run directory (default: runs/<config stem>)")
    p.add_argument("--resume", action="store_true", help="continue from the run directory's checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rheodem.config import ConfigError, load_config
    from rheodem.simulation import Simulation, SimulationError

    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    try:
        cfg = load_config(args.config)
        sim = Simulation(cfg, out, config_path=str(Path(args.config).resolve()), quiet=args.quiet)
    except (ConfigError, SimulationError, ValueError) as exc:
        print(f"rheodem run: {exc}", file=sys.stderr)
        return 2
    if not args.resume and (out / "checkpoint.npz").exists():
        print(f"rheodem run: {out} already holds a run; use --resume to continue it or choose another --out",
              file=sys.stderr)
        return 2
    try:
        sim.run(resume=args.resume)
    except SimulationError as exc:
        print(f"rheodem run: {exc}", file=sys.stderr)
        return 1
    from rheodem.commands.summary import print_summary
    print_summary(out, quiet=args.quiet)
    return 0
