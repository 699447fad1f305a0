"""Paper figures from result rows: power-law fits, series, and the four figures (drawn with Agg)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from rheodem.cli import main
from rheodem.sweep.collect import write_tables
from rheodem.sweep.figures import (FIGURES, FigureError, case_kind, fit_power_law, relative_rate,
                                   viscosity_series)

PNG = b"\x89PNG\r\n\x1a\n"


def test_power_law_fit_is_exact_on_a_power_law_and_matches_ols():
    x = np.array([0.01, 0.1, 1.0, 10.0, 100.0])
    fit = fit_power_law(x, 3.0 * x**0.2)
    assert fit.slope == pytest.approx(0.2, abs=1e-12) and fit.slope_err == pytest.approx(0.0, abs=1e-12)
    assert fit(np.array([1.0]))[0] == pytest.approx(3.0)
    rng = np.random.default_rng(3)
    y = 5.0 * x ** -0.2 * np.exp(rng.normal(0, 0.05, x.size))
    fit = fit_power_law(x, y)
    ref = stats.linregress(np.log10(x), np.log10(y))
    assert fit.slope == pytest.approx(ref.slope) and fit.slope_err == pytest.approx(ref.stderr)
    assert "±" in fit.label() and fit.label().startswith("slope -0.")
    two = fit_power_law([1.0, 10.0], [1.0, 2.0])
    assert np.isnan(two.slope_err) and "±" not in two.label()
    with pytest.raises(FigureError):
        fit_power_law([1.0, 1.0], [1.0, 2.0])


def _rows():
    """Synthetic finished rows shaped like collect's: SS flat, OS +1/5 (repulsive) and -1/5 (adhesive)."""
    edges = np.linspace(-0.005, 0.2, 42)
    rows = []
    for kind in ("repulsive", "adhesive"):
        for flow in ("steady", "oscillatory"):
            for g0 in ((0.1, 0.5) if flow == "oscillatory" else (None,)):
                for k, sr in enumerate((0.01, 0.1, 1.0, 10.0, 100.0)):
                    for seed in (1, 2):
                        r = {"case": f"{kind[0]}{flow[0]}{g0}{k}{seed}", "sweep": f"{flow}_{kind}",
                             "status": "finished", "flow": flow, "system.seed": seed,
                             "repulsion_force": 1.0, "sr_repl": sr if kind == "repulsive" else 1.0 * sr,
                             "median_gap": 0.05 + (0.01 * k if flow == "oscillatory" else 0.0), "n_frames_used": 5}
                        if kind == "adhesive":
                            r["attraction_force_at_contact"] = 2.0
                            r["attraction.hamaker"] = 0.1 / sr
                            r["sr_attr"] = sr * (1 + 0.01 * seed)
                        else:
                            r["repulsion.sr"] = sr
                        if flow == "oscillatory":
                            slope = 0.2 if kind == "repulsive" else -0.2
                            r.update(strain_amplitude=g0, angular_frequency=0.1, eta_star=4.0 * sr**slope,
                                     eta_star_err=0.05)
                        else:
                            r.update(eta_r=6.0, eta_r_err=0.1)
                        for c, v in (("stokes", 2.0), ("lubrication", 3.0), ("contact_normal", 1.0),
                                     ("repulsion", 0.01), ("attraction", -0.01)):
                            r[f"budget_values.{c}.value"] = v
                            r[f"budget_values.{c}.err"] = 0.1
                        counts = np.histogram(np.random.default_rng(k).normal(0.05 + 0.01 * k, 0.02, 200),
                                              bins=edges)[0]
                        r["gap_histogram.edges"] = json.dumps(edges.tolist())
                        r["gap_histogram.counts"] = json.dumps(counts.tolist())
                        rows.append(r)
    return rows


def test_kinds_and_rates():
    assert case_kind({"repulsion_force": 1.0, "sr_repl": 2.0}) == "repulsive"
    assert case_kind({"repulsion_force": 1.0, "sr_repl": 2.0, "attraction_force_at_contact": 3.0,
                      "sr_attr": 0.5}) == "adhesive"
    assert case_kind({"eta_r": 5.0}) == "none"
    assert relative_rate({"repulsion_force": 1.0, "sr_repl": 2.0, "attraction_force_at_contact": 3.0,
                          "sr_attr": 0.5}) == 0.5
    assert relative_rate({"repulsion_force": 1.0, "sr_repl": None}) is None


def test_viscosity_series_recover_the_slopes():
    series = viscosity_series(_rows())
    by = {(s.kind, s.flow, s.label.split(" [")[0]): s for s in series}
    ss = [s for s in series if s.flow == "steady"]
    assert len(ss) == 2 and all(abs(s.fit.slope) < 1e-9 for s in ss)
    rep = [s for s in series if s.kind == "repulsive" and s.flow == "oscillatory"]
    adh = [s for s in series if s.kind == "adhesive" and s.flow == "oscillatory"]
    assert len(rep) == 2 and len(adh) == 2  # one per gamma0
    assert all(s.fit.slope == pytest.approx(0.2, abs=1e-9) for s in rep)
    assert all(s.fit.slope == pytest.approx(-0.2, abs=0.01) for s in adh)  # x = measured Sr_attr
    assert all(s.sr.size == 10 for s in rep)  # both seeds are points of the series
    assert by  # labels built


@pytest.mark.parametrize("name", list(FIGURES))
def test_each_figure_is_drawn(tmp_path, name):
    out = FIGURES[name](_rows(), tmp_path / f"{name}.png")
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000


def test_figures_refuse_rows_without_data(tmp_path):
    ss_only = [r for r in _rows() if r["flow"] == "steady"]
    with pytest.raises(FigureError, match="oscillatory adhesive"):
        FIGURES["gaps"](ss_only, tmp_path / "g.png")
    with pytest.raises(FigureError, match="median gap"):
        FIGURES["median-gap"](ss_only, tmp_path / "m.png")
    with pytest.raises(FigureError):
        FIGURES["viscosity"]([{"flow": "steady", "eta_r": 5.0}], tmp_path / "v.png")
    with pytest.raises(FigureError, match="no finished case nope"):
        FIGURES["budget"](_rows(), tmp_path / "b.png", cases=["nope"])


def test_figure_command_from_a_results_csv(tmp_path, capsys):
    write_tables(_rows(), tmp_path, parquet=False)
    assert main(["figure", "viscosity", str(tmp_path / "results.csv")]) == 0
    assert (tmp_path / "figures" / "viscosity.png").read_bytes().startswith(PNG)
    out = tmp_path / "gaps.pdf"
    assert main(["figure", "gaps", str(tmp_path / "results.csv"), "--out", str(out), "--kind", "repulsive",
                 "--max-columns", "3"]) == 0
    assert out.read_bytes().startswith(b"%PDF")
    assert main(["figure", "gaps", str(tmp_path / "missing.csv")]) == 1
    assert "neither a sweep directory nor a results CSV" in capsys.readouterr().err
