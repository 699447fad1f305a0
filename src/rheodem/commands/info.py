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
    integ = meta["integrator"]
    step = meta["progress"]["step"]
    t_now = meta["progress"]["t"]
    ckpt = run_dir / "checkpoint.npz"
    if ckpt.exists():
        import numpy as np
        with np.load(ckpt) as d:
            step = int(d["step"])
            t_now = float(d["time"]) if "time" in d.files else step * integ.get("dt", 0.0)
    if integ["type"] == "overdamped":
        t_end = integ["t_end"]
        unit_time = integ.get("time_per_cycle") or integ.get("time_per_unit_strain")
    else:
        t_now = step * integ["dt"]
        t_end = integ["total_steps"] * integ["dt"]
        unit_time = (integ["steps_per_cycle"] if flow["type"] == "oscillatory" else integ["steps_per_unit_strain"]) \
            * integ["dt"]
    rows = 0
    stress = run_dir / "stress.csv"
    if stress.exists():
        with stress.open() as fh:
            rows = sum(1 for _ in fh) - 1
    out = {
        "dir": str(run_dir),
        "status": meta["status"],
        "flow": flow["type"],
        "n_particles": meta["system"]["n_particles"],
        "volume_fraction": meta["system"]["volume_fraction"],
        "radii": meta["system"]["radii_species"],
        "integrator": integ["type"],
        "dt": integ.get("dt", "adaptive"),
        "checkpoint_step": step,
        "checkpoint_time": t_now,
        "end_time": t_end,
        "fraction_done": t_now / t_end if t_end else 1.0,
        "stress_rows": rows,
        "groups": meta["groups"],
        "version": meta["rheodem_version"],
        "started": meta["started"],
        "finished": meta["finished"],
        "error": meta.get("error"),
    }
    if flow["type"] == "oscillatory":
        out["cycles_done"] = t_now / unit_time
        out["cycles"] = flow["cycles"]
        out["strain_amplitude"] = flow["strain_amplitude"]
        out["angular_frequency"] = flow["angular_frequency"]
    else:
        out["strain_done"] = t_now / unit_time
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
    dt = d["dt"] if isinstance(d["dt"], str) else f"{d['dt']:.6g}"
    print(f"integrator {d['integrator']}, dt = {dt}, checkpoint at step {d['checkpoint_step']} "
          f"(t = {d['checkpoint_time']:.6g} of {d['end_time']:.6g})")
    print(f"groups     St = {g['stokes_number']:.3g}, stiffness-scaled rate = {g['stiffness_scaled_rate']:.3g}, "
          f"Sr_repl = {g['sr_repl']}")
    print(f"started    {d['started']}   finished {d['finished']}")
    if d["error"]:
        print(f"error      {d['error']}")
    return 0
