"""Overhead of the sweep machinery (rheodem sweep on a local dask cluster).

A 20-case sweep of tiny steady-shear cases (40 spheres, phi = 0.30, inertial
dt = 2e-4, ``system.seed`` = 1..20) runs with ``run_sweep`` on a fresh
``LocalCluster`` of ``--workers`` single-threaded processes. Profiles set the work
per case:

- ``tiny``:  500 steps per case (a few milliseconds of engine time: the worst case,
  where the fixed cost of a case dominates);
- ``small``: 50 000 steps per case (about half a second);
- ``medium``: 500 000 steps per case (a few seconds: still far shorter than a real
  case of the paper's study, which takes minutes).

Measured per profile:

- ``compute_s``: the sum over cases of the engine time (``Simulation`` set-up + run,
  timed inside the worker: what ``rheodem run`` of the case would cost, including
  each worker's first load of the compiled kernels);
- ``wall_s``: the whole ``run_sweep`` call (expansion, case files, cluster start,
  scheduling, progress, sweep.json), ``startup_s`` (importing dask, starting the
  cluster) and ``shutdown_s`` (last result to the end: cluster shut down);
- ``overhead_s = workers * wall_s - compute_s``: worker-seconds not spent in the
  engine, and ``overhead_pct = 100 * overhead_s / compute_s``; the same without the
  cluster start (``*_no_startup``);
- the overhead split into ``workers * (startup_s + shutdown_s)``, ``imbalance_s``
  (worker-seconds idle because the workers' shares of the cases end at different
  times) and the rest, ``dispatch_s`` (scheduling, task transfer, case bookkeeping,
  the gaps between a worker's cases), also per case;
- ``rerun_s``: a second ``run_sweep`` of the finished sweep (all skipped, no cluster).

Prints a table and writes JSON (``benchmarks/results/sweep.json``).

    python benchmarks/bench_sweep.py                       # all profiles, 2 workers
    python benchmarks/bench_sweep.py --profiles small --workers 2 --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

PROFILES = {"tiny": 500, "small": 50_000, "medium": 500_000}
DT = 2.0e-4
RATE = 0.01

BASE = """\
[system]
n_particles = 40
volume_fraction = 0.30
seed = 1

[flow]
type = "steady"
shear_rate = {rate}
strain = {strain}

[integrator]
type = "inertial"
dt = {dt}

[output]
stress_samples_per_unit_strain = {samples}
frames_per_unit_strain = {frames}
checkpoint_interval = 1e9
"""


def write_sweep(root: Path, steps: int, n_cases: int) -> Path:
    """A sweep of ``n_cases`` seeds of the tiny case with ``steps`` steps each."""
    strain = steps * DT * RATE
    # about 100 stress rows and 5 frames per case whatever its length
    (root / "case.toml").write_text(BASE.format(rate=RATE, strain=repr(strain), dt=DT,
                                                samples=max(1, int(100 / strain)),
                                                frames=repr(5 / strain)))
    seeds = ", ".join(str(s) for s in range(1, n_cases + 1))
    path = root / "bench.toml"
    path.write_text(f'base = "case.toml"\n[grid]\n"system.seed" = [{seeds}]\n')
    return path


def warm_up(root: Path) -> None:
    """Compile (or load) the kernels once so that no profile pays the first compilation."""
    from rheodem.sweep.execute import prepare_case, run_case
    from rheodem.sweep.spec import load_sweep

    spec = load_sweep(write_sweep(root, 200, 1))
    run_case(str(prepare_case(root / "warm", spec.cases[0], spec)), spec.cases[0].config)


def measure(profile: str, workers: int, n_cases: int) -> dict:
    """One sweep of one profile on a fresh cluster; returns the measured numbers."""
    from rheodem.sweep.execute import run_sweep
    from rheodem.sweep.spec import load_sweep

    root = Path(tempfile.mkdtemp(prefix=f"bench_sweep_{profile}_"))
    try:
        steps = PROFILES[profile]
        spec = load_sweep(write_sweep(root, steps, n_cases))
        res = run_sweep(spec, root / "out", workers=workers, quiet=True)
        if not res.ok:
            raise RuntimeError(f"{profile}: cases failed: {[res.outcomes[h]['error'] for h in res.failed]}")
        per_case = [o["compute_seconds"] for o in res.outcomes.values()]
        compute = float(sum(per_case))
        n_w = res.n_workers
        overhead = n_w * res.wall_seconds - compute
        overhead_ns = n_w * (res.wall_seconds - res.startup_seconds) - compute
        busy: dict[int, float] = {}
        for o in res.outcomes.values():
            busy[o["pid"]] = busy.get(o["pid"], 0.0) + o["compute_seconds"]
        # worker-seconds idle because the workers' shares of the cases end at different times
        imbalance = n_w * max(busy.values()) - sum(busy.values())
        dispatch = overhead - n_w * (res.startup_seconds + res.shutdown_seconds) - imbalance
        t0 = time.perf_counter()
        again = run_sweep(spec, root / "out", workers=workers, quiet=True)
        rerun = time.perf_counter() - t0
        assert again.count(action="skipped") == n_cases
        return {
            "profile": profile, "cases": n_cases, "steps_per_case": steps, "workers": n_w,
            "compute_s": compute, "case_median_s": statistics.median(per_case), "case_max_s": max(per_case),
            "wall_s": res.wall_seconds, "startup_s": res.startup_seconds, "shutdown_s": res.shutdown_seconds,
            "overhead_s": overhead, "overhead_pct": 100.0 * overhead / compute,
            "overhead_s_no_startup": overhead_ns, "overhead_pct_no_startup": 100.0 * overhead_ns / compute,
            "overhead_per_case_s": overhead / n_cases, "rerun_s": rerun,
            "imbalance_s": imbalance, "dispatch_s": dispatch, "dispatch_per_case_s": dispatch / n_cases,
        }
    finally:
        shutil.rmtree(root, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", nargs="+", choices=list(PROFILES), default=list(PROFILES))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=1, help="sweeps per profile (the median overhead is kept)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "sweep.json"))
    args = ap.parse_args(argv)

    warm = Path(tempfile.mkdtemp(prefix="bench_sweep_warm_"))
    try:
        warm_up(warm)
    finally:
        shutil.rmtree(warm, ignore_errors=True)
    results = []
    for profile in args.profiles:
        runs = [measure(profile, args.workers, args.cases) for _ in range(args.repeat)]
        runs.sort(key=lambda r: r["overhead_pct"])
        best = dict(runs[len(runs) // 2])
        best["repeats"] = len(runs)
        best["overhead_pct_all"] = [r["overhead_pct"] for r in runs]
        results.append(best)

    head = (f"{'profile':<8s} {'cases':>5s} {'steps':>7s} {'wkrs':>4s} {'compute s':>10s} {'case med s':>10s} "
            f"{'wall s':>8s} {'start s':>8s} {'overhead s':>10s} {'ovh %':>7s} {'ovh % w/o start':>15s} "
            f"{'stop s':>7s} {'imbal s':>8s} {'disp ms/case':>12s} {'rerun s':>8s}")
    print(head)
    print("-" * len(head))
    for r in results:
        print(f"{r['profile']:<8s} {r['cases']:>5d} {r['steps_per_case']:>7d} {r['workers']:>4d} "
              f"{r['compute_s']:>10.2f} {r['case_median_s']:>10.3f} {r['wall_s']:>8.2f} {r['startup_s']:>8.2f} "
              f"{r['overhead_s']:>10.2f} {r['overhead_pct']:>7.1f} {r['overhead_pct_no_startup']:>15.1f} "
              f"{r['shutdown_s']:>7.2f} {r['imbalance_s']:>8.2f} {1000 * r['dispatch_per_case_s']:>12.1f} "
              f"{r['rerun_s']:>8.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    import dask
    import distributed

    doc = {"benchmark": "sweep machinery overhead", "machine": platform.platform(),
           "cpu_count": os.cpu_count(), "python": sys.version.split()[0], "dask": dask.__version__,
           "distributed": distributed.__version__, "numba_threads": os.environ.get("NUMBA_NUM_THREADS"),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "results": results}
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
