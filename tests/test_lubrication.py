"""Lubrication resistances and the pair force: check values, frame invariance, symmetry."""

import numpy as np
import pytest

from rheodem.model.forces.lubrication import coefficient_table, lubrication_pair, resistance_scalars


def test_resistance_scalars_check_values():
    r = resistance_scalars(1.0)
    assert r["R_xa1"] / (6 * np.pi) == pytest.approx(1 / 4, rel=1e-14)
    assert r["R_xa2"] / (6 * np.pi) == pytest.approx(9 / 40, rel=1e-14)
    assert r["R_ya"] / (6 * np.pi) == pytest.approx(1 / 6, rel=1e-14)
    assert r["R_yb"] / (-4 * np.pi) == pytest.approx(1 / 4, rel=1e-14)
    assert r["R_yc"] / (8 * np.pi) == pytest.approx(1 / 5, rel=1e-14)
    assert r["R_yijc"] / (8 * np.pi) == pytest.approx(1 / 20, rel=1e-14)


def test_squeeze_resistance_symmetric_between_partners():
    """X_A is the same seen from either sphere: a_i R_xa1(lam) = a_j R_xa1(1/lam)."""
    t = coefficient_table(np.array([1.0, 1.4]))
    for k in (0, 1, 2):  # X_A and Y_A prefactors
        assert t[0, 1, k] == pytest.approx(t[1, 0, k], rel=1e-13)
    # Y_C^ij is symmetric too
    assert t[0, 1, 6] == pytest.approx(t[1, 0, 6], rel=1e-13)


def _pair(lam, h, v, wi, wj, n):
    table = coefficient_table(np.array([1.0, lam]))
    return np.array(lubrication_pair(table.ravel(), 8, h, 1.0, lam, 0.001, *n, *v, *wi, *wj))


@pytest.mark.parametrize("lam", [1.0, 1.4, 2.5])
def test_rigid_rotation_gives_no_force(lam):
    """A superposed rigid rotation of a touching pair: zero force for any lambda, zero torque at lambda = 1."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        omega0 = rng.normal(size=3)
        ri = np.zeros(3)
        rj = ri + (1.0 + lam) * n  # touching
        v = np.cross(omega0, ri - rj)  # u_i - u_j of a rigid rotation
        out = _pair(lam, 0.0, v, omega0, omega0, n)
        assert np.allclose(out[:3], 0.0, atol=1e-10 * np.abs(out).max(initial=1.0))
        if lam == 1.0:
            assert np.allclose(out[3:], 0.0, atol=1e-10)


def test_squeeze_force_is_along_n_and_resists():
    n = np.array([0.0, 0.0, 1.0])
    out = _pair(1.0, 0.01, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), n)
    xa = 6 * np.pi * (0.25 / 0.01 + 9 / 40 * np.log(100))
    assert out[2] == pytest.approx(-xa, rel=1e-12)
    assert np.allclose(out[:2], 0.0)


def test_inner_cutoff_regularises_overlap():
    n = np.array([1.0, 0.0, 0.0])
    v = np.array([0.3, 0.1, -0.2])
    a = _pair(1.4, -0.05, v, np.zeros(3), np.zeros(3), n)
    b = _pair(1.4, 0.001, v, np.zeros(3), np.zeros(3), n)
    assert np.allclose(a, b, rtol=1e-14)
