"""Time-sweep plateaus, regimes, master curve and Cox–Merz on the synthetic data set."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

import rheodem.analysis.statistics as stats
import rheodem.experiment.timesweep as ts
from rheodem.experiment.mastercurve import (
    OMEGA_DEPENDENT,
    OMEGA_INDEPENDENT,
    classify_regimes,
    cox_merz,
    fit_master_curve,
    summarise_flow_curve,
)
from rheodem.experiment.readers import FlowCurve, TimeSweep, read_flow_curve, read_time_sweep
from rheodem.experiment.timesweep import analyse_time_sweep, relative

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "experiment"
TRUTH = json.loads((EXAMPLES / "truth.json").read_text())
MODEL = TRUTH["model"]


@pytest.fixture(scope="module")
def plateaus():
    out = []
    for t in TRUTH["tests"]:
        s = read_time_sweep(EXAMPLES / t["file"])
        out.append((t, analyse_time_sweep(s, MODEL["MU_S"])))
    return out


def test_uses_the_shared_statistics_not_a_copy() -> None:
    assert ts.plateau is stats.plateau
    import rheodem.experiment.mastercurve as mcm

    assert mcm.power_law_fit is stats.power_law_fit


def test_relative_values_and_gamma_tot() -> None:
    t = np.linspace(1.0, 10.0, 10)
    s = TimeSweep("x", t, np.full(10, 4.0), np.full(10, 0.05), np.full(10, 6.0), np.full(10, 0.08))
    r = relative(s, 2.0)
    np.testing.assert_allclose(r.eta_prime_r, 3.0)
    np.testing.assert_allclose(r.eta_double_prime_r, 0.04)
    np.testing.assert_allclose(r.eta_star_r, math.hypot(3.0, 0.04))
    np.testing.assert_allclose(r.gamma_tot, 4 * 0.05 * 4.0 * t / (2 * math.pi))
    assert r.max_rate == pytest.approx(0.2)
    with pytest.raises(ValueError, match="solvent viscosity"):
        relative(s, 0.0)


def test_plateau_of_exact_relaxation() -> None:
    # exact exponential relaxation plus white noise: plateau recovered within its error
    rng = np.random.default_rng(3)
    n = 400
    t = np.linspace(1, 400, n)
    star = 5.0 * (1 + 0.8 * np.exp(-t / 20.0)) * (1 + 0.01 * rng.normal(size=n))
    s = TimeSweep("x", t, np.full(n, 2 * math.pi), np.full(n, 0.25), star, 0.01 * star)
    p = analyse_time_sweep(s, 1.0)
    assert abs(p.eta_star_r.mean - 5.0 * math.sqrt(1 + 1e-4)) < 3 * p.eta_star_r.err
    assert p.eta_star_r.err < 0.01
    assert p.gamma_tot_start > 40.0  # the transient (decay strain 20) was cut
    assert p.eta_star_r.steady


def test_plateaus_recover_the_true_values(plateaus) -> None:
    z = np.array([(p.eta_star_r.mean - t["true_eta_star_r"]) / p.eta_star_r.err for t, p in plateaus])
    assert np.all(np.abs(z) < 3.5), z
    assert np.sqrt(np.mean(z**2)) < 1.5  # error bars are honest, not inflated or too small
    assert np.sqrt(np.mean(z**2)) > 0.5
    # eta'' is TAN_DELTA * eta' in the model
    ratio = np.array([p.eta_double_prime_r.mean / p.eta_prime_r.mean for _, p in plateaus])
    np.testing.assert_allclose(ratio, MODEL["TAN_DELTA"], rtol=0.02)


def test_regimes_identified(plateaus) -> None:
    ps = [p for _, p in plateaus]
    r = classify_regimes(ps)
    assert r.estimated
    assert 0.5 < r.gamma0_c < 1.0  # between the largest omega-dependent and the first independent gamma0
    for (t, _), lab in zip(plateaus, r.labels):
        assert lab == (OMEGA_DEPENDENT if t["gamma0"] < MODEL["GAMMA0_C"] else OMEGA_INDEPENDENT)
    dep = [g for g in r.groups if g.regime == OMEGA_DEPENDENT]
    assert len(dep) == 7
    # at fixed gamma0 the plateau goes as omega^SLOPE (within the 3 % sample scatter)
    assert np.mean([g.omega_slope for g in dep]) == pytest.approx(MODEL["SLOPE"], abs=0.01)
    # a user-given gamma0_c overrides the estimate
    r2 = classify_regimes(ps, gamma0_c=0.15)
    assert sum(lab == OMEGA_DEPENDENT for lab in r2.labels) == 15 and not r2.estimated


def test_regimes_need_two_frequencies_at_some_amplitude(plateaus) -> None:
    one_omega = [p for t, p in plateaus if t["omega"] == 50.0]
    with pytest.raises(ValueError, match="give gamma0_c"):
        classify_regimes(one_omega)
    r = classify_regimes(one_omega, gamma0_c=0.8)
    assert sum(lab == OMEGA_DEPENDENT for lab in r.labels) == 7
    assert all(g.regime == "undetermined" for g in r.groups)


def test_master_curve_slope_recovered_within_error(plateaus) -> None:
    mc = fit_master_curve([p for _, p in plateaus])
    f = mc.fit
    assert mc.in_fit.sum() == 21 and f.n == 21
    assert abs(f.slope - MODEL["SLOPE"]) < 2.0 * f.slope_err
    assert f.slope_ci95[0] < MODEL["SLOPE"] < f.slope_ci95[1]
    # the error reflects the 3 % per-test scatter over 3.6 decades: ~0.03/ln(10)/sqrt(sum dx^2)
    assert 0.001 < f.slope_err < 0.01
    assert f.prefactor == pytest.approx(MODEL["K"], rel=3 * f.prefactor_err / f.prefactor)


def test_master_curve_user_range(plateaus) -> None:
    ps = [p for _, p in plateaus]
    mc = fit_master_curve(ps, rate_min=0.12, rate_max=9.0)
    assert np.all((mc.max_rate[mc.in_fit] >= 0.12) & (mc.max_rate[mc.in_fit] <= 9.0))
    expected = sum(t["gamma0"] < 1 and 0.12 <= t["gamma0"] * t["omega"] <= 9.0 for t, _ in plateaus)
    assert expected == 12 and mc.in_fit.sum() == expected
    assert abs(mc.fit.slope - MODEL["SLOPE"]) < 2.5 * mc.fit.slope_err
    with pytest.raises(ValueError, match="only 0"):
        fit_master_curve(ps, rate_min=1e3)


def test_fit_including_independent_regime_is_biased(plateaus) -> None:
    # sanity: the regime split matters -- forcing all tests in flattens the slope
    ps = [p for _, p in plateaus]
    mc = fit_master_curve(ps, gamma0_c=math.inf)
    assert mc.in_fit.sum() == 27
    assert mc.fit.slope > MODEL["SLOPE"] + 3 * mc.fit.slope_err


def test_flow_curve_flat_and_n1_linear() -> None:
    fs = summarise_flow_curve(read_flow_curve(EXAMPLES / "flow_curve.csv"), MODEL["MU_S"])
    assert abs(fs.eta_r_mean - MODEL["ETA_SS"]) < 3 * fs.eta_r_err
    assert fs.flat and abs(fs.slope) < 3 * fs.slope_err + 1e-3
    assert abs(fs.n1_coeff + MODEL["N1_COEFF"]) < 3 * fs.n1_coeff_err


def test_cox_merz_on_constructed_data(plateaus) -> None:
    # flow curve eta_R = 10 (gamma_dot / 1 s^-1)^-0.1 ; compare at omega*gamma0 and at omega
    rate = np.logspace(-2, 3, 30)
    fs = summarise_flow_curve(FlowCurve("f", rate, 2.0 * 10 * rate**-0.1, np.full(30, np.nan)), 2.0)
    ps = [p for _, p in plateaus]
    cm = cox_merz(fs, ps, rate="max")
    x = np.array([p.max_rate for p in ps])
    ok = (x >= 1e-2) & (x <= 1e3)
    np.testing.assert_allclose(cm.eta_r[ok], 10 * x[ok] ** -0.1, rtol=2e-3)
    assert np.all(np.isnan(cm.eta_r[~ok]))
    np.testing.assert_allclose(cm.ratio[ok], cm.eta_star_r[ok] / (10 * x[ok] ** -0.1), rtol=2e-3)
    cm2 = cox_merz(fs, ps, rate="omega")
    np.testing.assert_allclose(cm2.rate, [p.omega for p in ps])
    assert not cm.holds(0.1)  # the OS plateaus are rate dependent; SS is not -> the rule fails
    with pytest.raises(ValueError):
        cox_merz(fs, ps, rate="gamma")  # type: ignore[arg-type]


def test_generator_is_deterministic_and_matches_shipped_files(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("make_synthetic", EXAMPLES / "make_synthetic.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    assert mod.main([str(tmp_path)]) == 0
    for rel in ("timesweeps/timesweep_g1pct_w50.csv", "timesweeps/timesweep_g2pct_w200.csv",
                "flow_curve.csv", "sweep_synthetic.csv", "truth.json",
                "instrument/trios_timesweep_g1pct_w50.txt"):
        assert (tmp_path / rel).read_text() == (EXAMPLES / rel).read_text(), rel
    first = (EXAMPLES / "timesweeps" / "timesweep_g1pct_w50.csv").read_text().splitlines()[0]
    assert "SYNTHETIC" in first
