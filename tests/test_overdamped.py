"""Overdamped integrator: SPD resistance, force balance, analytic approach, St -> 0 limit,
restart, time-step convergence."""

import json

import numpy as np
import pytest

from rheodem.model.forces.lubrication import coefficient_table
from rheodem.model.forces.pairs import N_STATS, pair_forces
from rheodem.integrators.overdamped.assembly import MODE_STICK, prepare_step, right_hand_side
from rheodem.integrators.overdamped.solver import (N_GEO, active_pairs, block_preconditioner, pcg,
                                                   resistance_matvec)
from rheodem.model.neighbors import build_pairs
from rheodem.model.packing import random_packing
from rheodem.simulation import Simulation
from rheodem.model.system import pair_parameters
from engine_helpers import lubrication_approach_time, small_config

NO_STATUS = np.zeros(0, np.int8)  # the kernels' "pairs interact within their cutoffs" mode


def _system(n=40, phi=0.45, seed=2, squeeze=0.03, friction=0.5):
    pk = random_packing(n, phi, 1.4, 0.5, seed=seed)
    rng = np.random.default_rng(seed)
    pos = pk.positions + rng.normal(scale=squeeze, size=pk.positions.shape)
    pos -= pk.box.lengths * np.floor(pos / pk.box.lengths)
    cfg = small_config(contact={"friction": friction}, repulsion={"sr": 0.1}, attraction={"hamaker": 1e-3})
    prm = pair_parameters(cfg)
    radius = pk.radii
    species_radii, species = np.unique(radius, return_inverse=True)
    coef = coefficient_table(species_radii)
    L = pk.box.lx
    pi, pj = build_pairs(pos, radius, L, L, L, 0.0, prm[14] + 0.3)
    xi = rng.normal(scale=1e-5, size=(len(pi), 3))
    fric = np.ones(len(pi), np.int8)
    geo = np.zeros((len(pi), N_GEO))
    mode = np.zeros(len(pi), np.int8)
    ft = np.zeros((len(pi), 3))
    delta = pk.box.offset(0.3)
    prepare_step(pos, radius, species.astype(np.int64), coef, pi, pj, xi, fric, L, L, L, delta, 1e-2, prm,
                 geo, mode, ft, NO_STATUS, False, False)
    sd = np.empty((n, 6))
    sd[:, :3] = (6 * np.pi * radius)[:, None]
    sd[:, 3:] = (8 * np.pi * radius**3)[:, None]
    return dict(pos=pos, radius=radius, species=species.astype(np.int64), coef=coef, prm=prm, pi=pi, pj=pj,
                geo=geo, mode=mode, ft=ft, sd=sd, L=L, delta=delta, xi=xi, fric=fric)


def _dense(s):
    n = len(s["pos"])
    R = np.zeros((6 * n, 6 * n))
    out = np.zeros((n, 6))
    for k in range(6 * n):
        e = np.zeros((n, 6))
        e.flat[k] = 1.0
        resistance_matvec(e, s["geo"], active_pairs(s["geo"], s["pi"], s["pj"]), s["sd"], out)
        R[:, k] = out.ravel()
    return R


def test_resistance_is_symmetric_positive_definite_and_preconditioner_exact():
    s = _system()
    assert (s["mode"] == MODE_STICK).any()  # implicit tangential springs are in the matrix
    R = _dense(s)
    assert np.allclose(R, R.T, rtol=1e-12, atol=1e-9 * np.abs(R).max())
    assert np.linalg.eigvalsh(0.5 * (R + R.T)).min() > 0
    n = len(s["pos"])
    inv = np.zeros((n, 6, 6))
    block_preconditioner(s["geo"], s["pi"], s["pj"], s["sd"], inv)
    for i in range(n):
        blk = R[6 * i:6 * i + 6, 6 * i:6 * i + 6]
        assert np.allclose(inv[i] @ blk, np.eye(6), atol=1e-8)


def test_linear_pair_terms_equal_the_lubrication_kernel():
    """Without springs, R U is minus the lubrication + Stokes forces of the explicit kernel."""
    s = _system(friction=0.0, squeeze=0.0)
    s["geo"][:, 14:16] = 0.0  # drop the implicit springs
    n = len(s["pos"])
    rng = np.random.default_rng(0)
    U = rng.normal(size=(n, 6))
    out = np.zeros((n, 6))
    resistance_matvec(U, s["geo"], active_pairs(s["geo"], s["pi"], s["pj"]), s["sd"], out)
    cfg = small_config(contact={"friction": 0.0, "kn": 1e-300})
    prm = pair_parameters(cfg)
    f = -s["sd"][:, :3] * U[:, :3]
    t = -s["sd"][:, 3:] * U[:, 3:]
    xi = np.zeros((len(s["pi"]), 3))
    fr = np.zeros(len(s["pi"]), np.int8)
    pair_forces(s["pos"], np.ascontiguousarray(U[:, :3]), np.ascontiguousarray(U[:, 3:]), s["radius"],
                s["species"], s["coef"], s["pi"], s["pj"], xi, fr, s["L"], s["L"], s["L"], s["delta"], 0.0, 1e-3,
                prm, f, t, xi.copy(), fr.copy(), False, np.zeros((6, 3, 3)), np.zeros(N_STATS))
    assert np.allclose(out[:, :3], -f, rtol=1e-10, atol=1e-10)
    assert np.allclose(out[:, 3:], -t, rtol=1e-10, atol=1e-10)


def test_solve_satisfies_force_balance():
    s = _system()
    n = len(s["pos"])
    b = np.zeros((n, 6))
    right_hand_side(s["pos"], s["radius"], s["pi"], s["pj"], s["geo"], s["ft"], s["prm"], s["L"], 0.01,
                    0.5 * s["L"], s["sd"], b, NO_STATUS, False)
    inv = np.zeros((n, 6, 6))
    block_preconditioner(s["geo"], s["pi"], s["pj"], s["sd"], inv)
    U = np.zeros((n, 6))
    it, res = pcg(U, b, s["geo"], active_pairs(s["geo"], s["pi"], s["pj"]), s["sd"], inv, 1e-10, 10000)
    out = np.zeros((n, 6))
    resistance_matvec(U, s["geo"], active_pairs(s["geo"], s["pi"], s["pj"]), s["sd"], out)
    assert res <= 1e-10
    # total force and torque on every particle (drag + pairs + explicit) vanish
    assert np.abs(out - b).max() <= 1e-9 * np.abs(b).max()
    # direct dense solve agrees
    Ud = np.linalg.solve(_dense(s), b.ravel()).reshape(n, 6)
    assert np.allclose(U, Ud, rtol=1e-5, atol=1e-6 * np.abs(Ud).max())  # cond(R) ~ 1e4-1e5


def test_pair_under_constant_force_follows_the_lubrication_law():
    """No inertia: the pair's approach matches the quasi-static law up to the Euler step error."""
    radius = np.ones(2)
    coef = coefficient_table(np.array([1.0]))
    prm = pair_parameters(small_config())
    L = 30.0
    h0, F, dt = 0.15, 1.0, 2e-3
    pos = np.array([[10.0, 10.0, 10.0], [10.0, 10.0, 12.0 + h0]])
    pi = np.array([0], np.int32)
    pj = np.array([1], np.int32)
    sd = np.full((2, 6), 6 * np.pi)
    sd[:, 3:] = 8 * np.pi
    geo = np.zeros((1, N_GEO))
    mode = np.zeros(1, np.int8)
    ft = np.zeros((1, 3))
    inv = np.zeros((2, 6, 6))
    U = np.zeros((2, 6))
    b = np.zeros((2, 6))
    b[0, 2], b[1, 2] = F, -F
    t, checks = 0.0, {0.1: None, 0.05: None, 0.02: None}
    while True:
        prepare_step(pos, radius, np.zeros(2, np.int64), coef, pi, pj, np.zeros((1, 3)), np.zeros(1, np.int8),
                     L, L, L, 0.0, dt, prm, geo, mode, ft, NO_STATUS, False, False)
        block_preconditioner(geo, pi, pj, sd, inv)
        pcg(U, b, geo, active_pairs(geo, pi, pj), sd, inv, 1e-12, 100)
        pos[:, 2] += U[:, 2] * dt
        t += dt
        h = pos[1, 2] - pos[0, 2] - 2.0
        for target in checks:
            if checks[target] is None and h <= target:
                checks[target] = t
        if h <= 0.02:
            break
    for target, t_num in checks.items():
        assert t_num == pytest.approx(lubrication_approach_time(h0, target, F), rel=2e-3)


def _od_config(**kw):
    base = dict(system={"n_particles": 60, "volume_fraction": 0.40},
                flow={"shear_rate": 0.01, "strain": 0.05},
                integrator={"type": "overdamped"},
                output={"stress_samples_per_unit_strain": 200, "frames_per_unit_strain": 40})
    for k, v in kw.items():
        base.setdefault(k, {}).update(v)
    return small_config(**base)


def test_isolated_spheres_affine_and_spinning(tmp_path):
    cfg = _od_config(system={"n_particles": 12, "volume_fraction": 0.002, "size_ratio": 1.0},
                     flow={"shear_rate": 0.5, "strain": 2.0})
    sim = Simulation(cfg, tmp_path / "r", quiet=True)
    st = sim.run()
    assert np.allclose(st.omega[:, 2], -0.25, rtol=1e-7)
    assert np.allclose(st.velocity[:, 0], 0.5 * (st.position[:, 1] - sim.system.y0), rtol=1e-7, atol=1e-7)
    d = np.genfromtxt(tmp_path / "r" / "stress.csv", delimiter=",", names=True)
    assert np.allclose(d["sxy"] / d["rate"], 1 + 2.5 * sim.system.phi, rtol=1e-6)


def test_overdamped_restart_equals_uninterrupted(tmp_path):
    cfg = _od_config(contact={"friction": 0.5}, repulsion={"sr": 0.1})
    a = Simulation(cfg, tmp_path / "a", quiet=True).run()
    part = Simulation(cfg, tmp_path / "b", quiet=True)
    # half-way (the steady-shear default, heun_events, takes ~20 steps here; Euler took ~75)
    part.run(stop_at_step=max(a.step // 2, 1))
    assert json.loads((tmp_path / "b" / "run.json").read_text())["status"] == "stopped"
    b = Simulation(cfg, tmp_path / "b", quiet=True).run(resume=True)
    assert np.array_equal(a.position, b.position)
    assert (tmp_path / "a" / "stress.csv").read_text() == (tmp_path / "b" / "stress.csv").read_text()


def test_overdamped_time_step_convergence(tmp_path):
    """Fixed steps, a dense case with contacts. Euler: the stress error halves with dt
    (first order); Heun: about ten times smaller at every dt and falling faster
    (second order); with friction both still converge."""
    dts = (0.2, 0.1, 0.05, 0.025, 0.00625)
    errors = {}
    for scheme in ("euler", "heun"):
        for friction in (0.0, 0.5):
            sig = {}
            for dt in dts:
                cfg = _od_config(system={"volume_fraction": 0.5}, flow={"strain": 0.05},
                                 integrator={"adaptive": False, "dt": dt, "cg_tolerance": 1e-11, "scheme": scheme},
                                 contact={"friction": friction},
                                 output={"stress_samples_per_unit_strain": 100, "frames_per_unit_strain": 10})
                out = tmp_path / f"{scheme}-{friction}-{dt}"
                Simulation(cfg, out, quiet=True).run()
                d = np.genfromtxt(out / "stress.csv", delimiter=",", names=True)
                assert d["n_contacts"].max() > 0
                sig[dt] = d["sxy"]
            ref = sig[dts[-1]]
            e = [np.abs(sig[dt] - ref).max() / np.abs(ref).max() for dt in dts[:-1]]
            errors[scheme, friction] = e
            assert e[-1] < 0.1 * e[0] and e[-1] < 1e-3
    for coarse, fine in zip(errors["euler", 0.0], errors["euler", 0.0][1:]):
        assert fine < 0.6 * coarse
    for h, eu in zip(errors["heun", 0.0], errors["euler", 0.0]):
        assert h < 0.2 * eu
    assert errors["heun", 0.0][-1] < errors["heun", 0.0][0] / 15


def test_inertial_converges_to_overdamped_as_stokes_number_vanishes(tmp_path):
    """Same short case: the inertial stress approaches the overdamped one linearly in St."""
    common = dict(system={"n_particles": 60, "volume_fraction": 0.40, "size_ratio": 1.0},
                  flow={"shear_rate": 0.01, "strain": 0.02},
                  contact={"friction": 0.0},
                  output={"stress_samples_per_unit_strain": 500, "frames_per_unit_strain": 0})
    od = _od_config(**common, integrator={"type": "overdamped", "max_displacement": 2e-4})
    Simulation(od, tmp_path / "od", quiet=True).run()
    ref = np.genfromtxt(tmp_path / "od" / "stress.csv", delimiter=",", names=True)
    errs = []
    for rho in (1.0, 0.25):
        cfg = small_config(**common, integrator={"type": "inertial", "density": rho, "dt": 2e-4 * rho})
        Simulation(cfg, tmp_path / f"in{rho}", quiet=True).run()
        d = np.genfromtxt(tmp_path / f"in{rho}" / "stress.csv", delimiter=",", names=True)
        late = d["t"] > 0.5 * d["t"][-1]  # after the inertial start-up transient
        assert np.allclose(d["t"][late], ref["t"][late])
        errs.append(np.abs(d["sxy"][late] - ref["sxy"][late]).max() / np.abs(ref["sxy"][late]).max())
    assert errs[1] < 0.6 * errs[0]
    assert errs[1] < 0.05


def test_assembled_matrix_equals_matrix_free_operator():
    from rheodem.integrators.overdamped.solver import assemble_matrix
    import scipy.sparse as sp
    s = _system()
    n = len(s["pos"])
    r, c, v = assemble_matrix(s["geo"], active_pairs(s["geo"], s["pi"], s["pj"]), s["sd"])
    R = sp.coo_matrix((v, (r, c)), shape=(6 * n, 6 * n)).toarray()
    assert np.allclose(R, _dense(s), rtol=1e-12, atol=1e-12 * np.abs(R).max())
