"""Preconditioners for the overdamped resistance system R U = b, on states of the paper's OS case.

The systems: the paper's bidisperse seed configuration (N = 500, phi = 0.40, lambda = 1.4),
gamma0 = 0.1, omega = 0.1, mu_c = 0.5, overdamped (heun_events), repulsive Sr_repl = 1e-2
(``rep``) or adhesive A = F_r = 3e-4 (``adh``), taken after ``--cycles`` cycles (the adhesive
case has many frictional contacts by then, the hardest systems of the study). For each state
the system at the state and the one a step later (the step the scheme takes there) are
formed; the second is solved from the first's solution (the warm start the integrator uses)
and from zero (cold), to the CG tolerance of the scheme (1e-4) and to 1e-8, with:

- ``block-jacobi``: the matrix-free CG with factored 6x6 diagonal blocks (what rheodem uses);
- ``ilu(drop)``: SciPy's incomplete LU (``spilu``, drop tolerance 1e-2 / 1e-4, fill 10) of
  the assembled matrix as the preconditioner of SciPy's CG (an incomplete Cholesky is not in
  SciPy; ILU of this SPD matrix plays its part);
- ``amg``: pyamg's smoothed-aggregation AMG (V-cycle) as the preconditioner of its CG, with
  the six rigid modes per particle as the near-null space (skipped if pyamg is missing:
  ``pip install pyamg``);
- ``direct``: SciPy's sparse LU (``splu``) of the assembled matrix.

Reported per (state, method, start, tolerance): N, phi, case, CG iterations, set-up time
(factorisation / hierarchy; block factors for block-Jacobi), solve time, their sum, and the
same per step of the scheme when the set-up is reused for ``reuse`` = 8 steps, as the block
factors are (~2 solves per step). Peak RSS. Prints a table, writes
``benchmarks/results/preconditioners.json``.

    python benchmarks/bench_preconditioners.py                 # both cases, after 20 cycles (~3 min)
    python benchmarks/bench_preconditioners.py --cases adh --cycles 5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
SEED = HERE.parent.parent / "shared" / "configurations" / "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat"
FORCES = {"rep": {"repulsion": {"sr": 1e-2}},
          "adh": {"repulsion": {"force": 3e-4}, "attraction": {"hamaker": 3e-4}}}
REUSE = 8          # steps over which a set-up is reused (as the block factors are)
SOLVES_PER_STEP = 2.0


def case_config(case: str, cycles: float, seed_file: Path) -> dict:
    raw = {"system": {"configuration": str(seed_file), "configuration_axes": "hlgd"},
           "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 0.1, "cycles": cycles + 1},
           "contact": {"friction": 0.5},
           "integrator": {"type": "overdamped", "scheme": "heun_events"},
           "output": {"stress_samples_per_cycle": 100, "frames_per_cycle": 0, "checkpoint_interval": 1e9}}
    raw.update(FORCES[case])
    return raw


def systems(case: str, cycles: float, seed_file: Path):
    """(R0, b0, R1, b1, block-Jacobi pieces of system 1, pair count) after ``cycles`` cycles."""
    import scipy.sparse as sp

    from rheodem.integrators.overdamped import assembly as A
    from rheodem.integrators.overdamped import solver as S
    from rheodem.simulation import Simulation

    sim = Simulation(case_config(case, cycles, seed_file), "/tmp/rheodem-bench-prec-unused", quiet=True)
    st = sim.initial_state()
    sim.integrator.start(st)
    t_end = cycles * sim.schedule.unit_time
    while st.time < t_end * (1 - 1e-12):
        sim.integrator.advance(st, t_end, 10_000)
    s, box = sim.system, sim.system.box
    dt = float(sim.integrator.dt_cur)
    out = []
    for t in (st.time, st.time + dt):
        P, n = len(st.pair_i), st.n
        geo, mode, ft, _, _, _ = A.pair_scratch(P)
        none = np.zeros(0, np.int8)
        A.prepare_step(st.position, s.radius, s.species, s.coef, st.pair_i, st.pair_j, st.xi, st.frictional,
                       box.lx, box.ly, box.lz, box.offset(sim.flow.strain(t)), dt, s.prm, geo, mode, ft, none,
                       False, False)
        act = S.active_pairs(geo, st.pair_i, st.pair_j)
        b = np.zeros((n, 6))
        A.right_hand_side(st.position, s.radius, st.pair_i, st.pair_j, geo, ft, s.prm, box.ly,
                          sim.flow.rate(t), s.y0, s.stokes_diag, b, none, False)
        r, c, v = S.assemble_matrix(geo, act, s.stokes_diag)
        R = sp.coo_matrix((v, (r, c)), shape=(6 * n, 6 * n)).tocsr()
        out.append((R, b, geo, act, s.stokes_diag))
        # the step moves the particles with the affine flow (enough to change the system as a step does)
        st.position[:, 0] += sim.flow.rate(t) * dt * (st.position[:, 1] - s.y0)
    return out, len(st.pair_i), sim.system.phi


REPEAT = 5         # each timing: the fastest of REPEAT runs (the machine is shared)


def _timed(f):
    best, r = float("inf"), None
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        r = f()
        best = min(best, time.perf_counter() - t0)
    return r, best


def block_jacobi(sys1, x0, tol):
    from rheodem.integrators.overdamped import solver as S

    R, b, geo, act, diag = sys1
    n = b.shape[0]
    fac = np.zeros((n, 6, 6))
    S.factor_blocks(geo, act, diag, fac)          # compile outside the timing
    work = [np.empty((n, 6)) for _ in range(4)]
    _, t_setup = _timed(lambda: S.factor_blocks(geo, act, diag, fac))
    S.pcg_factored(x0.reshape(n, 6).copy(), b, geo, act, diag, fac, tol, 1, *work)

    def solve():
        U = x0.reshape(n, 6).copy()
        it, _ = S.pcg_factored(U, b, geo, act, diag, fac, tol, 100_000, *work)
        return it, U

    (it, U), t_solve = _timed(solve)
    return it, t_setup, t_solve, U.ravel()


def scipy_cg(R, b, x0, tol, M):
    import scipy.sparse.linalg as spl

    count = [0]

    def cb(_):
        count[0] += 1

    x, info = spl.cg(R, b.ravel(), x0=x0.copy(), rtol=tol, atol=0.0, M=M, maxiter=100_000, callback=cb)
    if info != 0:
        raise RuntimeError(f"CG did not converge (info {info})")
    return count[0], x


def ilu(R, b, x0, tol, drop):
    import scipy.sparse.linalg as spl

    fac, t_setup = _timed(lambda: spl.spilu(R.tocsc(), drop_tol=drop, fill_factor=10))
    M = spl.LinearOperator(R.shape, fac.solve)
    (it, x), t_solve = _timed(lambda: scipy_cg(R, b, x0, tol, M))
    return it, t_setup, t_solve, x


def amg(R, b, x0, tol):
    import pyamg

    n = R.shape[0] // 6
    B = np.kron(np.ones((n, 1)), np.eye(6))      # rigid translations and rotations per particle
    ml, t_setup = _timed(lambda: pyamg.smoothed_aggregation_solver(R, B=B, symmetry="symmetric"))
    M = ml.aspreconditioner(cycle="V")
    (it, x), t_solve = _timed(lambda: scipy_cg(R, b, x0, tol, M))
    return it, t_setup, t_solve, x


def direct(R, b):
    import scipy.sparse.linalg as spl

    lu, t_setup = _timed(lambda: spl.splu(R.tocsc()))
    x, t_solve = _timed(lambda: lu.solve(b.ravel()))
    return 0, t_setup, t_solve, x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="*", default=list(FORCES), choices=list(FORCES))
    ap.add_argument("--cycles", type=float, default=20.0, help="cycles run before the systems are taken")
    ap.add_argument("--seed-file", type=Path, default=SEED)
    ap.add_argument("--json", type=Path, default=HERE / "results" / "preconditioners.json")
    args = ap.parse_args()
    try:
        import pyamg  # noqa: F401
        have_amg = True
    except ImportError:
        have_amg = False
        print("pyamg not installed: AMG skipped (pip install pyamg)")
    rows = []
    for case in args.cases:
        (sys0, sys1), pairs, phi = systems(case, args.cycles, args.seed_file)
        R0, b0 = sys0[0], sys0[1]
        R1, b1 = sys1[0], sys1[1]
        import scipy.sparse.linalg as spl

        x_prev = spl.splu(R0.tocsc()).solve(b0.ravel())   # the previous step's solution
        x_ref = spl.splu(R1.tocsc()).solve(b1.ravel())
        n = b1.shape[0]
        for start, x0 in (("warm", x_prev), ("cold", np.zeros(6 * n))):
            for tol in (1e-4, 1e-8):
                methods = [("block-jacobi", lambda: block_jacobi(sys1, x0, tol)),
                           ("ilu(1e-2)", lambda: ilu(R1, b1, x0, tol, 1e-2)),
                           ("ilu(1e-4)", lambda: ilu(R1, b1, x0, tol, 1e-4))]
                if have_amg:
                    methods.append(("amg", lambda: amg(R1, b1, x0, tol)))
                if start == "cold" and tol == 1e-8:
                    methods.append(("direct", lambda: direct(R1, b1)))
                for name, f in methods:
                    it, t_setup, t_solve, x = f()
                    err = float(np.linalg.norm(x - x_ref) / np.linalg.norm(x_ref))
                    per_step = t_setup / REUSE + SOLVES_PER_STEP * t_solve
                    rows.append({"case": case, "n_particles": n, "volume_fraction": phi, "pairs": pairs,
                                 "nonzeros": int(R1.nnz), "cycles_before": args.cycles, "method": name,
                                 "start": start, "rtol": tol, "iterations": it, "setup_us": 1e6 * t_setup,
                                 "solve_us": 1e6 * t_solve, "per_step_us": 1e6 * per_step,
                                 "error_vs_direct": err})
    print(f"\n| case | N | phi | pairs | method | start | rtol | CG it | set-up us | solve us | "
          f"per step us (set-up/{REUSE} + {SOLVES_PER_STEP:g} solves) | rel. error vs LU |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['case']} | {r['n_particles']} | {r['volume_fraction']:.3f} | {r['pairs']} | {r['method']} | "
              f"{r['start']} | {r['rtol']:.0e} | {r['iterations']} | {r['setup_us']:.0f} | {r['solve_us']:.0f} | "
              f"{r['per_step_us']:.0f} | {r['error_vs_direct']:.1e} |")
    print(f"(each time: the fastest of {REPEAT} runs; per step: set-up reused {REUSE} steps, "
          f"{SOLVES_PER_STEP:g} solves per step)")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"benchmark": "preconditioners", "repeat": REPEAT, "reuse_steps": REUSE, "date": time.strftime("%Y-%m-%d %H:%M"),
                                     "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                                     "results": rows}, indent=1) + "\n")
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
