"""Tests of rheodem.analysis.statistics on series with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from rheodem.analysis.statistics import (
    block_average,
    blocking_levels,
    detect_transient,
    plateau,
    power_law_fit,
    statistical_inefficiency,
)


def ar1(n: int, phi: float, rng: np.random.Generator, burn: int = 500) -> np.ndarray:
    """Stationary AR(1) series x_t = phi x_{t-1} + e_t, unit innovations."""
    return lfilter([1.0], [1.0, -phi], rng.normal(size=n + burn))[burn:]


def test_block_average_uncorrelated_is_sem():
    rng = np.random.default_rng(0)
    x = rng.normal(2.0, 3.0, size=4096)
    r = block_average(x)
    assert r.block_size == 1
    assert r.err == pytest.approx(x.std(ddof=1) / np.sqrt(x.size), rel=1e-12)
    assert r.n_eff == pytest.approx(x.size, rel=1e-3)
    assert r.mean == pytest.approx(x.mean())


def test_block_average_correlated_error_matches_theory():
    # AR(1): var of the mean -> sigma_x^2 (1+phi)/(1-phi) / N
    phi, n = 0.9, 20000
    rng = np.random.default_rng(1)
    true = np.sqrt(1.0 / (1 - phi**2) * (1 + phi) / (1 - phi) / n)
    errs = [block_average(ar1(n, phi, rng)).err for _ in range(40)]
    assert np.mean(errs) == pytest.approx(true, rel=0.1)
    # the raw standard deviation of the mean would be ~4.4 times too small
    x = ar1(n, phi, rng)
    assert block_average(x).err > 3 * x.std() / np.sqrt(n)
    assert block_average(x).block_size > 8


@pytest.mark.parametrize("phi,n", [(0.0, 1000), (0.8, 4000), (0.95, 8000)])
def test_block_average_coverage(phi, n):
    """mean +- err covers the true mean ~68 % and the 95 % t interval ~95 % of the time."""
    rng = np.random.default_rng(int(phi * 100) + n)
    m = 400
    c1 = c2 = 0
    for _ in range(m):
        r = block_average(ar1(n, phi, rng) + 5.0)
        c1 += abs(r.mean - 5.0) < r.err
        lo, hi = r.ci(0.95)
        c2 += lo < 5.0 < hi
    # binomial sd at m = 400: 2.3 % (68 %) and 1.1 % (95 %)
    assert 0.60 < c1 / m < 0.76
    assert 0.91 < c2 / m < 0.985


def test_blocking_levels_shape_and_halving():
    sizes, counts, sem = blocking_levels(np.arange(100.0))
    assert list(sizes[:4]) == [1, 2, 4, 8]
    assert list(counts[:4]) == [100, 50, 25, 12]
    assert np.all(np.diff(sem) > 0)  # a ramp is maximally correlated


def test_block_average_edge_cases():
    with pytest.raises(ValueError):
        block_average([])
    assert np.isnan(block_average([1.0]).err)
    assert block_average([2.0, 2.0, 2.0, 2.0, 2.0]).err == 0.0
    assert block_average([1.0, np.nan, 3.0]).mean == 2.0


def test_statistical_inefficiency_ar1():
    rng = np.random.default_rng(3)
    phi = 0.8
    g = np.mean([statistical_inefficiency(ar1(20000, phi, rng)) for _ in range(10)])
    assert g == pytest.approx((1 + phi) / (1 - phi), rel=0.12)
    assert statistical_inefficiency(rng.normal(size=5000)) < 1.15


def test_detect_transient_finds_relaxation():
    rng = np.random.default_rng(4)
    n = 4000
    t = np.arange(n)
    x = 20.0 * np.exp(-t / 100.0) + ar1(n, 0.5, rng)
    t0 = detect_transient(x)
    assert 250 <= t0 <= 1200  # exp(-2.5)*20 ~ 1.6 sd; exp(-12) negligible
    assert detect_transient(x) == t0  # deterministic
    assert detect_transient(rng.normal(size=2000)) < 200


def test_plateau_steady_and_drifting():
    rng = np.random.default_rng(5)
    y = 3.0 + ar1(3000, 0.7, rng)
    p = plateau(y, window=2000)
    assert p.start == 1000 and p.n == 2000
    assert p.steady
    assert abs(p.mean - 3.0) < 4 * p.err
    drifting = y + 0.002 * np.arange(3000)
    q = plateau(drifting, window=2000)
    assert not q.steady
    assert q.slope == pytest.approx(0.002, abs=4 * q.slope_err)
    # abscissa in other units scales the slope
    r = plateau(drifting, x=np.arange(3000) * 0.5, window=2000)
    assert r.slope == pytest.approx(2 * q.slope)


def test_plateau_false_drift_rate():
    """With no trend, steady is True ~95 % of the time (correlated data)."""
    rng = np.random.default_rng(6)
    steady = [plateau(ar1(2000, 0.8, rng), window=2000).steady for _ in range(200)]
    assert 0.85 < np.mean(steady) <= 1.0


def test_plateau_auto_window_uses_transient():
    rng = np.random.default_rng(7)
    x = 10.0 * np.exp(-np.arange(3000) / 80.0) + 1.0 + 0.3 * rng.normal(size=3000)
    p = plateau(x)
    assert p.start > 200
    assert p.steady
    assert p.mean == pytest.approx(1.0, abs=0.05)


def test_power_law_fit_exact_and_noisy():
    x = np.logspace(-2, 2, 9)
    f = power_law_fit(x, 3.0 * x**0.2)
    assert f.slope == pytest.approx(0.2)
    assert f.prefactor == pytest.approx(3.0)
    assert f.r2 == pytest.approx(1.0)
    assert f(10.0) == pytest.approx(3.0 * 10**0.2)
    rng = np.random.default_rng(8)
    cover = 0
    for _ in range(300):
        y = 2.0 * x**-0.19 * 10 ** rng.normal(0, 0.02, size=x.size)
        g = power_law_fit(x, y)
        cover += g.slope_ci95[0] < -0.19 < g.slope_ci95[1]
    assert 0.9 < cover / 300 < 0.99


def test_power_law_fit_weights_and_range():
    x = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    y = 5 * x**-0.5
    y[-1] *= 3.0  # an outlier with a huge error bar
    yerr = np.array([0.01, 0.01, 0.01, 0.01, 100.0]) * y
    w = power_law_fit(x, y, yerr=yerr)
    assert w.slope == pytest.approx(-0.5, abs=1e-3)
    assert power_law_fit(x, y).slope > -0.4  # unweighted is pulled by the outlier
    r = power_law_fit(x, y, xmax=8.0)
    assert r.n == 4 and r.slope == pytest.approx(-0.5)
    with pytest.raises(ValueError):
        power_law_fit([1.0], [1.0])
    a = power_law_fit(x[:4], y[:4] * (1 + np.array([0.01, -0.01, 0.01, -0.01])),
                      yerr=0.01 * y[:4], absolute_sigma=True)
    assert a.slope_err > 0 and np.isfinite(a.prefactor_err)
