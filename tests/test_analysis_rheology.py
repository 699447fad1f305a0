"""Rheology from synthetic stress logs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis_helpers import os_stress_rows, ss_stress_rows
from rheodem.analysis.rheology import OscillatoryShearRheology, SteadyShearRheology, cycle_integrals

G0, W = 0.1, 0.1
T = 2 * math.pi / W


def test_cycle_integrals_nonuniform_exact_for_linear():
    t = np.sort(np.r_[0.0, np.random.default_rng(0).uniform(0, 10, 200), 10.0])
    f = 3.0 * t + 1.0
    edges = np.array([0.0, 2.5, 7.1, 10.0])
    got = cycle_integrals(t, f, edges)
    exact = 1.5 * (edges[1:] ** 2 - edges[:-1] ** 2) + np.diff(edges)
    np.testing.assert_allclose(got, exact, rtol=1e-12)
    two = cycle_integrals(t, np.column_stack([f, 2 * f]), edges)
    np.testing.assert_allclose(two[:, 1], 2 * exact, rtol=1e-12)


def test_os_noise_free_recovers_moduli_with_jittered_times():
    cols = os_stress_rows(G0, W, 12, 5.0, 1.5, samples_per_cycle=200, jitter=0.4,
                          rng=np.random.default_rng(1))
    dt = np.diff(cols["t"])
    assert dt.std() > 0.1 * dt.mean()  # really non-uniform
    o = OscillatoryShearRheology(G0, W).compute(cols)
    assert o.n_cycles == 12
    np.testing.assert_allclose(o.eta_prime, 5.0, rtol=2e-4)
    np.testing.assert_allclose(o.eta_double_prime, 1.5, rtol=2e-4)
    np.testing.assert_allclose(o.eta_star, math.hypot(5.0, 1.5), rtol=2e-4)
    np.testing.assert_allclose(o.gamma_tot, 4 * G0 * np.arange(1, 13))
    assert o.i3_i1.max() < 1e-3
    assert o.window_cycles == 10 and o.steady


def test_os_noisy_recovered_within_error():
    rng = np.random.default_rng(2)
    hits = {"p": 0, "pp": 0}
    m = 60
    for _ in range(m):
        cols = os_stress_rows(G0, W, 30, 5.0, 1.5, noise=0.01, jitter=0.3, rng=rng)
        o = OscillatoryShearRheology(G0, W, window=20).compute(cols)
        p, pp = o.eta_prime_plateau, o.eta_double_prime_plateau
        assert p.n == 20
        hits["p"] += abs(p.mean - 5.0) < 2 * p.err
        hits["pp"] += abs(pp.mean - 1.5) < 2 * pp.err
        # per-cycle error ~ noise/(g0 w) * sqrt(2/samples) = 0.14
        assert 0.01 < p.err < 0.06
    assert hits["p"] / m > 0.85 and hits["pp"] / m > 0.85


def test_os_third_harmonic_and_budget():
    # I3 cos(3wt) with I1 = g0 w |eta*|
    i1 = G0 * W * math.hypot(4.0, 0.0)
    cols = os_stress_rows(G0, W, 10, 4.0, 0.0, i3=0.1 * i1,
                          shares={"stokes": 0.25, "lubrication": 0.6, "contact_normal": 0.15})
    o = OscillatoryShearRheology(G0, W).compute(cols)
    np.testing.assert_allclose(o.i3_i1, 0.1, rtol=1e-3)
    np.testing.assert_allclose(o.harmonic_orders, [1, 3, 5, 7])
    assert o.harmonics[:, 2:].max() < 1e-3 * i1
    # the 3rd harmonic is orthogonal to cos wt: eta' unchanged
    np.testing.assert_allclose(o.eta_prime, 4.0, rtol=1e-4)
    assert o.budget["stokes"].share == pytest.approx(0.25, rel=1e-6)
    assert o.budget["lubrication"].share == pytest.approx(0.6, rel=1e-6)
    assert o.budget["contact_normal"].value == pytest.approx(0.6, rel=1e-4)
    assert sum(s.share for s in o.budget.values()) == pytest.approx(1.0)


def test_os_drift_is_not_steady():
    cols = os_stress_rows(G0, W, 20, 5.0, 1.5, noise=0.002, rng=np.random.default_rng(3))
    t = cols["t"]
    ramp = 1.0 + 0.03 * t / T  # eta grows 3 % per cycle
    drifted = dict(cols, sxy=cols["sxy"] * ramp)
    o = OscillatoryShearRheology(G0, W).compute(drifted)
    assert not o.steady
    assert o.eta_prime_plateau.slope > 0
    assert OscillatoryShearRheology(G0, W).compute(cols).steady


def test_os_lissajous_is_one_cycle_ellipse():
    cols = os_stress_rows(G0, W, 5, 5.0, 1.5)
    o = OscillatoryShearRheology(G0, W).compute(cols)
    g, gd, s = o.lissajous()
    assert g.size == 101
    np.testing.assert_allclose(s, 5.0 * gd + 1.5 * W * g, atol=1e-12)  # sxy = eta' rate + eta'' w gamma


def test_os_errors_and_guarded_results():
    o = OscillatoryShearRheology(G0, W)
    with pytest.raises(AttributeError):
        _ = o.eta_prime
    cols = os_stress_rows(G0, W, 1, 5.0, 1.5)
    short = {k: v[:50] for k, v in cols.items()}
    with pytest.raises(ValueError, match="no complete cycle"):
        o.compute(short)
    with pytest.raises(ValueError):
        OscillatoryShearRheology(0.0, W)
    assert "window=10" in repr(o)


def test_ss_viscosity_normal_stresses_and_transient():
    rng = np.random.default_rng(4)
    cols = ss_stress_rows(0.01, 40.0, 6.2, noise=0.4, phi=0.9, transient=10.0, tau=1.0,
                          n1=-0.4, n2=-1.1, pressure=4.0, rng=rng)
    s = SteadyShearRheology().compute(cols)
    # transient 10 exp(-g): below the noise after g ~ 3-4; it must be cut but not most of the run
    assert 2.0 < s.discarded_strain < 15.0
    assert abs(s.eta_r.mean - 6.2) < 3 * s.eta_r.err
    assert s.eta_r.err > 2 * 0.4 / math.sqrt(s.eta_series.size)  # correlated: larger than naive
    assert s.n1.mean == pytest.approx(-0.4)
    assert s.n2.mean == pytest.approx(-1.1)
    assert s.pressure.mean == pytest.approx(4.0)
    assert s.budget["contact_normal"].share == pytest.approx(0.3, rel=1e-9)
    assert s.steady


def test_ss_discard_override_and_coverage():
    rng = np.random.default_rng(5)
    cols = ss_stress_rows(0.01, 20.0, 6.2, noise=0.4, phi=0.9, transient=10.0, tau=1.0, rng=rng)
    s = SteadyShearRheology(discard_strain=5.0).compute(cols)
    assert s.discarded_strain == pytest.approx(5.0)
    assert s.start == 500
    with pytest.raises(ValueError):
        SteadyShearRheology(discard_strain=100.0).compute(cols)
    # the error bar covers the true value at the 1-sigma rate
    cover = 0
    m = 80
    for _ in range(m):
        c = ss_stress_rows(0.01, 40.0, 6.2, noise=0.4, phi=0.9, rng=rng)
        r = SteadyShearRheology(discard_strain=0.0).compute(c)
        cover += abs(r.eta_r.mean - 6.2) < r.eta_r.err
    assert 0.5 < cover / m < 0.85


def test_ss_drift_is_not_steady():
    cols = ss_stress_rows(0.01, 30.0, 6.0, noise=0.1, rng=np.random.default_rng(6))
    cols["sxy"] = cols["sxy"] * (1 + 0.01 * cols["strain_total"])
    s = SteadyShearRheology(discard_strain=0.0).compute(cols)
    assert not s.steady
