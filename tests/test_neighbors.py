"""Lees–Edwards minimum image and the Verlet list against brute force."""

import itertools

import numpy as np
import pytest

from rheodem.model.box import Box, minimum_image, wrap_positions
from rheodem.model.neighbors import brute_force_pairs, build_pairs, find_pairs, list_is_stale


def _true_min_image(d, box, delta):
    """Shortest of all 27 Lees–Edwards images, by enumeration."""
    best = None
    for kx, ky, kz in itertools.product((-1, 0, 1), repeat=3):
        for wrap in (-1, 0, 1):  # extra x period after the y shift
            v = d + np.array([kx * box.lx + ky * delta + wrap * box.lx, ky * box.ly, kz * box.lz])
            if best is None or v @ v < best @ best:
                best = v
    return best


@pytest.mark.parametrize("strain", [0.0, 0.13, 0.5, 0.77, 1.0, 3.21, -2.6, 123.456])
def test_minimum_image_matches_enumeration(strain):
    box = Box(10.0, 11.0, 9.0)
    delta = box.offset(strain)
    rng = np.random.default_rng(int(abs(strain) * 100))
    a = rng.uniform(0, 1, (300, 3)) * box.lengths
    b = rng.uniform(0, 1, (300, 3)) * box.lengths
    for p, q in zip(a, b):
        dx, dy, dz, k = minimum_image(*(q - p), box.lx, box.ly, box.lz, delta)
        ref = _true_min_image(q - p, box, delta)
        d = np.array([dx, dy, dz])
        if np.linalg.norm(ref) < 3.0:  # the rule is exact for short separations
            assert np.allclose(d, ref, atol=1e-12)


@pytest.mark.parametrize("strain", [0.0, 0.21, 0.5, 0.99, 7.3, -0.45])
@pytest.mark.parametrize("n", [40, 400])
def test_verlet_list_equals_brute_force(strain, n):
    rng = np.random.default_rng(n)
    box = Box(14.0, 14.0, 14.0)
    pos = rng.uniform(0, 14.0, (n, 3))
    radius = rng.choice([1.0, 1.4], n)
    delta = box.offset(strain)
    a = build_pairs(pos, radius, box.lx, box.ly, box.lz, delta, 0.5)
    b = brute_force_pairs(pos, radius, box.lx, box.ly, box.lz, delta, 0.5)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_cell_list_tolerates_positions_just_outside_the_box():
    rng = np.random.default_rng(2)
    box = Box(15.0, 15.0, 15.0)
    pos = rng.uniform(0, 15.0, (300, 3))
    radius = np.ones(300)
    delta = box.offset(0.4)
    ref = brute_force_pairs(pos, radius, box.lx, box.ly, box.lz, delta, 0.4)
    moved = pos.copy()
    top = moved[:, 1] < 0.5  # move these one Lees–Edwards image up (y + Ly, x + delta)
    moved[top, 1] += box.ly
    moved[top, 0] += delta
    got = build_pairs(moved, radius, box.lx, box.ly, box.lz, delta, 0.4)
    assert np.array_equal(ref[0], got[0]) and np.array_equal(ref[1], got[1])


def test_wrap_gives_velocity_jump():
    box = Box(10.0, 10.0, 10.0)
    pos = np.array([[1.0, 10.2, 3.0], [9.9, -0.1, 10.5]])
    vel = np.zeros((2, 3))
    delta, rate = 2.5, 0.1
    wrap_positions(pos, vel, box.lx, box.ly, box.lz, delta, rate * box.ly)
    assert np.allclose(pos[0], [(1.0 - 2.5) % 10, 0.2, 3.0])
    assert vel[0, 0] == pytest.approx(-rate * box.ly)
    assert np.allclose(pos[1], [(9.9 + 2.5) % 10, 9.9, 0.5])
    assert vel[1, 0] == pytest.approx(rate * box.ly)


def test_find_pairs_gaps_across_boundary():
    box = Box(10.0, 10.0, 10.0)
    strain = 0.3
    delta = box.offset(strain)
    # j is the image one box up of a point 2.1 above i: put it at the bottom, shifted by -delta
    pi_ = np.array([4.0, 9.5, 5.0])
    pj_ = np.array([4.0 - delta, 9.5 + 2.1 - 10.0, 5.0])
    pos = np.array([pi_, pj_ % [10.0, 10.0, 10.0]])
    i, j, r, h = find_pairs(pos, np.ones(2), box, strain, 0.2)
    assert len(i) == 1
    assert h[0] == pytest.approx(0.1, abs=1e-12)
    assert np.allclose(r[0], [0.0, 2.1, 0.0], atol=1e-12)


def test_staleness_bound_catches_a_pair_entering_range():
    """Simulate a pair sheared into range; the list must be declared stale before it enters."""
    skin, cutoff = 0.3, 0.2
    rc = 2.0 + cutoff
    # i at origin, j at y = 1.0 (below rc in y) far in x; shear brings j toward i
    xj = -(2.0 + cutoff + skin) - 1e-3
    dist0 = np.hypot(xj, 1.0)
    assert dist0 > rc + skin - 0.35
    strain = 0.0
    travel = 0.0
    step = 1e-3
    while True:
        strain += step
        travel += step
        x = xj + strain * 1.0
        if list_is_stale(0.0, travel, 2.0 + cutoff, skin):
            break
        assert np.hypot(x, 1.0) >= rc, "pair entered range before the list went stale"
