"""``rheodem info DIR``: what a run is and how far it got."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="describe a run directory and its progress")
    p.add_argument("dir", help="run directory")
    p.add_argument("--json", action="store_true", help="print run.json's summary as JSON")
    p.set_defaults(func=main)


def describe(run_dir: Path) -> dict:
    """Summary of a run directory (reads run.json and counts the stress rows)."""
    meta = json.loads((run_dir / "run.json").read_text())
    cfg = meta["config"]
    flow = cfg["flow"]
    total = meta["integrator"]["total_steps"]
    step = meta["progress"]["step"]
    ckpt = run_dir / "checkpoint.npz"
    if ckpt.exists():
        import numpy as np
        with np.load(ckpt) as d:
            step = int(d["step"])
    rows = 0
    stress = run_dir / "stress.csv"
    if stress.exists():
        with stress.open() as fh:
            rows = sum(1 for _ in fh) - 1
    dt = meta["integrator"]["dt"]
    out = {
        "dir": str(run_dir),
        "status": meta["status"],
        "flow": flow["type"],
        "n_particles": meta["system"]["n_particles"],
        "volume_fraction": meta["system"]["volume_fraction"],
        "radii": meta["system"]["radii_species"],
        "integrator": meta["integrator"]["type"],
        "dt": dt,
        "checkpoint_step": step,
        "total_steps": total,
        "fraction_done": step / total if total else 1.0,
        "stress_rows": rows,
        "groups": meta["groups"],
        "version": meta["rheodem_version"],
        "started": meta["started"],
        "finished": meta["finished"],
        "error": meta.get("error"),
    }
    if flow["type"] == "oscillatory":
        out["cycles_done"] = step / meta["integrator"]["steps_per_cycle"]
        out["cycles"] = flow["cycles"]
        out["strain_amplitude"] = flow["strain_amplitude"]
        out["angular_frequency"] = flow["angular_frequency"]
    else:
        out["strain_done"] = step * dt * flow["shear_rate"]
        out["strain"] = flow["strain"]
        out["shear_rate"] = flow["shear_rate"]
    return out


def main(args: argparse.Namespace) -> int:
    run_dir = Path(args.dir)
    if not (run_dir / "run.json").exists():
        print(f"rheodem info: {run_dir} is not a run directory (no run.json)", file=sys.stderr)
        return 1
    d = describe(run_dir)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    g = d["groups"]
    print(f"run        {d['dir']}  [{d['status']}]  rheodem {d['version']}")
    print(f"system     N = {d['n_particles']}, phi = {d['volume_fraction']:.4f}, radii {d['radii']}")
    if d["flow"] == "oscillatory":
        print(f"flow       oscillatory: gamma0 = {d['strain_amplitude']:g}, omega = {d['angular_frequency']:g}")
        print(f"progress   cycle {d['cycles_done']:.3f} of {d['cycles']:g} ({100 * d['fraction_done']:.1f}%), "
              f"{d['stress_rows']} stress rows")
    else:
        print(f"flow       steady: shear rate = {d['shear_rate']:g}")
        print(f"progress   strain {d['strain_done']:.4f} of {d['strain']:g} ({100 * d['fraction_done']:.1f}%), "
              f"{d['stress_rows']} stress rows")
    print(f"integrator {d['integrator']}, dt = {d['dt']:.6g}, step {d['checkpoint_step']} of {d['total_steps']}")
    print(f"groups     St = {g['stokes_number']:.3g}, stiffness-scaled rate = {g['stiffness_scaled_rate']:.3g}, "
          f"Sr_repl = {g['sr_repl']}")
    print(f"started    {d['started']}   finished {d['finished']}")
    if d["error"]:
        print(f"error      {d['error']}")
    return 0
