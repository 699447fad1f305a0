"""End-to-end physics of the inertial engine: single sphere in shear, dilute viscosity,
two-sphere lubrication approach, exact restart, time-step convergence."""

import json

import numpy as np
import pytest

from rheodem.model.forces.lubrication import coefficient_table
from rheodem.model.forces.pairs import N_STATS, pair_forces
from rheodem.model.forces.stokes import stokes_drag
from rheodem.simulation import Simulation
from rheodem.model.system import pair_parameters
from engine_helpers import lubrication_approach_time, small_config


def _read(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def test_isolated_spheres_move_affinely_and_spin_at_minus_half_rate(tmp_path):
    """Dilute spheres released with zero spin spin up to -gamma_dot/2 and keep u = U_inf,
    including those that cross the sheared boundary (the velocity jump)."""
    cfg = small_config(system={"n_particles": 12, "volume_fraction": 0.002, "size_ratio": 1.0},
                       flow={"shear_rate": 0.5, "strain": 3.0},
                       integrator={"dt": 1e-3},
                       output={"stress_samples_per_unit_strain": 10, "frames_per_unit_strain": 1})
    sim = Simulation(cfg, tmp_path / "run", quiet=True)
    st = sim.run()
    rate = 0.5
    assert np.allclose(st.omega[:, 2], -rate / 2, rtol=1e-9)
    assert np.allclose(st.omega[:, :2], 0.0, atol=1e-12)
    affine = rate * (st.position[:, 1] - sim.system.y0)
    assert np.allclose(st.velocity[:, 0], affine, rtol=1e-9, atol=1e-9)
    assert np.allclose(st.velocity[:, 1:], 0.0, atol=1e-12)
    # some spheres crossed the Lees–Edwards boundary (unwrapped y differs by a box)
    crossed = np.abs(st.unwrapped[:, 1] - st.position[:, 1]) > 0.5 * sim.system.box.ly
    assert crossed.any() or np.abs(st.unwrapped[:, 0] - st.position[:, 0]).max() > sim.system.box.lx


def test_dilute_suspension_einstein_viscosity(tmp_path):
    """phi -> 0: eta_r -> 1 + 2.5 phi (lubrication negligible)."""
    cfg = small_config(system={"n_particles": 50, "volume_fraction": 0.01, "size_ratio": 1.0},
                       flow={"shear_rate": 0.01, "strain": 0.01},
                       output={"stress_samples_per_unit_strain": 1000, "frames_per_unit_strain": 0})
    sim = Simulation(cfg, tmp_path / "run", quiet=True)
    sim.run()
    d = _read(tmp_path / "run" / "stress.csv")
    eta = d["sxy"] / d["rate"]
    assert eta.mean() == pytest.approx(1 + 2.5 * 0.01, rel=2e-3)
    assert d["sxy_stokes"][0] / 0.01 == pytest.approx(1.025, rel=1e-12)
    # contributions add up to the total
    parts = sum(d[f"sxy_{c}"] for c in ("stokes", "lubrication", "contact_normal", "contact_tangential",
                                         "repulsion", "attraction"))
    assert np.allclose(parts, d["sxy"], rtol=1e-8, atol=1e-12)


def test_two_spheres_approach_under_constant_force():
    """Velocity-Verlet with the engine's kernels plus a constant external force follows the
    analytic lubrication approach law (inertial lag << the approach time)."""
    radius = np.array([1.0, 1.0])
    coef = coefficient_table(np.array([1.0]))
    cfg = small_config(contact={"kn": 1e4})
    prm = pair_parameters(cfg)
    L = 30.0
    h0, F = 0.15, 1.0
    pos = np.array([[10.0, 10.0, 10.0], [10.0, 10.0, 12.0 + h0]])
    vel = np.zeros((2, 3))
    omg = np.zeros((2, 3))
    pi = np.array([0], np.int32)
    pj = np.array([1], np.int32)
    xi = np.zeros((1, 3))
    fr = np.zeros(1, np.int8)
    m = 4 / 3 * np.pi
    dt = 2e-4
    ext = np.array([[0, 0, F], [0, 0, -F]])

    def accel(p, v, w):
        f = np.zeros((2, 3))
        t = np.zeros((2, 3))
        stokes_drag(p, v, w, radius, 0.0, 0.0, 1.0, f, t)
        pair_forces(p, v, w, radius, np.zeros(2, np.int64), coef, pi, pj, xi, fr, L, L, L, 0.0, 0.0, dt,
                    prm, f, t, np.zeros_like(xi), np.zeros_like(fr), False, np.zeros((6, 3, 3)), np.zeros(N_STATS))
        return (f + ext) / m

    acc = accel(pos, vel, omg)
    t = 0.0
    checks = {0.1: None, 0.05: None, 0.02: None}
    while True:
        pos = pos + dt * vel + 0.5 * dt**2 * acc
        vstar = vel + 0.5 * dt * acc
        new = accel(pos, vstar, omg)
        vel = vel + 0.5 * dt * (acc + new)
        acc = new
        t += dt
        h = pos[1, 2] - pos[0, 2] - 2.0
        for target in checks:
            if checks[target] is None and h <= target:
                checks[target] = t
        if h <= 0.02:
            break
    tau = m / (6 * np.pi)  # inertial relaxation time, the size of the lag
    for target, t_num in checks.items():
        t_ref = lubrication_approach_time(h0, target, F)
        assert t_num == pytest.approx(t_ref, abs=2 * tau + 0.01 * t_ref)


def test_restart_equals_uninterrupted_run(tmp_path):
    cfg = small_config(system={"n_particles": 80, "volume_fraction": 0.45},
                       flow={"shear_rate": 0.05, "strain": 0.02},
                       contact={"friction": 0.5},
                       repulsion={"sr": 0.1},
                       attraction={"hamaker": 1e-3},
                       output={"stress_samples_per_unit_strain": 5000, "frames_per_unit_strain": 500})
    whole = Simulation(cfg, tmp_path / "whole", quiet=True)
    a = whole.run()
    part = Simulation(cfg, tmp_path / "part", quiet=True)
    part.run(stop_at_step=777)
    meta = json.loads((tmp_path / "part" / "run.json").read_text())
    assert meta["status"] == "stopped"
    # simulate output written after the checkpoint by a run that was then killed
    with open(tmp_path / "part" / "stress.csv", "a") as fh:
        fh.write("999999,1,2,3\n")
    resumed = Simulation(cfg, tmp_path / "part", quiet=True)
    b = resumed.run(resume=True)
    assert np.array_equal(a.position, b.position)
    assert np.array_equal(a.velocity, b.velocity)
    assert np.array_equal(a.xi, b.xi)
    assert (tmp_path / "whole" / "stress.csv").read_text() == (tmp_path / "part" / "stress.csv").read_text()
    assert (tmp_path / "whole" / "stress_tensors.csv").read_text() == \
        (tmp_path / "part" / "stress_tensors.csv").read_text()
    import gsd.hoomd
    with gsd.hoomd.open(tmp_path / "whole" / "trajectory.gsd") as fa, \
            gsd.hoomd.open(tmp_path / "part" / "trajectory.gsd") as fb:
        assert len(fa) == len(fb)
        assert np.array_equal(fa[-1].log["particles/position64"], fb[-1].log["particles/position64"])


def test_time_step_convergence(tmp_path):
    """The stress signal converges as dt -> 0 (differences shrink at least linearly)."""
    sig = {}
    for dt in (2e-4, 1e-4, 5e-5):
        cfg = small_config(system={"n_particles": 80, "volume_fraction": 0.45},
                           flow={"shear_rate": 0.05, "strain": 0.01},
                           integrator={"dt": dt},
                           output={"stress_samples_per_unit_strain": 1000, "frames_per_unit_strain": 0})
        Simulation(cfg, tmp_path / f"dt{dt}", quiet=True).run()
        d = _read(tmp_path / f"dt{dt}" / "stress.csv")
        sig[dt] = d["sxy"]
    e1 = np.abs(sig[2e-4] - sig[5e-5]).max()
    e2 = np.abs(sig[1e-4] - sig[5e-5]).max()
    assert e1 > 0
    assert e2 < 0.6 * e1
    assert np.abs(sig[1e-4] - sig[5e-5]).max() < 1e-2 * np.abs(sig[5e-5]).max()


def test_oscillatory_schedule_and_outputs(tmp_path):
    cfg = small_config(system={"n_particles": 60, "volume_fraction": 0.3},
                       flow={"type": "oscillatory", "strain_amplitude": 0.02, "angular_frequency": 50.0,
                             "cycles": 2},
                       integrator={"dt": 2e-4},
                       output={"stress_samples_per_cycle": 40, "frames_per_cycle": 4})
    sim = Simulation(cfg, tmp_path / "os", quiet=True)
    sim.run()
    d = _read(tmp_path / "os" / "stress.csv")
    period = 2 * np.pi / 50.0
    assert len(d) == 81
    assert d["t"][-1] == pytest.approx(2 * period, rel=1e-12)
    assert np.allclose(d["strain"], 0.02 * np.sin(50.0 * d["t"]), atol=1e-15)
    assert d["strain_total"][-1] == pytest.approx(8 * 0.02, rel=1e-6)
    import gsd.hoomd
    with gsd.hoomd.open(tmp_path / "os" / "trajectory.gsd") as f:
        assert len(f) == 9  # t = 0 and 4 frames per cycle
        cycles = [fr.log["rheodem/cycle"][0] for fr in f]
        assert np.allclose(cycles, np.arange(9) / 4)
        box = f[2].configuration.box
        assert box[3] == pytest.approx(0.02 * np.sin(50.0 * period / 2), abs=1e-12)


def test_trajectory_and_checkpoint_carry_the_run_metadata(tmp_path):
    import gsd.hoomd

    cfg = small_config(flow={"strain": 0.001})
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    with gsd.hoomd.open(tmp_path / "r" / "trajectory.gsd") as f:
        meta = json.loads(bytes(f[0].log["rheodem/run_json"]))
        assert f[0].configuration.box[3] == 0.0
        assert np.allclose(f[0].particles.diameter / 2, np.round(f[0].particles.diameter / 2, 5))
    assert meta["config"] == json.loads(json.dumps(cfg))
    assert meta["seed"] == cfg["system"]["seed"] and "stokes_number" in meta["groups"]
    assert meta["rheodem_version"]
    from rheodem.storage.checkpoint import CheckpointStore

    ck = CheckpointStore(tmp_path / "r").load()
    assert json.loads(ck.meta["header"])["seed"] == cfg["system"]["seed"]
    assert ck.config_json is not None and json.loads(ck.config_json) == json.loads(json.dumps(cfg))
