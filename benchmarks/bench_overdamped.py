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


def _advance_time(sim, st, duration):
    """Advance by ``duration`` on the schedule's grid (samples, frames, end): whole sample
    intervals, so the integrator's own clip points are respected."""
    sdt = sim.schedule.sample_dt
    t_stop = (np.floor(st.time / sdt + 1e-9) + max(1, round(duration / sdt))) * sdt
    while st.time < t_stop * (1 - 1e-12):
        sim.integrator.advance(st, t_stop, 10_000)


def split_step(sim, st) -> dict:
    """Component timings [s] on the state: neighbours (one rebuild), geometry+coefficients,
    right-hand side, preconditioner, one CG iteration, finish."""
    from rheodem.integrators.overdamped import assembly as A, solver as O
    from rheodem.model.neighbors import build_pairs

    s = sim.system
    L = s.box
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
    dt = max(sim.integrator.dt_cur, 1e-6)
    ns = np.zeros(0, np.int8)

    def tm(f, *a, k=20):
        f(*a)
        t0 = time.perf_counter()
        for _ in range(k):
            f(*a)
        return (time.perf_counter() - t0) / k

    res = {}
    rtol = sim.cfg["integrator"]["cg_tolerance"]
    res["rebuild"] = tm(build_pairs, st.position, s.radius, L.lx, L.ly, L.lz, delta, s.reach + s.skin, k=3)
    res["geometry"] = tm(A.prepare_step, st.position, s.radius, s.species, s.coef, st.pair_i, st.pair_j, st.xi,
                         st.frictional, L.lx, L.ly, L.lz, delta, dt, s.prm, geo, mode, ft, ns, False, False)
    res["rhs"] = tm(A.right_hand_side, st.position, s.radius, st.pair_i, st.pair_j, geo, ft, s.prm, L.ly, rate,
                    s.y0, s.stokes_diag, b, ns, False)
    res["preconditioner"] = tm(O.block_preconditioner, geo, st.pair_i, st.pair_j, s.stokes_diag, inv)
    act = O.active_pairs(geo, st.pair_i, st.pair_j)
    res["matvec"] = tm(O.resistance_matvec, U, geo, act, s.stokes_diag, out)
    O.pcg(np.zeros_like(U), b, geo, act, s.stokes_diag, inv, rtol, 3)  # load the kernel
    Uc = np.zeros_like(U)  # cold start: enough iterations to time one
    t0 = time.perf_counter()
    it, _ = O.pcg(Uc, b, geo, act, s.stokes_diag, inv, rtol, 100000)
    res["cg_iteration"] = (time.perf_counter() - t0) / max(it, 1)
    return res


def run_case(kind: str, n: int, warm: float, measure: float) -> dict:
    from rheodem.simulation import Simulation

    cfg = case_config(kind, n)
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st = sim.initial_state()
    unit = sim.schedule.unit_time  # time of a unit strain (SS) or a cycle (OS)
    _advance_time(sim, st, warm * unit)
    w0 = sim.integrator.work()
    steps0 = st.step
    t0 = time.perf_counter()
    _advance_time(sim, st, measure * unit)
    wall = time.perf_counter() - t0
    w1 = sim.integrator.work()
    d = {k: w1[k] - w0[k] for k in w1}
    steps = st.step - steps0
    split = split_step(sim, st)
    solves_per_step = d["solves"] / max(d["steps"], 1)
    iters = d["cg_iterations"] / max(d["solves"], 1)
    per_step = wall / steps
    est = {
        "neighbours": split["rebuild"] * d["list_builds"] / max(steps, 1),
        "assembly": split["geometry"] + solves_per_step * (split["rhs"] + split["preconditioner"]),
        "solve": solves_per_step * iters * split["cg_iteration"],
    }
    est["rest"] = max(per_step - sum(est.values()), 0.0)
    return {
        "case": kind, "N": n, "phi": round(sim.system.phi, 4), "steps": steps, "wall_s": wall,
        "s_per_step": per_step, "steps_per_unit": steps / measure, "s_per_unit": wall / measure,
        "unit": "cycle" if sim.flow.is_oscillatory else "unit strain",
        "scheme": sim.cfg["integrator"]["scheme"],
        "cg_iterations_per_solve": iters, "solves_per_step": solves_per_step, "rebuilds": int(d["list_builds"]),
        "split_s_per_step": est, "component_s": split,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def inertial_per_step(kind: str, n: int = 500, steps: int = 4000) -> tuple[float, float]:
    """Inertial time per step on the same case (dt = 2e-4) and its steps per unit."""
    from rheodem.simulation import Simulation

    cfg = case_config(kind, n)
    cfg["integrator"]["type"] = "inertial"
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st = sim.initial_state()
    sim.integrator.advance(st, np.inf, 200)
    t0 = time.perf_counter()
    sim.integrator.advance(st, np.inf, steps)
    return (time.perf_counter() - t0) / steps, sim.schedule.unit_time / sim.integrator.dt


def solver_comparison(n: int, direct: bool) -> dict:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from rheodem.integrators.overdamped import assembly as A, solver as O
    from rheodem.simulation import Simulation

    cfg = case_config("ss", n)
    sim = Simulation(cfg, "/tmp/rheodem-bench-unused", quiet=True)
    st = sim.initial_state()
    _advance_time(sim, st, 0.02 * sim.schedule.unit_time)  # a sheared state with contacts
    s = sim.system
    L = s.box
    ns = np.zeros(0, np.int8)
    P, nn = len(st.pair_i), st.n
    geo = np.zeros((P, O.N_GEO))
    mode = np.zeros(P, np.int8)
    ft = np.zeros((P, 3))
    inv = np.zeros((nn, 6, 6))
    b = np.zeros((nn, 6))
    delta = L.offset(sim.flow.strain(st.time))
    rate = sim.flow.rate(st.time)
    A.prepare_step(st.position, s.radius, s.species, s.coef, st.pair_i, st.pair_j, st.xi, st.frictional,
                   L.lx, L.ly, L.lz, delta, sim.integrator.dt_cur, s.prm, geo, mode, ft, ns, False, False)
    A.right_hand_side(st.position, s.radius, st.pair_i, st.pair_j, geo, ft, s.prm, L.ly, rate, s.y0,
                      s.stokes_diag, b, ns, False)
    act = O.active_pairs(geo, st.pair_i, st.pair_j)
    t0 = time.perf_counter()
    O.block_preconditioner(geo, st.pair_i, st.pair_j, s.stokes_diag, inv)
    t_prec = time.perf_counter() - t0
    rtol = sim.cfg["integrator"]["cg_tolerance"]
    U_prev = np.ascontiguousarray(np.concatenate([st.velocity, st.omega], axis=1))
    out = {"N": n, "unknowns": 6 * n, "active_pairs": int(len(act)), "rtol": rtol}
    U = U_prev.copy()
    t0 = time.perf_counter()
    it, res = O.pcg(U, b, geo, act, s.stokes_diag, inv, rtol, 100000)
    out.update(cg_warm_s=time.perf_counter() - t0 + t_prec, cg_warm_iterations=it)
    U0 = np.zeros_like(U)
    t0 = time.perf_counter()
    it0, _ = O.pcg(U0, b, geo, act, s.stokes_diag, inv, rtol, 100000)
    out.update(cg_cold_s=time.perf_counter() - t0 + t_prec, cg_cold_iterations=it0)
    t0 = time.perf_counter()
    r, c, v = O.assemble_matrix(geo, act, s.stokes_diag)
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
