"""Paper figures from result rows: power-law fits, series, the four figures (drawn with Agg), and the
figures of the transient from result rows + the per-cycle table (value after n cycles, slope vs n, collapse)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from rheodem.cli import main
from rheodem.sweep.collect import CycleTable, write_cycle_tables, write_tables
from rheodem.figures.sweep import CYCLE_FIGURES, FIGURES, FigureError
from rheodem.sweep.cycle_series import case_cycle_series, slopes_vs_cycles, transient_collapses, viscosity_at_cycles
from rheodem.sweep.series import fit_power_law, series_key, viscosity_series
from rheodem.sweep.tables import case_kind, relative_rate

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
                            r.update(eta_r=6.0, eta_r_err=0.1, reference_rate=0.01 * (1 + k))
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


@pytest.mark.parametrize("name", [n for n in FIGURES if n not in CYCLE_FIGURES])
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


# ------------------------------------------------------------------ figures of the transient
SRS = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def _eta_inf(kind, sr):
    """Two regimes: +-1/5 below Sr_crit = 1, flat above."""
    return 4.0 * min(sr, 1.0) ** (0.2 if kind == "repulsive" else -0.2)


def _transient_tables(n_max=600, noise=0.01, seed=0):
    """Result rows and a cycle table of OS cases relaxing as eta_inf(Sr) + exp(-(n Sr^0.3 g0^-0.5 / 30)^0.7).

    Cases of gamma0 = 0.05 at the three lowest Sr are capped at n_max / 2 (not steady); the
    others stop steady at n_max; the adhesive case at the highest Sr is still running.
    """
    rng = np.random.default_rng(seed)
    rows, blocks = [], []
    k = 0
    for kind in ("repulsive", "adhesive"):
        for g0 in (0.05, 0.2):
            for j, sr in enumerate(SRS):
                k += 1
                h = f"{k:03d}e{'r' if kind == 'repulsive' else 'a'}{j}"
                capped = g0 == 0.05 and j < 3
                running = kind == "adhesive" and j == len(SRS) - 1 and g0 == 0.2
                n_run = n_max // 2 if capped else n_max
                n = np.arange(1, n_run + 1)
                x = n * sr**0.3 * g0**-0.5
                eta = _eta_inf(kind, sr) + np.exp(-((x / 30.0) ** 0.7)) + noise * rng.normal(size=n.size)
                row = {"case": h, "sweep": f"os_{kind}", "status": "incomplete" if running else "finished",
                       "flow": "oscillatory", "strain_amplitude": g0, "angular_frequency": 0.1,
                       "flow.strain_amplitude": g0, "repulsion_force": 1.0, "sr_repl": sr, "n_cycles_run": n_run,
                       "stop_reason": None if running else ("cap" if capped else "steady"),
                       "eta_star": float(eta[-10:].mean()), "eta_star_err": float(eta[-10:].std() / 3),
                       "steady": not capped}
                if kind == "adhesive":
                    row.update({"attraction_force_at_contact": 2.0, "attraction.hamaker": 0.1 / sr,
                                "sr_attr": None if running else sr, "sr_repl": 1.0})
                else:
                    row["repulsion.sr"] = sr
                if not running:
                    rows.append(row)
                blocks.append((h, row, n, eta))
        for sr in SRS:  # steady shear, flat
            k += 1
            r = {"case": f"{k:03d}ss", "sweep": f"ss_{kind}", "status": "finished", "flow": "steady",
                 "repulsion_force": 1.0, "sr_repl": sr, "eta_r": 6.0 * (1 + 0.01 * rng.normal()), "eta_r_err": 0.05}
            if kind == "adhesive":
                r.update(attraction_force_at_contact=2.0, sr_attr=sr, sr_repl=1.0)
            rows.append(r)
    cols = {c: [] for c in ("case", "sweep", "status", "flow.strain_amplitude", "flow", "kind", "strain_amplitude",
                            "angular_frequency", "size_ratio", "sr_repl", "sr_attr")}
    counts = []
    for h, row, n, eta in blocks:
        for c in cols:
            cols[c].append(case_kind(row) if c == "kind" else 1.4 if c == "size_ratio" else row.get(c))
        counts.append(n.size)
    table = {}
    for c, v in cols.items():
        arr = np.array(v, dtype=object)
        if all(isinstance(x, (int, float)) or x is None for x in v):
            arr = np.array([np.nan if x is None else x for x in v], dtype=float)
        table[c] = np.repeat(arr, counts)
    n = np.concatenate([b[2] for b in blocks])
    eta = np.concatenate([b[3] for b in blocks])
    table.update(n=n, gamma_tot=4 * table["strain_amplitude"] * n, eta_prime=eta, eta_double_prime=0 * eta,
                 eta_star=eta)
    return rows, CycleTable(table)


def test_cases_of_the_cycle_table_and_their_states():
    rows, table = _transient_tables()
    cases = case_cycle_series(rows, table)
    assert len(cases) == 36
    states = [c.state for c in cases]
    assert states.count("capped") == 6 and states.count("steady") == 29 and states.count("running") == 1
    assert {c.case: c.state for c in cases}["001er0"] == "capped"
    running = [c for c in cases if c.state == "running"][0]
    assert running.kind == "adhesive" and running.sr is None and running.final is None  # Sr_attr not measured yet
    assert all(c.sr == c.meta["sr_repl"] for c in cases if c.kind == "repulsive")
    assert series_key({"sweep": "a", "flow": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1,
                       "repulsion.sr": 1.0, "system.seed": 3}) == \
        series_key({"sweep": "a", "flow": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1,
                    "repulsion.sr": 5.0, "system.seed": 4})


def test_viscosity_at_fixed_cycle_numbers():
    rows, table = _transient_tables()
    got = viscosity_at_cycles(rows, table, ns=(40, 400), window=10)
    rep = {(s.key[3], s.n): s for s in got if s.kind == "repulsive"}   # key: kind, sweep, flow, g0, ...
    # gamma0 = 0.05: three cases capped at 300 cycles -> longest common n is 300; n = 400 is left out
    # (those three have no value there), the six steady ones enter every n with their plateaus
    assert {k[1] for k in rep if k[0] == 0.05} == {40, 300, "final"}
    assert rep[(0.05, 40)].sr.size == 9 and rep[(0.05, 300)].sr.size == 9
    # gamma0 = 0.2 (all nine steady at cycle 600): beyond their stop they hold their plateaus
    late = {s.n: s for s in viscosity_at_cycles(rows, table, ns=(40, 800), window=10)
            if s.kind == "repulsive" and s.key[3] == 0.2}
    by_case = {c.case: c for c in case_cycle_series(rows, table)}
    assert late[800].sr.size == 9
    assert all(late[800].eta[i] == by_case[h].final[0] for i, h in enumerate(late[800].cases))
    assert 800 not in {s.n for s in viscosity_at_cycles(rows, table, ns=(40, 800), window=10)
                       if s.kind == "repulsive" and s.key[3] == 0.05}   # its capped cases stopped at 300
    assert {k[1] for k in rep if k[0] == 0.2} == {40, 400, 600, "final"}
    # the value after n cycles is the mean of cycles n - 9 .. n
    c = [c for c in case_cycle_series(rows, table) if c.case == "013er3"][0]
    s40 = rep[(0.2, 40)]
    i = s40.cases.index("013er3")
    assert s40.eta[i] == pytest.approx(c.eta_star[30:40].mean())
    assert 0 < s40.err[i] < 0.02
    final = rep[(0.05, "final")]
    assert final.state.count("capped") == 3 and final.state.count("steady") == 6
    # long runs: the two-regime fit recovers +1/5 and Sr_crit = 1 (transient gone)
    fit = rep[(0.2, 600)].fit
    assert fit.preferred == "two_regime"
    assert abs(fit.slope - 0.2) < 3 * fit.slope_err + 0.005
    assert fit.sr_crit_ci[0] < 1.0 < fit.sr_crit_ci[1]
    # the adhesive series without its running case (no measured Sr_attr)
    adh = [s for s in got if s.kind == "adhesive" and s.n == "final" and s.key[3] == 0.2][0]
    assert adh.sr.size == 8 and abs(adh.fit.slope + 0.2) < 3 * adh.fit.slope_err + 0.005
    with pytest.raises(FigureError, match="below the window"):
        viscosity_at_cycles(rows, table, ns=(5,), window=10)


def test_slope_against_cycle_number():
    rows, table = _transient_tables()
    series = slopes_vs_cycles(rows, table, window=10)
    assert {s.kind for s in series} == {"repulsive", "adhesive"}
    s = [x for x in series if x.kind == "repulsive" and x.key[3] == 0.2][0]
    assert s.n[0] == 10 and s.n[-1] == 600 and np.all(np.diff(s.n) > 0)
    assert abs(s.slope[-1] - 0.2) < 3 * s.err[-1] + 0.005
    assert np.all(s.ci_low <= s.slope) and np.all(s.slope <= s.ci_high)
    assert s.preferred[-1] == "two_regime" and np.all(s.n_points == 9)
    # early on the transient (faster at high Sr) dominates: the apparent slope differs from +1/5
    assert abs(s.slope[0] - 0.2) > 0.05
    fixed = slopes_vs_cycles(rows, table, ns=[50, 100], window=10)
    assert all(list(x.n) == [50, 100] for x in fixed)


def test_transient_collapse_per_group():
    rows, table = _transient_tables()
    groups = transient_collapses(rows, table, window=10, n_bootstrap=30, normalise="amplitude")
    assert len(groups) == 2  # repulsive, adhesive; gamma0 inside each group
    for label, cases, tc in groups:
        assert not isinstance(tc, str), tc
        assert {c.gamma0 for c in cases} == {0.05, 0.2} and tc.beta_fitted
        assert abs(tc.alpha - 0.3) < 3 * tc.alpha_err + 0.01 and abs(tc.beta + 0.5) < 3 * tc.beta_err + 0.02
        assert tc.collapsed and tc.quality < tc.quality_reference["n"]


@pytest.mark.parametrize("name", sorted(CYCLE_FIGURES))
def test_each_transient_figure_is_drawn_from_the_tables(tmp_path, name):
    rows, table = _transient_tables()
    out = FIGURES[name](rows, tmp_path / f"{name}.png", cycles=table)
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000


def test_transient_figures_refuse_bad_input(tmp_path):
    rows, table = _transient_tables()
    for name in sorted(CYCLE_FIGURES):
        with pytest.raises(FigureError, match="needs the per-cycle table"):
            FIGURES[name](rows, tmp_path / "x.png")
        with pytest.raises(FigureError, match="no column"):
            FIGURES[name](rows, tmp_path / "x.png", cycles={"case": np.array(["a"]), "n": np.array([1])})
    ss_only = {k: v[:0] for k, v in table.columns.items()}
    with pytest.raises(FigureError, match="no oscillatory"):
        FIGURES["viscosity-n"](rows, tmp_path / "x.png", cycles=ss_only)
    with pytest.raises(FigureError, match="window"):
        FIGURES["slope-n"](rows, tmp_path / "x.png", cycles=table, window=0)
    with pytest.raises(FigureError, match="cycles must be"):
        FIGURES["transient"](rows, tmp_path / "x.png", cycles=42)


def test_transient_figure_commands_from_results_and_cycles_csv(tmp_path, capsys):
    rows, table = _transient_tables(n_max=200)
    write_tables(rows, tmp_path, parquet=False)
    res = tmp_path / "results.csv"
    assert main(["figure", "transient", str(res)]) == 1
    assert "needs the per-cycle table" in capsys.readouterr().err
    write_cycle_tables(table, tmp_path, parquet=False)
    assert main(["figure", "viscosity-n", str(res)]) == 0  # cycles.csv next to results.csv
    assert (tmp_path / "figures" / "viscosity-n.png").read_bytes().startswith(PNG)
    out = tmp_path / "slope.pdf"
    assert main(["figure", "slope-n", str(res), str(tmp_path / "cycles.csv"), "--n", "20,50,100",
                 "--out", str(out)]) == 0
    assert out.read_bytes().startswith(b"%PDF")
    named = tmp_path / "named"
    named.mkdir()
    (named / "quick_os.csv").write_text(res.read_text())
    (named / "quick_os_cycles.csv").write_text((tmp_path / "cycles.csv").read_text())
    assert main(["figure", "transient", str(named / "quick_os.csv"), "--normalise", "amplitude"]) == 0
    assert main(["figure", "viscosity-n", str(res), "--n", "4,x"]) == 1
    assert "--n" in capsys.readouterr().err
