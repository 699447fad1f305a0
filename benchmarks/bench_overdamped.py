"""Speed of the overdamped integrator, against the inertial one, and its linear solvers.

Cases (N = 500, phi = 0.40, bidisperse 1.4 with equal volumes unless stated):

- ``ss``: steady shear gamma_dot = 0.01, mu_c = 0.5, repulsion Sr_repl = 0.01 (F_r = 0.1 F_0).
- ``os005`` / ``os1``: oscillatory gamma0 = 0.05 / 1, omega = 0.1, adhesive (repulsion
  Sr_repl = 0.1 + van der Waals A = 1e-5), mu_c = 0.5.
- ``scale``: the ``ss`` case at N = 500, 4000, 32000 (time per unit strain, growth exponent).
- ``solvers``: one step's system at N = 500 ... 32000 solved by the matrix-free block-Jacobi
  CG (warm start from the previous step, and cold) and by SciPy's sparse LU (and CHOLMOD
  when scikit-sparse is installed).

Each case: a warm-up (transient, compilation) then a timed stretch. Reported: N, phi, case,
steps, wall time, time per step, steps and seconds per unit strain (SS) or per cycle (OS),
CG iterations per solve, solves per step, the inertial integrator's time for the same
strain (its time per step on the same case x 1/(gamma_dot dt) steps), and a split of the
step time into neighbours, assembly (geometry, coefficients, right-hand side, preconditioner),
solve and the rest, from component timings on the final state. Peak RSS per process.
Prints tables and writes ``benchmarks/results/overdamped.json``.

    python benchmarks/bench_overdamped.py                  # everything (~10 min)
    python benchmarks/bench_overdamped.py --only ss os005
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

import numpy as np  # noqa: E402


def case_config(kind: str, n: int = 500):
    from rheodem.config import resolve_config

    raw = {
        "system": {"n_particles": n, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 1},
        "contact": {"friction": 0.5},
        "integrator": {"type": "overdamped"},
        "output": {"stress_samples_per_unit_strain": 100, "stress_samples_per_cycle": 100},
    }
    if kind == "ss":
        raw["flow"] = {"type": "steady", "shear_rate": 0.01, "strain": 1e6}
        raw["repulsion"] = {"sr": 0.01}
    else:
        g0 = {"os005": 0.05, "os1": 1.0}[kind]
        raw["flow"] = {"type": "oscillatory", "strain_amplitude": g0, "angular_frequency": 0.1, "cycles": 1e6}
        raw["repulsion"] = {"sr": 0.1}
        raw["attraction"] = {"hamaker": 1e-5}
    return resolve_config(raw)


def _advance_time(sim, st, duration, samples):
    t_stop = st.time + duration
    while st.time < t_stop * (1 - 1e-12):
        sim.advance_to(st, t_stop, 10_000, samples)


def split_step(sim, st) -> dict:
    """Component timings [s] on the state: neighbours (one rebuild), geometry+coefficients,
    right-hand side, preconditioner, one CG iteration, finish."""
    from rheodem.integrators import overdamped as O
    from rheodem.neighbors import build_pairs

    L = sim.box
    P, n = len(st.pair_i), st.n
    geo = np.zeros((P, O.N_GEO))
    mode = np.zeros(P, np.int8)
    ft = np.zeros((P, 3))
    inv = np.zeros((n, 6, 6))
    b = np.zeros((n, 6))
    out = np.zeros((n, 6))
    U = np.ascontiguousarray(np.concatenate([st.velocity, st.omega], axis=1))
    delta = L.offset(sim.flow.strain(st.time))
    rate = sim.flow.rate(st.time)
    dt = max(st.dt_next, 1e-6)

    def tm(f, *a, k=20):
        f(*a)
        t0 = time.perf_counter()
        for _ in range(k):
            f(*a)
        return (time.perf_counter() - t0) / k

    res = {}
    res["rebuild"] = tm(build_pairs, st.position, sim.radius, L.lx, L.ly, L.lz, delta, sim.reach + sim.skin, k=3)
    res["geometry"] = tm(O.prepare_step, st.position, sim.radius, sim.species, sim.coef, st.pair_i, st.pair_j, st.xi,
                         st.frictional, L.lx, L.ly, L.lz, delta, dt, sim.prm, geo, mode, ft)
    res["rhs"] = tm(O.right_hand_side, st.position, sim.radius, st.pair_i, st.pair_j, geo, ft, sim.prm, L.ly, rate,
                    sim.y0, sim.stokes_diag, b)
    res["preconditioner"] = tm(O.block_preconditioner, geo, st.pair_i, st.pair_j, sim.stokes_diag, inv)
    act = O.active_pairs(geo, st.pair_i, st.pair_j)
    res["matvec"] = tm(O.resistance_matvec, U, geo, act, sim.stokes_diag, out)
    O.pcg(np.zeros_like(U), b, geo, act, sim.stokes_diag, inv, sim.adapt[O.A_RTOL], 3)  # load the kernel
    Uc = np.zeros_like(U)  # cold start: enough iterations to time one
    t0 = time.perf_counter()
    it, _ = O.pcg(Uc, b, geo, act, sim.stokes_diag, inv, sim.adapt[O.A_RTOL], 100000)
    res["cg_iteration"] = (time.perf_counter() - t0) / max(it, 1)
    return res


def run_case(kind: str, n: int, warm: float, measure: float) -> dict:
    from rheodem.integrators.inertial import N_SAMPLE_COLS
    from rheodem.simulation import Simulation

    cfg = case_config(kind, n)
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st, _ = sim.initial_state()
    samples = np.zeros((100_000, N_SAMPLE_COLS))
    unit = sim.times.unit_time  # time of a unit strain (SS) or a cycle (OS)
    _advance_time(sim, st, warm * unit, samples)
    d0 = sim.diagnostics.copy()
    steps0 = st.step
    t0 = time.perf_counter()
    _advance_time(sim, st, measure * unit, samples)
    wall = time.perf_counter() - t0
    d = sim.diagnostics - d0
    steps = st.step - steps0
    split = split_step(sim, st)
    solves_per_step = d[1] / max(d[0], 1)
    iters = d[2] / max(d[1], 1)
    per_step = wall / steps
    est = {
        "neighbours": split["rebuild"] * d[4] / max(steps, 1),
        "assembly": split["geometry"] + solves_per_step * (split["rhs"] + split["preconditioner"]),
        "solve": solves_per_step * iters * split["cg_iteration"],
    }
    est["rest"] = max(per_step - sum(est.values()), 0.0)
    return {
        "case": kind, "N": n, "phi": round(sim.phi, 4), "steps": steps, "wall_s": wall,
        "s_per_step": per_step, "steps_per_unit": steps / measure, "s_per_unit": wall / measure,
        "unit": "cycle" if sim.flow.is_oscillatory else "unit strain",
        "cg_iterations_per_solve": iters, "solves_per_step": solves_per_step, "rebuilds": int(d[4]),
        "split_s_per_step": est, "component_s": split,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def inertial_per_step(kind: str, n: int = 500, steps: int = 4000) -> tuple[float, float]:
    """Inertial time per step on the same case (dt = 2e-4) and its steps per unit."""
    from rheodem.integrators.inertial import N_SAMPLE_COLS
    from rheodem.simulation import Simulation

    cfg = case_config(kind, n)
    cfg["integrator"]["type"] = "inertial"
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st, _ = sim.initial_state()
    samples = np.zeros((steps, N_SAMPLE_COLS))
    sim.advance(st, 200, samples)
    t0 = time.perf_counter()
    sim.advance(st, steps, samples)
    return (time.perf_counter() - t0) / steps, sim.schedule.steps_per_unit


def solver_comparison(n: int, direct: bool) -> dict:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from rheodem.integrators import overdamped as O
    from rheodem.integrators.inertial import N_SAMPLE_COLS
    from rheodem.simulation import Simulation

    cfg = case_config("ss", n)
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st, _ = sim.initial_state()
    samples = np.zeros((10_000, N_SAMPLE_COLS))
    _advance_time(sim, st, 0.02 * sim.times.unit_time, samples)  # a sheared state with contacts
    L = sim.box
    P, nn = len(st.pair_i), st.n
    geo = np.zeros((P, O.N_GEO))
    mode = np.zeros(P, np.int8)
    ft = np.zeros((P, 3))
    inv = np.zeros((nn, 6, 6))
    b = np.zeros((nn, 6))
    delta = L.offset(sim.flow.strain(st.time))
    rate = sim.flow.rate(st.time)
    O.prepare_step(st.position, sim.radius, sim.species, sim.coef, st.pair_i, st.pair_j, st.xi, st.frictional,
                   L.lx, L.ly, L.lz, delta, st.dt_next, sim.prm, geo, mode, ft)
    O.right_hand_side(st.position, sim.radius, st.pair_i, st.pair_j, geo, ft, sim.prm, L.ly, rate, sim.y0,
                      sim.stokes_diag, b)
    act = O.active_pairs(geo, st.pair_i, st.pair_j)
    t0 = time.perf_counter()
    O.block_preconditioner(geo, st.pair_i, st.pair_j, sim.stokes_diag, inv)
    t_prec = time.perf_counter() - t0
    rtol = sim.adapt[O.A_RTOL]
    U_prev = np.ascontiguousarray(np.concatenate([st.velocity, st.omega], axis=1))
    out = {"N": n, "unknowns": 6 * n, "active_pairs": int(len(act)), "rtol": rtol}
    U = U_prev.copy()
    t0 = time.perf_counter()
    it, res = O.pcg(U, b, geo, act, sim.stokes_diag, inv, rtol, 100000)
    out.update(cg_warm_s=time.perf_counter() - t0 + t_prec, cg_warm_iterations=it)
    U0 = np.zeros_like(U)
    t0 = time.perf_counter()
    it0, _ = O.pcg(U0, b, geo, act, sim.stokes_diag, inv, rtol, 100000)
    out.update(cg_cold_s=time.perf_counter() - t0 + t_prec, cg_cold_iterations=it0)
    t0 = time.perf_counter()
    r, c, v = O.assemble_matrix(geo, act, sim.stokes_diag)
    R = sp.csc_matrix((v, (r, c)), shape=(6 * n, 6 * n))
    out["assemble_s"] = time.perf_counter() - t0
    if direct:
        t0 = time.perf_counter()
        lu = spla.splu(R)
        x = lu.solve(b.ravel())
        out["splu_s"] = time.perf_counter() - t0
        out["splu_vs_cg_max_rel_diff"] = float(np.abs(x - U.ravel()).max() / np.abs(x).max())
    if True:
        try:
            from sksparse.cholmod import cholesky  # optional
            t0 = time.perf_counter()
            x2 = cholesky(R)(b.ravel())
            out["cholmod_s"] = time.perf_counter() - t0
            out["cholmod_vs_cg_max_rel_diff"] = float(np.abs(x2 - U.ravel()).max() / np.abs(x2).max())
        except ImportError:
            out["cholmod_s"] = None
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", default=["ss", "os005", "os1", "scale", "solvers"])
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "overdamped.json"))
    ap.add_argument("--direct-max-n", type=int, default=8000, help="largest N for the sparse LU")
    args = ap.parse_args()
    results: dict = {"benchmark": "overdamped"}
    rows = []
    spec = {"ss": (0.3, 0.5), "os005": (1.0, 2.0), "os1": (1.0, 1.0)}
    for kind in [k for k in ("ss", "os005", "os1") if k in args.only]:
        warm, measure = spec[kind]
        r = run_case(kind, 500, warm, measure)
        ips, spu = inertial_per_step(kind)
        r["inertial_s_per_step"] = ips
        r["inertial_steps_per_unit"] = spu
        r["inertial_s_per_unit"] = ips * spu
        r["speedup_vs_inertial"] = r["inertial_s_per_unit"] / r["s_per_unit"]
        rows.append(r)
    if rows:
        print(f"{'case':6} {'N':>5} {'steps':>6} {'wall s':>7} {'ms/step':>8} {'steps/unit':>10} {'s/unit':>8} "
              f"{'CG it':>6} {'solves':>6} {'inertial s/unit':>15} {'speed-up':>8}   split ms: nbr/asm/solve/rest")
        for r in rows:
            sp_ = r["split_s_per_step"]
            print(f"{r['case']:6} {r['N']:>5} {r['steps']:>6} {r['wall_s']:>7.1f} {1e3 * r['s_per_step']:>8.2f} "
                  f"{r['steps_per_unit']:>10.0f} {r['s_per_unit']:>8.2f} {r['cg_iterations_per_solve']:>6.1f} "
                  f"{r['solves_per_step']:>6.2f} {r['inertial_s_per_unit']:>15.0f} {r['speedup_vs_inertial']:>8.0f}"
                  f"   {1e3 * sp_['neighbours']:.3f}/{1e3 * sp_['assembly']:.2f}/{1e3 * sp_['solve']:.2f}/"
                  f"{1e3 * sp_['rest']:.2f}   ({r['unit']})")
        results["cases"] = rows
    if "scale" in args.only:
        srows = []
        for n, (warm, meas) in ((500, (0.05, 0.1)), (4000, (0.02, 0.03)), (32000, (0.005, 0.006))):
            srows.append(run_case("ss", n, warm, meas))
        ns = np.array([r["N"] for r in srows], float)
        tu = np.array([r["s_per_unit"] for r in srows])
        expo = float(np.polyfit(np.log(ns), np.log(tu), 1)[0])
        print(f"\n{'N':>6} {'s/unit strain':>13} {'ms/step':>8} {'steps/unit':>10} {'CG it':>6} {'RSS MB':>7}")
        for r in srows:
            print(f"{r['N']:>6} {r['s_per_unit']:>13.1f} {1e3 * r['s_per_step']:>8.2f} {r['steps_per_unit']:>10.0f} "
                  f"{r['cg_iterations_per_solve']:>6.1f} {r['peak_rss_mb']:>7.0f}")
        print(f"time per unit strain ~ N^{expo:.2f} (fit over N = 500 ... 32000; short stretches early in the run)")
        results["scaling"] = {"rows": srows, "exponent": expo}
    if "solvers" in args.only:
        # CHOLMOD (optional, scikit-sparse) is timed at every N; SciPy's LU up to --direct-max-n
        os.environ.setdefault("OMP_THREAD_LIMIT", "1")  # Debian's CHOLMOD ignores OMP_NUM_THREADS
        vrows = [solver_comparison(n, n <= args.direct_max_n) for n in (500, 2000, 8000, 32000)]
        print(f"\n{'N':>6} {'CG warm s':>9} {'(it)':>5} {'CG cold s':>9} {'(it)':>5} {'splu s':>8} {'cholmod s':>9}")
        for r in vrows:
            print(f"{r['N']:>6} {r['cg_warm_s']:>9.4f} {r['cg_warm_iterations']:>5} {r['cg_cold_s']:>9.4f} "
                  f"{r['cg_cold_iterations']:>5} {r.get('splu_s') or float('nan'):>8.3f} "
                  f"{r.get('cholmod_s') or float('nan'):>9.3f}")
        results["solvers"] = vrows
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=2, default=float) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
