"""Sweep tables, shift factors and the experiment-on-simulation overlay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rheodem.analysis.statistics import power_law_fit
from rheodem.experiment.overlay import (
    ExperimentTable,
    overlay,
    read_experiment_table,
    read_sweep_table,
    shift_factors,
)
from rheodem.experiment.readers import ExperimentFileError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "experiment"
MODEL = json.loads((EXAMPLES / "truth.json").read_text())["model"]


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_read_synthetic_sweep_table() -> None:
    sw = read_sweep_table(EXAMPLES / "sweep_synthetic.csv")
    assert sw.sr_column == "sr_attr"  # sr_repl is empty throughout
    assert sw.ss_sr.size == 9 and sw.os_sr.size == 13 and sw.skipped == 0
    m, e = sw.ss_mean
    assert abs(m - MODEL["SIM_ETA_SS"]) < 3 * e
    thin = sw.os_sr <= 1.0
    f = power_law_fit(sw.os_sr[thin], sw.os_eta_star[thin])
    assert abs(f.slope - MODEL["SIM_SLOPE"]) < 3 * f.slope_err


def test_sweep_table_tolerates_extra_columns_and_empty_cells(tmp_path: Path) -> None:
    p = write(tmp_path, "s.csv",
              "# produced by a sweep\nid,flow,eta_r,eta_star,sr_attr,sr_repl,extra\n"
              "a,steady,6.0,,0.1,,x\n"
              "b,oscillatory,,5.0,0.1,2.0,\n"
              "c,OS,,4.0,1.0,,\n"
              "d,oscillatory,,,0.5,,\n"   # no value: skipped
              "e,,,,,,\n")               # empty row: skipped
    sw = read_sweep_table(p)
    np.testing.assert_allclose(sw.os_sr, [0.1, 1.0])
    np.testing.assert_allclose(sw.os_eta_star, [5.0, 4.0])
    np.testing.assert_allclose(sw.ss_eta_r, [6.0])
    assert sw.skipped == 2
    assert np.all(np.isnan(sw.os_eta_star_err))
    sw2 = read_sweep_table(p, sr_column="sr_repl")
    np.testing.assert_allclose(sw2.os_sr, [2.0])


def test_sweep_table_errors(tmp_path: Path) -> None:
    p = write(tmp_path, "s.csv", "flow,eta_star\noscillatory,3\n")
    with pytest.raises(ExperimentFileError, match="missing column.*sr_attr' or 'sr_repl") as ei:
        read_sweep_table(p)
    assert str(p) in str(ei.value)
    p = write(tmp_path, "s.csv", "flow,eta_star,sr_attr\noscillatory,3,0.1\noscillatory,three,0.2\n")
    with pytest.raises(ExperimentFileError) as ei:
        read_sweep_table(p)
    assert (ei.value.row, ei.value.column) == (3, "eta_star")
    assert str(ei.value) == f"{p}, row 3, column 'eta_star': non-numeric value 'three'"
    p = write(tmp_path, "s.csv", "flow,eta_star,sr_attr\nsheared,3,0.1\n")
    with pytest.raises(ExperimentFileError, match="row 2, column 'flow': unknown flow 'sheared'"):
        read_sweep_table(p)


def _exact_case(a_v: float = 0.8, a_h: float = 0.5, s: float = -0.2):
    """Exact power laws: simulation eta*_R = 6.5 Sr^s, experiment = (6.5/a_v) (a_h x)^s."""
    x = np.logspace(-2, 2, 12)
    y_exp = (6.5 / a_v) * (a_h * x) ** s
    sr = np.logspace(-3, 0, 8)
    sim = power_law_fit(sr, 6.5 * sr**s)
    return x, y_exp, sim


def test_shift_factors_exact() -> None:
    x, y, sim = _exact_case()
    ss_sim, ss_exp = 6.5, 6.5 / 0.8
    f = shift_factors(x, y, sim, ss_sim, exp_eta_r_ss=ss_exp, vertical="ss", horizontal="sr_crit", sr_crit=1.0)
    assert f.vertical == pytest.approx(0.8, rel=1e-10)
    # the experiment reaches its SS level 6.5/0.8 where a_h x = 1 -> rate_crit = 2, a_h = 0.5
    assert f.rate_crit == pytest.approx(2.0, rel=1e-9)
    assert f.horizontal == pytest.approx(0.5, rel=1e-9)
    assert f.rms_log_residual < 1e-10
    # least squares gives the same answers with the other factor fixed
    fv = shift_factors(x, y, sim, ss_sim, vertical="fit", horizontal=0.5)
    assert fv.vertical == pytest.approx(0.8, rel=1e-9) and fv.vertical_method == "fit"
    fh = shift_factors(x, y, sim, ss_sim, vertical=0.8, horizontal="fit")
    assert fh.horizontal == pytest.approx(0.5, rel=1e-9) and fh.horizontal_method == "fit"
    # a given rate_crit is used as is
    fr = shift_factors(x, y, sim, ss_sim, exp_eta_r_ss=ss_exp, rate_crit=4.0, sr_crit=2.0)
    assert fr.horizontal == pytest.approx(0.5)


def test_shift_factor_errors() -> None:
    x, y, sim = _exact_case()
    with pytest.raises(ValueError, match="cannot fit both"):
        shift_factors(x, y, sim, 6.5, vertical="fit", horizontal="fit")
    with pytest.raises(ValueError, match="needs the experimental SS"):
        shift_factors(x, y, sim, 6.5, vertical="ss")
    with pytest.raises(ValueError, match="needs rate_crit"):
        shift_factors(x, y, sim, 6.5, vertical="fit", horizontal="sr_crit")
    with pytest.raises(ValueError, match="must be positive"):
        shift_factors(x, y, sim, 6.5, vertical=-1.0, horizontal=1.0)


def test_overlay_of_synthetic_sets_collapses() -> None:
    # experimental plateaus straight from the model (K (w g0)^SLOPE) for gamma0 < 1
    rate = np.logspace(np.log10(0.025), 2, 15)
    exp = ExperimentTable("e", rate, MODEL["K"] * rate ** MODEL["SLOPE"], np.full(15, 0.05),
                          np.ones(15, bool), MODEL["ETA_SS"])
    sw = read_sweep_table(EXAMPLES / "sweep_synthetic.csv")
    ov = overlay(exp, sw)
    m_ss = sw.ss_mean[0]
    assert ov.factors.vertical == pytest.approx(m_ss / MODEL["ETA_SS"])
    rate_crit = (MODEL["ETA_SS"] / MODEL["K"]) ** (1 / MODEL["SLOPE"])
    assert ov.factors.rate_crit == pytest.approx(rate_crit, rel=1e-6)
    assert ov.factors.horizontal == pytest.approx(1.0 / rate_crit, rel=1e-6)
    # the experimental slope is invariant under the shift; the simulated one is fitted below Sr_crit
    assert ov.exp_fit.slope == pytest.approx(MODEL["SLOPE"], abs=1e-9)
    assert abs(ov.sim_fit.slope - MODEL["SIM_SLOPE"]) < 3 * ov.sim_fit.slope_err
    assert ov.sim_fit.n == 10  # the three Newtonian points above Sr_crit are not fitted
    assert ov.factors.rms_log_residual < 0.02  # the two sets collapse (2 % noise, slopes -0.19 vs -0.2)


def test_read_experiment_table_csv_and_json(tmp_path: Path) -> None:
    p = write(tmp_path, "p.csv", "source,gamma0,omega,eta_star_r,eta_star_r_err,regime\n"
                                 "a,0.01,5,10,0.1,omega-dependent\nb,2,5,7,0.1,omega-independent\n")
    t = read_experiment_table(p)
    np.testing.assert_allclose(t.max_rate, [0.05, 10.0])
    assert t.use.tolist() == [True, False] and t.eta_r_ss is None
    j = write(tmp_path, "f.json", json.dumps({"tests": [{"gamma0": 0.01, "omega": 5, "eta_star_r": 10,
                                                         "in_fit": True}],
                                              "flow_curve": {"eta_r_mean": 8.0}}))
    tj = read_experiment_table(j)
    assert tj.eta_r_ss == 8.0 and tj.max_rate.tolist() == [0.05]
    bad = write(tmp_path, "b.csv", "max_rate,eta_star_r\n0.1,x\n")
    with pytest.raises(ExperimentFileError, match=r"row 2, column 'eta_star_r': non-numeric value 'x'"):
        read_experiment_table(bad)
    bad = write(tmp_path, "b.csv", "max_rate,viscosity\n0.1,2\n")
    with pytest.raises(ExperimentFileError, match="missing column.*'eta_star_r'"):
        read_experiment_table(bad)
    np.testing.assert_allclose(t.eta_star_r_err, [0.1, 0.1])
