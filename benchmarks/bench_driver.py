"""What the driver costs on top of the compiled chunks: the inertial path, where steps are
shortest and the per-chunk Python work (stress rows, fsyncs, checkpoints, progress) weighs
most.

Case: bench_engine's ``ss500`` (N = 500, phi = 0.40, bidisperse 1.4, all forces, inertial,
dt = 2e-4, gamma_dot = 0.01), run for ``--steps`` steps (strain = steps dt gamma_dot), with
the dense output of bench_engine (a stress sample every 50 steps, ``dense``) and with the
default output spacings (``default``). Each process, after a warm-up run (compilation
excluded), times

- ``driver``: ``Simulation(cfg, dir).run()``, everything a user's run does (its stress
  files, frames, checkpoints, run.json);
- ``kernel``: the same steps as bare ``integrator.advance`` calls of 20 000 steps (this
  checkout only): the floor the driver is measured against.

Per-step costs are differences of a run of ``--steps`` and one of a fifth of it, so the
set-up (packing, first solve, first checkpoint) drops out. ``--src A B ...`` times other source trees (another checkout's ``src``, e.g. the commit
before a change) in the same call: processes alternate between the trees, so a ratio is
measured under the same load. Reported per case and tree: median wall and CPU time of the
run, time per step and per unit strain, the driver's overhead over the kernel floor, peak
RSS, and the ratios to the first tree. The robust number on a shared machine is the in-run
overhead: the time of the run from its first chunk on over the time spent inside its compiled
chunks (timed inside the run, interleaved with the driver's work, so both see the same load). Prints a table and writes JSON (``benchmarks/results/driver.json``).

    python benchmarks/bench_driver.py --repeat 5
    python benchmarks/bench_driver.py --src src /tmp/old/src --repeat 7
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
DT, RATE = 2e-4, 0.01


def case_config(output: str, steps: int) -> dict:
    from rheodem.config import resolve_config

    raw = {
        "system": {"n_particles": 500, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 1},
        "contact": {"friction": 0.5},
        "repulsion": {"sr": 0.1},
        "attraction": {"hamaker": 1e-4},
        "integrator": {"type": "inertial", "dt": DT},
        "flow": {"type": "steady", "shear_rate": RATE, "strain": steps * DT * RATE},
    }
    if output == "dense":
        raw["output"] = {"stress_samples_per_unit_strain": 10000}
    return resolve_config(raw)


def _driver(cfg: dict, run_dir: Path) -> tuple[float, float, float, float, int, int]:
    """(wall, CPU seconds, wall and CPU seconds inside ``integrator.advance``, steps, stress rows)
    of ``Simulation(cfg, run_dir).run()`` from the first chunk on (the set-up before it left out):
    the chunks are timed inside the run, so the driver's share is measured under the same load
    as the chunks it surrounds."""
    from rheodem.simulation import Simulation

    sim = Simulation(cfg, run_dir, quiet=True)
    integ = sim.integrator
    inner = [0.0, 0.0]
    first: list[tuple[float, float]] = []
    advance = integ.advance

    def timed(*args, **kwargs):
        a, b = time.perf_counter(), time.process_time()
        if not first:
            first.append((a, b))
        try:
            return advance(*args, **kwargs)
        finally:
            inner[0] += time.perf_counter() - a
            inner[1] += time.process_time() - b

    integ.advance = timed
    sim.run()
    wall, cpu = time.perf_counter() - first[0][0], time.process_time() - first[0][1]
    rows = sum(1 for _ in open(run_dir / "stress.csv")) - 1
    return wall, cpu, inner[0], inner[1], int(sim.state.step), rows


def _kernel(cfg: dict, run_dir: Path, steps: int) -> tuple[float, float]:
    """(wall, CPU seconds) of ``steps`` steps as bare ``integrator.advance`` chunks of 20 000."""
    import numpy as np

    from rheodem.simulation import Simulation

    sim = Simulation(cfg, run_dir, quiet=True)
    st = sim.initial_state()
    integ = sim.integrator
    integ.start(st)
    t0, c0 = time.perf_counter(), time.process_time()
    done = 0
    while done < steps:
        k = min(20000, steps - done)
        integ.advance(st, np.inf, k)
        done += k
    return time.perf_counter() - t0, time.process_time() - c0


def run_one(output: str, steps: int, kernel: bool) -> dict:
    """Time one case in this process (warm-up run first). The set-up of a run (packing, first
    solve, first checkpoint) is taken out by difference: a run of ``steps / 5`` steps is timed
    too, and the per-step costs are (T(steps) - T(steps / 5)) / (4 steps / 5)."""
    short = max(steps // 5, 1)
    tmp = Path(tempfile.mkdtemp(prefix="rheodem-bench-driver-"))
    try:
        _driver(case_config(output, 1000), tmp / "warm")
        w1, c1, a1, b1, n1, r1 = _driver(case_config(output, short), tmp / "short")
        w2, c2, a2, b2, n2, r2 = _driver(case_config(output, steps), tmp / "long")
        out = {"output": output, "steps": n2, "stress_rows": r2, "driver_s": w2, "driver_cpu_s": c2,
               "driver_step_s": (w2 - w1) / (n2 - n1), "driver_step_cpu_s": (c2 - c1) / (n2 - n1),
               # the driver's work over the chunks' work, inside the long run, from its first chunk on
               "in_run_overhead": w2 / a2 - 1.0, "in_run_cpu_overhead": c2 / b2 - 1.0}
        if kernel:
            kw1, kc1 = _kernel(case_config(output, short), tmp / "unused1", n1)
            kw2, kc2 = _kernel(case_config(output, steps), tmp / "unused2", n2)
            out.update(kernel_step_s=(kw2 - kw1) / (n2 - n1), kernel_step_cpu_s=(kc2 - kc1) / (n2 - n1))
        out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", nargs="+", default=[str(HERE.parent / "src")],
                    help="source trees to time (PYTHONPATH of each process); the first is the reference")
    ap.add_argument("--outputs", nargs="+", default=["dense", "default"], choices=["dense", "default"])
    ap.add_argument("--steps", type=int, default=40000)
    ap.add_argument("--repeat", type=int, default=5, help="processes per case and tree; medians reported")
    ap.add_argument("--json", default=str(HERE / "results" / "driver.json"))
    ap.add_argument("--one", nargs=3, metavar=("OUTPUT", "STEPS", "KERNEL"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one[0], int(args.one[1]), args.one[2] == "1")))
        return 0
    trees = [str(Path(s).resolve()) for s in args.src]
    this = str((HERE.parent / "src").resolve())
    runs: dict[tuple[str, str], list[dict]] = {}
    for output in args.outputs:
        for _ in range(args.repeat):
            for tree in trees:  # alternate, so the trees see the same load
                env = dict(os.environ, PYTHONPATH=tree)
                cmd = [sys.executable, __file__, "--one", output, str(args.steps), "1" if tree == this else "0"]
                out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
                runs.setdefault((output, tree), []).append(json.loads(out.strip().splitlines()[-1]))
    results = []
    for output in args.outputs:
        ref = None
        for tree in trees:
            rs = runs[(output, tree)]
            med = {k: statistics.median(r[k] for r in rs) for k in (
                "driver_s", "driver_cpu_s", "driver_step_s", "driver_step_cpu_s", "in_run_overhead",
                "in_run_cpu_overhead", "peak_rss_mb")}
            steps = rs[0]["steps"]
            row = {"case": "ss500", "N": 500, "phi": 0.40, "flow": "steady", "integrator": "inertial",
                   "output": output, "src": tree, "steps": steps, "strain": steps * DT * RATE,
                   "stress_rows": rs[0]["stress_rows"], **med,
                   "driver_step_cpu_s_all": [r["driver_step_cpu_s"] for r in rs],
                   "in_run_overhead_all": [r["in_run_overhead"] for r in rs],
                   "s_per_unit_strain": med["driver_step_s"] / (DT * RATE)}
            if "kernel_step_s" in rs[0]:
                row["kernel_step_s"] = statistics.median(r["kernel_step_s"] for r in rs)
                row["kernel_step_cpu_s"] = statistics.median(r["kernel_step_cpu_s"] for r in rs)
                # per process: the driver's per-step cost over the kernel floor measured right after it
                row["overhead"] = statistics.median(r["driver_step_s"] / r["kernel_step_s"] - 1.0 for r in rs)
                row["cpu_overhead"] = statistics.median(r["driver_step_cpu_s"] / r["kernel_step_cpu_s"] - 1.0
                                                        for r in rs)
            ref = row if ref is None else ref
            row["ratio_to_first"] = med["driver_step_s"] / ref["driver_step_s"]
            row["cpu_ratio_to_first"] = med["driver_step_cpu_s"] / ref["driver_step_cpu_s"]
            results.append(row)
    hdr = (f"{'output':8} {'src':30} {'steps':>6} {'rows':>5} {'in-run ovh':>10} {'cpu':>6} {'us/step':>8} "
           f"{'s/strain':>9} {'overhead':>8} {'ratio':>6} {'cpu us/step':>11} {'cpu ovh':>8} {'cpu ratio':>9} "
           f"{'RSS MB':>7}")
    print(hdr)
    print("-" * len(hdr))
    for r in results:
        ovh = f"{100 * r['overhead']:7.1f}%" if "overhead" in r else f"{'-':>8}"
        covh = f"{100 * r['cpu_overhead']:7.1f}%" if "cpu_overhead" in r else f"{'-':>8}"
        print(f"{r['output']:8} {r['src'][-30:]:30} {r['steps']:>6} {r['stress_rows']:>5} "
              f"{100 * r['in_run_overhead']:9.1f}% {100 * r['in_run_cpu_overhead']:5.1f}% {1e6 * r['driver_step_s']:8.1f} {r['s_per_unit_strain']:9.1f} {ovh} {r['ratio_to_first']:6.3f} "
              f"{1e6 * r['driver_step_cpu_s']:11.1f} {covh} {r['cpu_ratio_to_first']:9.3f} {r['peak_rss_mb']:7.0f}")
    print(f"(N = 500, phi = 0.40, inertial SS; in-run ovh: the run's time from its first chunk on over the time "
          "spent in the compiled chunks of the same run, wall and CPU, - 1: the robust number on a loaded machine; "
          "per step = (T(steps) - T(steps/5)) / (4 steps/5), set-up excluded; "
          f"median of {args.repeat} processes per row, trees alternating; overhead = driver / bare kernel chunks - 1, "
          "per process; cpu: the process's CPU time, which a loaded machine disturbs less than the wall time but "
          "which leaves out the waits for fsync)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"benchmark": "driver", "results": results}, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
