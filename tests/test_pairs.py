"""The pair loop: conservation, Lees–Edwards image velocity, Coulomb saturation, stresslets."""

import numpy as np
import pytest

from rheodem.model.box import Box
from rheodem.model.forces.contact import contact_pair
from rheodem.model.forces.lubrication import coefficient_table
from rheodem.model.forces.pairs import N_STATS, P_REACH, pair_forces
from rheodem.model.neighbors import build_pairs
from rheodem.model.packing import random_packing
from rheodem.model.system import pair_parameters
from engine_helpers import small_config


def _all_forces(pos, vel, omg, radius, box, strain, rate, cfg):
    species_radii, species = np.unique(radius, return_inverse=True)
    coef = coefficient_table(species_radii)
    prm = pair_parameters(cfg)
    delta = box.offset(strain)
    pi, pj = build_pairs(pos, radius, box.lx, box.ly, box.lz, delta, prm[P_REACH] + 0.3)
    n = len(pos)
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    stress = np.zeros((6, 3, 3))
    stats = np.zeros(N_STATS)
    xi = np.random.default_rng(0).normal(scale=1e-4, size=(len(pi), 3))
    fric = np.ones(len(pi), np.int8)
    pair_forces(pos, vel, omg, radius, species.astype(np.int64), coef, pi, pj, xi, fric,
                box.lx, box.ly, box.lz, delta, rate, 2e-4, prm, force, torque,
                np.zeros_like(xi), np.zeros_like(fric), True, stress, stats)
    return force, torque, stress, stats


def _dense_random_state(seed=3):
    pk = random_packing(200, 0.5, 1.4, 0.5, seed=seed)
    rng = np.random.default_rng(seed)
    pos = pk.positions + rng.normal(scale=0.05, size=pk.positions.shape)  # create overlaps
    pos -= pk.box.lengths * np.floor(pos / pk.box.lengths)
    vel = rng.normal(size=pos.shape)
    omg = rng.normal(size=pos.shape)
    return pk, pos, vel, omg


def test_pair_forces_sum_to_zero():
    cfg = small_config(repulsion={"force": 0.5}, attraction={"hamaker": 0.01})
    pk, pos, vel, omg = _dense_random_state()
    force, torque, stress, stats = _all_forces(pos, vel, omg, pk.radii, pk.box, 0.37, 0.01, cfg)
    assert stats[1] > 10  # there are contacts
    scale = np.abs(force).max()
    assert np.abs(force.sum(axis=0)).max() < 1e-10 * scale * len(pos)


def test_galilean_invariance_of_pair_forces():
    """Adding a uniform velocity to every particle changes no pair force (v = u_i - u_j)."""
    cfg = small_config()
    pk, pos, vel, omg = _dense_random_state(4)
    f1, t1, *_ = _all_forces(pos, vel, omg, pk.radii, pk.box, 0.2, 0.01, cfg)
    f2, t2, *_ = _all_forces(pos, vel + np.array([0.3, -1.0, 2.0]), omg, pk.radii, pk.box, 0.2, 0.01, cfg)
    assert np.allclose(f1, f2, rtol=1e-10, atol=1e-9)
    assert np.allclose(t1, t2, rtol=1e-10, atol=1e-9)


def test_lees_edwards_image_velocity():
    """A pair straddling the sheared boundary, both moving affinely: same force as the same
    pair inside the box. The image velocity jump is what makes them equal."""
    cfg = small_config()
    box = Box(12.0, 12.0, 12.0)
    radius = np.array([1.0, 1.0])
    rate = 0.7
    strain = 0.31
    sep = np.array([1.2, 1.5, 0.4])
    y0 = 6.0

    def forces(yi):
        pos = np.array([[5.0, yi, 6.0], [5.0 + sep[0], yi + sep[1], 6.0 + sep[2]]])
        delta = box.offset(strain)
        # put j back in the box through the Lees–Edwards boundary if needed
        vel = np.zeros((2, 3))
        vel[:, 0] = rate * (pos[:, 1] - y0)
        if pos[1, 1] >= box.ly:
            pos[1, 1] -= box.ly
            pos[1, 0] -= delta
            vel[1, 0] -= rate * box.ly
        pos[:, 0] %= box.lx
        f, t, s, st = _all_forces(pos, vel, np.zeros((2, 3)), radius, box, strain, rate, cfg)
        return f

    inside = forces(3.0)
    across = forces(11.0)
    assert np.abs(inside).max() > 0
    assert np.allclose(inside, across, rtol=1e-10)


def test_coulomb_saturation_and_stick():
    n = np.array([1.0, 0.0, 0.0])
    kn, kt, mu, dt = 1e4, 2e4 / 7, 0.5, 1e-3
    h = -1e-3  # |F_n| = 10
    slip = np.array([0.0, 0.2, 0.0])  # tangential sliding velocity (u_i - u_j)
    xi = np.zeros(3)
    was = 1
    fts = []
    for _ in range(200):
        out = contact_pair(h, 1.0, 1.0, *n, *slip, 0, 0, 0, 0, 0, 0, *xi, was, kn, kt, 0.0, mu, 0.0, True, dt)
        ft = np.array(out[3:6])
        xi = np.array(out[6:9])
        fts.append(ft)
    # stick: spring grows linearly while below the bound
    assert np.allclose(fts[0], -kt * slip * dt)
    # saturated at mu |F_n|, opposing the slip
    assert np.linalg.norm(fts[-1]) == pytest.approx(mu * kn * abs(h), rel=1e-12)
    assert fts[-1][1] < 0
    assert np.allclose(xi, -fts[-1] / kt)


def test_first_frictional_step_has_no_tangential_force():
    n = np.array([0.0, 1.0, 0.0])
    out = contact_pair(-1e-3, 1.0, 1.0, *n, 0.5, 0, 0, 0, 0, 0, 0, 0, 0, 1e-3, 0, 0, 0,
                       1e4, 3e3, 0.0, 0.5, 0.0, True, 1e-3)
    assert out[9] == 1
    assert out[3:9] == (0.0,) * 6


def test_rolling_pair_has_no_slip():
    """Two touching spheres rolling on each other: the tangential spring does not grow."""
    n = np.array([1.0, 0.0, 0.0])
    ai, aj = 1.0, 1.4
    wi = np.array([0.0, 0.0, 0.3])
    # contact-point velocities equal: u_i + w_i x (a_i n) = u_j + w_j x (-a_j n), with u_j = 0
    wj = np.array([0.0, 0.0, -0.3 * ai / aj])
    ui = -np.cross(wi, ai * n) + np.cross(wj, -aj * n)
    out = contact_pair(-1e-4, ai, aj, *n, *ui, *wi, *wj, 0, 0, 0, 1, 1e4, 3e3, 0.0, 0.5, 0.0, True, 1e-3)
    assert np.allclose(out[3:9], 0.0, atol=1e-15)


def test_contact_stresslet_sign_and_pressure():
    """Repulsive overlaps give a positive particle pressure -tr(S)/3 (compressive)."""
    cfg = small_config()
    pk, pos, vel, omg = _dense_random_state(5)
    _, _, stress, stats = _all_forces(pos, np.zeros_like(vel), np.zeros_like(omg), pk.radii, pk.box, 0.0, 0.0, cfg)
    assert -np.trace(stress[2]) / 3 > 0
