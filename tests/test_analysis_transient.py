"""Relaxation of eta*(n) and its collapse onto n Sr^alpha gamma0^beta: recovery, failure, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rheodem.analysis.transient import TransientCollapse, relaxation

N = np.arange(1, 2001)
SR = np.repeat([0.01, 0.1, 1.0, 10.0, 100.0], 2)
G0 = np.tile([0.05, 0.2], 5)


def stretched(n, eta_inf=4.0, delta=2.0, tau=100.0, b=0.7):
    return eta_inf + delta * np.exp(-((n / tau) ** b))


def family(alpha=0.2, beta=-0.5, noise=0.01, seed=0, tau=100.0, n=N, sr=SR, g0=G0):
    """eta*(n) = 4 + 2 exp(-(x/tau)^0.7), x = n Sr^alpha gamma0^beta, plus white noise."""
    rng = np.random.default_rng(seed)
    return [stretched(n * s**alpha * g**beta, tau=tau) + noise * rng.normal(size=n.size) for s, g in zip(sr, g0)]


# ------------------------------------------------------------------ one series
def test_relaxation_of_a_relaxed_series():
    rng = np.random.default_rng(1)
    y = stretched(N, tau=50.0) + 0.01 * rng.normal(size=N.size)
    r = relaxation(y)
    assert r.reached and r.eta_inf_source == "plateau"
    assert abs(r.eta_inf - 4.0) < 4 * r.eta_inf_err + 1e-3
    assert r.noise == pytest.approx(0.01, rel=0.1)
    assert r.has_transient and r.amplitude_z > 100
    f = r.fit
    assert f.converged
    for value, err, true in ((f.eta_inf, f.eta_inf_err, 4.0), (f.delta, f.delta_err, 2.0),
                             (f.tau, f.tau_err, 50.0), (f.stretch, f.stretch_err, 0.7)):
        assert abs(value - true) < 4 * err, (value, err, true)
    n_half = 50.0 * math.log(2.0) ** (1 / 0.7)   # (eta - eta_inf)/(eta(1) - eta_inf) = 1/2, eta(1) ~ 1
    assert f.n_half == pytest.approx(n_half, rel=0.02)
    # from the data: normalised by eta(1) (slightly relaxed already), crossing in log-n bins
    exact = 50.0 * (-math.log(0.5 * math.exp(-((1 / 50.0) ** 0.7)))) ** (1 / 0.7)
    assert r.n_half == pytest.approx(exact, rel=0.05)


def test_capped_series_still_relaxing_uses_the_extrapolated_limit():
    rng = np.random.default_rng(2)
    n = np.arange(1, 301)
    y = stretched(n, tau=150.0, b=1.0) + 0.002 * rng.normal(size=n.size)
    r = relaxation(y)
    assert not r.reached  # the last ten cycles still drift
    assert r.eta_inf_source == "fit"
    assert abs(r.eta_inf - 4.0) < abs(r.plateau.mean - 4.0)
    assert abs(r.eta_inf - 4.0) < 4 * r.eta_inf_err
    assert relaxation(y, eta_inf="plateau").eta_inf == r.plateau.mean


def test_series_without_transient():
    rng = np.random.default_rng(3)
    r = relaxation(5.0 + 0.01 * rng.normal(size=500))
    assert not r.has_transient and r.fit is None and math.isnan(r.n_half)


# ------------------------------------------------------------------ collapse
@pytest.mark.parametrize("normalise", ["amplitude", "none"])
def test_known_exponents_recovered_within_the_stated_error(normalise):
    c = TransientCollapse(normalise=normalise, n_bootstrap=100).compute(family(), SR, G0)
    assert c.beta_fitted
    assert abs(c.alpha - 0.2) < 3 * c.alpha_err and c.alpha_err < 0.02
    assert abs(c.beta + 0.5) < 3 * c.beta_err and c.beta_err < 0.05
    assert c.alpha_ci[0] <= c.alpha <= c.alpha_ci[1]
    assert c.collapsed and c.quality < 0.01
    assert c.quality - c.noise_floor < 0.005  # the residual spread is essentially the noise
    ref = c.quality_reference
    assert set(ref) == {"n", "n/Sr", "n*Sr"}
    assert all(q > 10 * c.quality for q in ref.values())  # no, or wrong, collapse without the fit
    assert c.quality_at(0.2, -0.5) < 2 * c.quality
    x, y, k = c.master_curve
    assert x.size == y.size == k.size and k.max() == len(SR)
    assert np.all(np.diff(c.x(0)) > 0) and c.x(3)[0] == pytest.approx(SR[3] ** c.alpha * G0[3] ** c.beta)
    assert "collapses" in c.label()


def test_first_cycle_normalisation_collapses_when_the_first_cycle_is_unrelaxed():
    # tau = 2000: the fastest series has relaxed by (11/2000)^0.7 ~ 3 % during cycle 1
    n = np.arange(1, 20001)
    c = TransientCollapse(normalise="first", n_bootstrap=30).compute(family(tau=2000.0, n=n), SR, G0)
    assert abs(c.alpha - 0.2) < max(3 * c.alpha_err, 0.01) and abs(c.beta + 0.5) < max(3 * c.beta_err, 0.03)
    assert c.collapsed


def test_beta_fixed_and_single_amplitude():
    g0 = np.full(SR.size, 0.1)
    series = family(alpha=-0.4, beta=0.0, g0=g0, noise=0.005)
    c = TransientCollapse(fit_beta=True, n_bootstrap=50, normalise="amplitude").compute(series, SR, g0)
    assert not c.beta_fitted and c.beta == 0.0 and math.isnan(c.beta_err)
    assert any("single distinct gamma0" in s for s in c.notes)
    assert abs(c.alpha + 0.4) < 3 * c.alpha_err + 1e-3
    c2 = TransientCollapse(fit_beta=False, n_bootstrap=0, normalise="amplitude").compute(series, SR)
    assert c2.alpha == pytest.approx(c.alpha, abs=1e-3) and math.isnan(c2.alpha_err)


def test_collapse_fails_when_no_single_power_of_sr_works():
    """Relaxation scale rising with Sr below 1 and falling above: no x = n Sr^alpha collapses it."""
    rng = np.random.default_rng(5)
    series = [stretched(N * min(s, 1 / s) ** 0.7, tau=30.0) + 0.01 * rng.normal(size=N.size) for s in SR]
    c = TransientCollapse(n_bootstrap=30).compute(series, SR, G0)
    assert not c.collapsed
    assert c.quality > 0.05 and c.quality - c.noise_floor > c.tolerance
    assert "no collapse" in c.label()


def test_collapse_fails_for_different_shapes():
    rng = np.random.default_rng(6)
    shapes = np.repeat([0.3, 3.0, 0.5, 2.0, 1.0], 2)
    series = [stretched(N * s**0.2, tau=30.0, b=b) + 0.01 * rng.normal(size=N.size) for s, b in zip(SR, shapes)]
    c = TransientCollapse(fit_beta=False, n_bootstrap=0).compute(series, SR)
    assert not c.collapsed and c.quality > 0.03


def test_kernel_matches_the_numpy_reference():
    c = TransientCollapse(n_bootstrap=0, normalise="amplitude").compute(family(), SR, G0)
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-2, 2, 300), rng.uniform(-2, 2, 300)
    qk, qn = c._qualities(a, b), c._batch(a, b)
    assert np.array_equal(np.isfinite(qk), np.isfinite(qn)) and np.isfinite(qk).sum() > 30
    ok = np.isfinite(qk)
    assert np.allclose(qk[ok], qn[ok], rtol=1e-10)


def test_series_without_transient_are_left_out():
    series = family(noise=0.01)
    rng = np.random.default_rng(7)
    series[4] = 5.0 + 0.01 * rng.normal(size=N.size)
    c = TransientCollapse(n_bootstrap=0, normalise="amplitude").compute(series, SR, G0)
    assert list(c.excluded) == [4] and "no transient" in c.excluded[4]
    assert 4 not in c.included and len(c.included) == len(SR) - 1
    assert abs(c.alpha - 0.2) < 0.02
    flat = [5.0 + 0.01 * rng.normal(size=N.size) for _ in range(3)]
    with pytest.raises(ValueError, match="series: fewer than 2 series with a transient"):
        TransientCollapse(n_bootstrap=0).compute(flat, [0.1, 1.0, 10.0])
    # raw values can still be compared
    TransientCollapse(normalise="none", n_bootstrap=0, fit_beta=False).compute(flat, [0.1, 1.0, 10.0])


def test_explicit_cycle_numbers():
    n = [np.arange(1, 1001), np.arange(1, 2001), np.arange(1, 1501)]
    sr = np.array([0.1, 1.0, 10.0])
    series = [stretched(k * s**0.3, tau=20.0) for k, s in zip(n, sr)]
    c = TransientCollapse(fit_beta=False, n_bootstrap=0, normalise="amplitude").compute(series, sr, n=n)
    assert c.alpha == pytest.approx(0.3, abs=0.01)
    assert [len(v) for v in c.n] == [1000, 2000, 1500]


def test_bad_input_names_the_argument():
    series = family()
    tc = TransientCollapse(n_bootstrap=0)
    with pytest.raises(ValueError, match="series: need at least 2"):
        tc.compute(series[:1], SR[:1], G0[:1])
    with pytest.raises(ValueError, match="sr: length 9 differs"):
        tc.compute(series, SR[:-1], G0)
    with pytest.raises(ValueError, match="gamma0: length 3 differs"):
        tc.compute(series, SR, G0[:3])
    with pytest.raises(ValueError, match=r"n\[1\]: length 5 differs from that of series\[1\]"):
        tc.compute(series[:2], SR[:2], G0[:2], n=[N, N[:5]])
    with pytest.raises(ValueError, match="n: 1 arrays"):
        tc.compute(series[:2], SR[:2], G0[:2], n=[N])
    with pytest.raises(ValueError, match=r"series\[1\]: needs at least 10 cycles"):
        tc.compute([series[0], series[1][:5]], SR[:2], G0[:2])
    bad = list(series)
    bad[2] = bad[2].copy()
    bad[2][7] = np.nan
    with pytest.raises(ValueError, match=r"series\[2\]: non-finite"):
        tc.compute(bad, SR, G0)
    with pytest.raises(ValueError, match="sr: every relative shear rate"):
        tc.compute(series, -SR, G0)
    with pytest.raises(ValueError, match="sr: the usable series have a single distinct Sr"):
        tc.compute(series, np.ones(SR.size), G0)
    with pytest.raises(ValueError, match="series: must be a sequence"):
        tc.compute(3.0, SR)
    for kwargs, word in (({"alpha_range": (1, -1)}, "alpha_range"), ({"grid_step": 0}, "grid_step"),
                         ({"normalise": "max"}, "normalise"), ({"window": 1}, "window"),
                         ({"n_bootstrap": -1}, "n_bootstrap"), ({"eta_inf": "median"}, "eta_inf")):
        with pytest.raises(ValueError, match=word):
            TransientCollapse(**kwargs)
    with pytest.raises(AttributeError, match="compute"):
        _ = TransientCollapse().alpha
    with pytest.raises(ValueError, match="eta_inf"):
        relaxation(series[0], eta_inf="x")
