"""Two-regime fit eta = eta_p (Sr/Sr_c)^s below Sr_c, eta_p above: recovery, coverage, model choice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rheodem.analysis.regimes import TwoRegimeFit

SR = np.logspace(-2, 2, 9)  # four decades, half-decade steps (the full study's grid)


def two_regime(sr, eta_p=4.0, sr_c=0.8, s=-0.2):
    return eta_p * np.minimum(sr / sr_c, 1.0) ** s


def test_exact_data_give_the_parameters():
    f = TwoRegimeFit().compute(SR, two_regime(SR))
    assert f.preferred == "two_regime" and f.rate_dependent
    assert f.slope == pytest.approx(-0.2, abs=1e-7)
    assert f.sr_crit == pytest.approx(0.8, rel=1e-5)
    assert f.eta_plateau == pytest.approx(4.0, rel=1e-9)
    assert f.n == 9
    assert np.allclose(f(SR), two_regime(SR), rtol=1e-8)


def test_noisy_data_recovered_within_errors_and_intervals_cover():
    """Coverage of the 95 % intervals over many realisations (binomial 3-sigma band)."""
    rng = np.random.default_rng(11)
    n_real = 400
    cover_s = cover_c = 0
    z = []
    for _ in range(n_real):
        eta = two_regime(SR) * np.exp(rng.normal(0.0, 0.02, SR.size))
        f = TwoRegimeFit().compute(SR, eta)
        lo, hi = f.slope_ci
        cover_s += lo <= -0.2 <= hi
        lo, hi = f.sr_crit_ci
        cover_c += lo <= 0.8 <= hi
        z.append((f.slope + 0.2) / f.slope_err)
        assert lo <= f.sr_crit <= hi and f.slope_ci[0] <= f.slope <= f.slope_ci[1]
    band = 3 * math.sqrt(0.95 * 0.05 / n_real)
    assert abs(cover_s / n_real - 0.95) < band, cover_s / n_real
    assert abs(cover_c / n_real - 0.95) < band, cover_c / n_real
    # the standard error is the right size: the pulls (s - s_true)/SE are Student t with n - 3 = 6
    # dof, whose interquartile range is 2 t_6(0.75) = 1.44 (0.96 for a too-large SE, 2.9 for half)
    q1, q3 = np.quantile(z, [0.25, 0.75])
    assert 1.25 < q3 - q1 < 1.7 and abs(np.median(z)) < 0.2


def test_weighted_fit_uses_the_errors():
    rng = np.random.default_rng(2)
    err = np.full(SR.size, 0.04) * two_regime(SR)
    err[4] *= 50.0  # one point with a huge error bar, far off
    eta = two_regime(SR) * np.exp(rng.normal(0.0, 0.01, SR.size))
    eta[4] *= 1.5
    unweighted = TwoRegimeFit().compute(SR, eta)
    weighted = TwoRegimeFit().compute(SR, eta, eta_err=err)
    assert abs(weighted.slope + 0.2) < abs(unweighted.slope + 0.2)
    assert abs(weighted.slope + 0.2) < 3 * weighted.slope_err
    # absolute sigma: errors taken as given (here 4 %, larger than the 1 % scatter) widen the interval
    absolute = TwoRegimeFit(absolute_sigma=True).compute(SR, eta, eta_err=err)
    assert absolute.slope == pytest.approx(weighted.slope)
    assert absolute.slope_err > weighted.slope_err


def test_pure_plateau_is_reported_flat_not_given_a_slope():
    rng = np.random.default_rng(4)
    flat = 0
    for _ in range(100):
        f = TwoRegimeFit().compute(SR, 6.0 * np.exp(rng.normal(0.0, 0.02, SR.size)))
        flat += f.preferred == "plateau"
        assert f.plateau_value == pytest.approx(6.0, rel=0.03)
    assert flat >= 85  # AICc prefers the plateau in nearly all realisations
    f = TwoRegimeFit().compute(SR, 6.0 * np.exp(np.random.default_rng(5).normal(0.0, 0.02, SR.size)))
    if f.preferred == "plateau":
        est = f.estimate()
        assert not f.rate_dependent and est.slope == 0.0 and "flat" in est.label()


def test_pure_power_law_is_reported_as_such():
    rng = np.random.default_rng(6)
    picked, covered = [], 0
    for _ in range(60):
        eta = 3.0 * SR**0.2 * np.exp(rng.normal(0.0, 0.02, SR.size))
        f = TwoRegimeFit().compute(SR, eta)
        picked.append(f.preferred)
        if f.preferred == "power_law":
            est = f.estimate()
            covered += est.ci[0] < 0.2 < est.ci[1]
            assert "power law" in f.label() and est.err > 0
    assert picked.count("power_law") >= 45
    assert covered >= 0.85 * picked.count("power_law")
    # the break, when fitted, is pushed to the top of the allowed range: open upper end
    f = TwoRegimeFit().compute(SR, 3.0 * SR**0.2)
    assert f.sr_crit_ci_open[1]


def test_f_test_criterion_agrees_on_clear_cases():
    rng = np.random.default_rng(8)
    eta = two_regime(SR) * np.exp(rng.normal(0.0, 0.01, SR.size))
    assert TwoRegimeFit(criterion="f").compute(SR, eta).preferred == "two_regime"
    flat = 6.0 * np.exp(rng.normal(0.0, 0.01, SR.size))
    f = TwoRegimeFit(criterion="f").compute(SR, flat)
    assert f.p_values["power_law_vs_plateau"] > 0.01
    weights = TwoRegimeFit().compute(SR, eta).akaike_weights
    assert sum(weights.values()) == pytest.approx(1.0) and max(weights, key=weights.get) == "two_regime"


def test_repeated_sr_values_are_points_of_the_series():
    sr = np.repeat(SR, 3)
    rng = np.random.default_rng(9)
    f = TwoRegimeFit().compute(sr, two_regime(sr) * np.exp(rng.normal(0, 0.02, sr.size)))
    assert f.n == 27 and abs(f.slope + 0.2) < 3 * f.slope_err


def test_small_series_fall_back_honestly():
    five = np.logspace(-2, 2, 5)
    f = TwoRegimeFit().compute(five, two_regime(five) * (1 + 0.001 * np.arange(5)))
    # AICc with 5 points cannot afford 3 parameters + variance: the two-regime model is not eligible
    assert math.isinf(f.information["two_regime"]) and f.preferred in ("power_law", "plateau")
    assert math.isfinite(f.slope)  # but its fit is still there to look at


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="eta: length"):
        TwoRegimeFit().compute(SR, SR[:-1])
    with pytest.raises(ValueError, match="eta_err: length"):
        TwoRegimeFit().compute(SR, SR, eta_err=SR[:3])
    with pytest.raises(ValueError, match="sr: need at least 3"):
        TwoRegimeFit().compute([1.0, 2.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="sr: need at least 3"):
        TwoRegimeFit().compute([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="sr must be 1-D"):
        TwoRegimeFit().compute(np.ones((3, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="criterion"):
        TwoRegimeFit(criterion="bic")
    with pytest.raises(ValueError, match="level"):
        TwoRegimeFit(level=1.5)
    with pytest.raises(AttributeError, match="compute"):
        _ = TwoRegimeFit().slope
    assert repr(TwoRegimeFit()).startswith("TwoRegimeFit(level=0.95")
