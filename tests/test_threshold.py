"""The reversibility-threshold analysis against synthetic activity series with known answers:
an absorbing decay, a decay to a steady active fraction, a run stopped on the way, and
gamma_c, its bracket and the relaxation-time law from ensembles built on known laws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rheodem.analysis.threshold import RelaxationLaw, ThresholdEstimate, activity_relaxation
from rheodem.sweep.threshold_study import (ThresholdCase, amplitude_table, estimate_threshold, phase_points,
                                           quiet_cycle, relaxation_law, relaxation_times)


def _msd(d):
    """<dy^2> of a gradient diffusivity series D_yy = <dy^2> / 2."""
    return 2.0 * np.asarray(d, float)


def test_absorbing_decay_gives_its_time_constant():
    n = np.arange(1, 121, dtype=float)
    r = activity_relaxation(n, _msd(0.05 * np.exp(-(n - 1) / 30.0)), "absorbing")
    assert r.state == "absorbing" and r.n_absorbing == 120 and not r.tau_censored
    assert r.tau == pytest.approx(30.0, rel=1e-6) and r.d_yy == 0.0


def test_decay_to_a_steady_diffusive_state():
    rng = np.random.default_rng(1)
    n = np.arange(1, 81, dtype=float)
    d = 0.3 + 0.6 * np.exp(-(n - 1) / 5.0) + rng.normal(0, 0.01, n.size)
    f = np.clip(0.9 + rng.normal(0, 0.01, n.size), 0, 1)
    r = activity_relaxation(n, _msd(d), "steady", f)
    assert r.state == "active" and r.drift_steady and not r.tau_censored
    assert r.tau == pytest.approx(5.0, rel=0.15)
    assert r.d_yy == pytest.approx(0.3, abs=0.01) and r.f_last == pytest.approx(0.9, abs=0.01)


def test_run_stopped_on_the_way_is_relaxing_and_censored():
    n = np.arange(1, 61, dtype=float)
    r = activity_relaxation(n, _msd(0.5 * np.exp(-(n - 1) / 500.0)), "cap")
    assert r.state == "relaxing" and r.tau_censored and not r.drift_steady


def test_sub_diffusive_run_is_quiet_not_active():
    """D_yy falls from 0.05 to 1e-5 a^2 per cycle in three cycles and stays (weak repulsion still
    pushes, the run never absorbed): the reversible side, with the time its diffusion took to
    vanish; the active fraction at 0.01 a can stay high meanwhile, and does not decide."""
    n = np.arange(1, 61, dtype=float)
    d = np.where(n < 4, 0.05 * 0.2 ** (n - 1), 1e-5)
    r = activity_relaxation(n, _msd(d), "cap", np.full(n.size, 0.8))
    assert r.state == "quiet" and not r.tau_censored and r.d_yy == pytest.approx(1e-5)
    assert 0.3 < r.tau < 2.0 and r.f_last == pytest.approx(0.8)
    assert r.n_state == 3 and not r.n_state_bound  # D_yy(2) = 0.01 is the last at the floor
    # the same series is active if the diffusivity floor is put below it
    assert activity_relaxation(n, _msd(d), "cap", d_min=1e-6).state == "active"


def test_bad_rows_are_refused():
    with pytest.raises(ValueError, match="msd_y"):
        activity_relaxation([1, 2], [0.1], "cap")
    with pytest.raises(ValueError, match="unknown state"):
        ThresholdEstimate().compute([1.0], ["a"], ["steady"], [0.1])


def _ensemble(gc=1.2, beta=1.0, packings=4, noise=0.005, seed=2):
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(packings):
        for g in (0.2, 0.5, 0.8, 1.6, 2.0, 2.5, 3.0):
            if g < gc:
                rows.append((g, f"seed {p}", "absorbing", 0.0))
            else:
                rows.append((g, f"seed {p}", "active", 0.5 * (g - gc) ** beta + rng.normal(0, noise)))
    return [np.array(c) if k not in (1, 2) else np.array(c, dtype=object) for k, c in enumerate(zip(*rows))]


def test_threshold_from_a_known_onset_law():
    t = ThresholdEstimate(n_bootstrap=300).compute(*_ensemble())
    assert t.bracket == (0.8, 1.6)
    assert t.gamma_half == pytest.approx(1.2)  # share of active packings 0 at 0.8, 1 at 1.6
    on = t.onset
    assert not on["beta_fixed"] and on["amplitudes"] == 4
    assert t.gamma_c == pytest.approx(1.2, abs=0.05) and on["beta"] == pytest.approx(1.0, abs=0.1)
    lo, hi = t.gamma_c_ci
    assert lo <= 1.2 <= hi and hi - lo < 0.3
    assert t.gamma_c_packings is not None
    d = t.to_dict()
    assert d["packings"] == 4 and [r["gamma0"] for r in d["table"]] == [0.2, 0.5, 0.8, 1.6, 2.0, 2.5, 3.0]


def test_onset_fit_pinned_at_a_reversible_amplitude_cuts_the_interval_there():
    """Active runs whose line extrapolates below 1.2, where every packing is quiet: the fit sits
    at the bracket's end and says so; gamma_c is then the middle of the reversible bracket (1.2
    to the first amplitude with no reversible packing), and its interval that bracket."""
    g, st, d = [], [], []
    for seed in range(3):
        g += [1.0, 1.2, 1.3, 1.5, 2.0, 3.0]
        st += ["quiet", "quiet", "active", "active", "active", "active"]
        d += [0.0, 0.0] + [0.5 * (x - 1.0) + 0.002 * seed for x in (1.3, 1.5, 2.0, 3.0)]
    pk = np.array([f"seed {k // 6}" for k in range(len(g))], dtype=object)
    t = ThresholdEstimate(n_bootstrap=0).compute(np.array(g), pk, np.array(st, dtype=object), np.array(d))
    assert t.bracket == (1.2, 1.3)
    assert t.onset["pinned"] and t.onset["gamma_c"] == pytest.approx(1.2)
    assert t.bracket_reversible == (1.2, 1.3) and t.gamma_c == pytest.approx(1.25)
    assert t.gamma_c_ci == (1.2, 1.3)
    # a packing still relaxing at 1.25, the others active: no packing reversible there, so the
    # reversible bracket closes at 1.25 while the all-active bracket stays at 1.3
    g2, st2, d2 = g + [1.25] * 3, st + ["relaxing", "active", "active"], d + [0.02, 0.03, 0.03]
    pk2 = np.concatenate([pk, np.array(["seed 0", "seed 1", "seed 2"], dtype=object)])
    t2 = ThresholdEstimate(n_bootstrap=0).compute(np.array(g2), pk2, np.array(st2, dtype=object), np.array(d2))
    assert t2.bracket == (1.2, 1.3) and t2.bracket_reversible == (1.2, 1.25)
    assert t2.onset["pinned"] and t2.gamma_c == pytest.approx(1.225) and t2.gamma_c_ci == (1.2, 1.25)
    free = ThresholdEstimate(n_bootstrap=0).compute(*_ensemble())
    assert not free.onset["pinned"]


def _law_rows(gc=1.2, nu=1.3, seed=0, spread=0.1):
    """Per-amplitude times tau = 5 |gamma0 - gamma_c|^-nu with a scatter of ``spread`` in ln tau."""
    rng = np.random.default_rng(seed)
    amps = (0.6, 0.8, 1.0, 1.1, 1.3, 1.4, 1.6, 2.0)
    tau = [5.0 * abs(a - gc) ** -nu * math.exp(rng.normal(0, spread)) for a in amps]
    return list(amps), ["below" if a < gc else "above" for a in amps], tau


def test_relaxation_law_recovers_nu_on_both_sides_at_its_level():
    """nu = 1.3 on both sides, 4 amplitudes each: the estimate is close, and over 200 synthetic
    sets the 95 % interval holds the true exponent in 90-99 % of them."""
    g, side, tau = _law_rows()
    law = RelaxationLaw().compute(g, side, tau, np.full(8, np.nan), np.zeros(8, bool), 1.2, (1.15, 1.25))
    for s in ("below", "above"):
        f = law.fits[s]
        assert f["nu"] == pytest.approx(1.3, abs=0.15) and f["dof"] == 2 and len(f["amplitudes"]) == 4
        assert f["nu_ci"][0] < 1.3 < f["nu_ci"][1]
    # gamma_c at the ends of its interval: the same fit about the other gamma_c
    lo, hi = law.nu_at_gamma_c_ends["below"]
    assert lo == pytest.approx(RelaxationLaw().compute(g, side, tau, np.full(8, np.nan), np.zeros(8, bool), 1.15)
                               .fits["below"]["nu"])
    assert lo < law.fits["below"]["nu"] < hi  # a gamma_c further from the amplitudes flattens the law
    for s in ("below", "above"):  # gamma_c free as well: both come back from four amplitudes
        j = law.joint[s]
        assert j["dof"] == 1 and j["gamma_c"] == pytest.approx(1.2, abs=3 * j["gamma_c_err"] + 0.02)
        assert j["nu"] == pytest.approx(1.3, abs=3 * j["nu_err"] + 0.1)
    hits = 0
    for seed in range(200):
        g, side, tau = _law_rows(seed=seed)
        lo, hi = RelaxationLaw().compute(g, side, tau, np.full(8, np.nan), np.zeros(8, bool), 1.2).fits["above"]["nu_ci"]
        hits += lo <= 1.3 <= hi
    assert 180 <= hits <= 198


def test_relaxation_law_leaves_out_bounds_and_the_amplitude_at_gamma_c():
    g = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
    side = ["below", "below", "below", "above", "above", "above"]
    tau = [6.0, 8.0, 15.0, 2.2, 3.1, 1.0]
    bound = [False, False, False, False, False, True]
    law = RelaxationLaw().compute(g, side, tau, np.full(6, np.nan), bound, 1.2)  # a gamma_c pinned at 1.2
    below, above = law.fits["below"], law.fits["above"]
    assert below["amplitudes"] == [1.0, 1.1] and below["dof"] == 0 and below["nu_ci"] is None
    assert below["nu"] == pytest.approx(math.log(8 / 6) / math.log(0.2 / 0.1))  # the line through two points
    assert above["amplitudes"] == [1.3, 1.4]
    assert [p["used"] for p in law.points] == [True, True, False, True, True, False]
    assert law.nu_at_gamma_c_ends == {"below": [], "above": []}
    assert law.joint == {"below": None, "above": None}  # two amplitudes a side: gamma_c cannot be freed
    with pytest.raises(ValueError, match="unknown side"):
        RelaxationLaw().compute([1.0], ["left"], [1.0], [np.nan], [False], 1.2)
    with pytest.raises(ValueError, match="gamma_c"):
        RelaxationLaw().compute([1.0], ["below"], [1.0], [np.nan], [False], float("nan"))


def test_relaxation_times_from_runs_quiet_and_active():
    """Below: the geometric mean of the packings' times to the quiet state; above: the approach
    of the mean D_yy to its plateau (tau 4 cycles); a relaxing packing makes the amplitude's time
    a bound; quiet from the start is below resolution."""
    n = np.arange(1, 121, dtype=float)
    rng = np.random.default_rng(5)
    cases = []
    for seed, t in zip((1, 2, 3), (5.0, 10.0, 20.0)):  # quiet when 0.2 exp(-(n-1)/t) < 1e-2
        cases.append(_case("repulsive", 1.0, seed, 0.2 * np.exp(-(n - 1) / t), "steady"))
        cases.append(_case("repulsive", 1.5, seed, 0.2 + 0.3 * np.exp(-(n - 1) / 4.0) + rng.normal(0, 0.005, n.size),
                           "steady"))
        cases.append(_case("repulsive", 0.2, seed, np.full(n.size, 1e-5), "steady"))
    cases.append(_case("repulsive", 1.2, 1, 0.2 * np.exp(-(n - 1) / 8.0), "steady"))
    cases.append(_case("repulsive", 1.2, 2, 0.05 + 0.2 * np.exp(-(n - 1) / 300.0), "cap"))  # still falling: relaxing
    rows = {(r["gamma0"], r["side"]): r for r in relaxation_times(cases, "repulsive")}
    q = [quiet_cycle(c) for c in cases if c.gamma0 == 1.0]
    assert rows[1.0, "below"]["times"] == q and not rows[1.0, "below"]["bound"]
    assert rows[1.0, "below"]["tau"] == pytest.approx(math.exp(np.mean(np.log(q))))
    assert rows[1.5, "above"]["tau"] == pytest.approx(4.0, rel=0.1) and not rows[1.5, "above"]["bound"]
    assert rows[1.5, "above"]["d_plateau"] == pytest.approx(0.2, abs=0.01)
    assert rows[0.2, "below"]["tau"] is None and rows[0.2, "below"]["bound"]
    assert rows[1.2, "below"]["bound"] and rows[1.2, "below"]["undecided"] == 1
    est = estimate_threshold(cases, "repulsive")
    law = relaxation_law(cases, "repulsive", est)
    assert law["gamma_c"] == est.gamma_c and len(law["times"]) == len(law["points"]) == 4
    assert relaxation_law(cases, "none", estimate_threshold(cases, "none")) is None


def test_interval_covers_the_true_threshold_at_its_level():
    """Over 100 synthetic ensembles the 95 % interval of gamma_c holds the true 1.2 in 88-100 %."""
    hits = 0
    for seed in range(100):
        lo, hi = ThresholdEstimate(n_bootstrap=0).compute(*_ensemble(seed=seed)).gamma_c_ci
        hits += lo <= 1.2 <= hi
    assert 88 <= hits <= 100


def test_one_packing_has_no_interval_and_two_amplitudes_extrapolate_a_line():
    g = np.array([0.5, 1.0, 2.0, 3.0])
    st = np.array(["quiet", "relaxing", "active", "active"], dtype=object)
    t = ThresholdEstimate().compute(g, np.array(["seed 1"] * 4, dtype=object), st,
                                    np.array([0.0, 0.2, 0.4, 0.8]))
    assert t.bracket == (0.5, 2.0) and t.gamma_c_ci is None
    assert t.onset["beta_fixed"] and t.gamma_c == pytest.approx(1.0)  # 0.4 (g - 1.0): f = 0 at 1.0
    assert t.onset_in_bracket
    # a reversible run at 1.2, above the line's root: the bracket's middle is used instead
    st2 = np.array(["quiet", "quiet", "active", "active"], dtype=object)
    t2 = ThresholdEstimate().compute(np.array([0.5, 1.2, 2.0, 3.0]), np.array(["seed 1"] * 4, dtype=object), st2,
                                     np.array([0.0, 0.0, 0.4, 0.8]))
    assert t2.bracket == (1.2, 2.0) and t2.onset_in_bracket is False and t2.gamma_c == pytest.approx(1.6)


def _case(kind, g, seed, d, reason, eta=3.0):
    n = np.arange(1, d.size + 1, dtype=float)
    f = np.clip(10 * d, 0, 1)
    return ThresholdCase(f"{kind}{g}{seed}", kind, 1e-2 if kind == "repulsive" else None, g, f"seed {seed}", 0.4,
                         "finished", reason, np.full(d.size, eta), np.full(d.size, eta), np.full(d.size, 0.1),
                         activity_relaxation(n, _msd(d), reason, f), {"active_fraction": f, "msd_y": _msd(d)})


def test_study_tables_phase_points_and_figures(tmp_path):
    from rheodem.figures.threshold import figure_phase_map, figure_threshold
    n = np.arange(1, 61, dtype=float)
    rng = np.random.default_rng(4)
    noise = lambda: rng.normal(0, 0.01, n.size)  # noqa: E731  (a steady state fluctuates)
    cases = []
    for seed in (1, 2, 3):
        cases.append(_case("repulsive", 0.5, seed, np.exp(-(n - 1) / 4.0), "absorbing"))
        cases.append(_case("repulsive", 2.0, seed, 0.3 + 0.5 * np.exp(-(n - 1) / 3.0) + noise(), "steady"))
        cases.append(_case("repulsive", 3.0, seed, 0.6 + 0.3 * np.exp(-(n - 1) / 2.0) + noise(), "steady"))
        cases.append(_case("none", 1.0, seed, np.exp(-(n - 1) / 500.0), "cap"))
    tab = amplitude_table(cases, "repulsive")
    assert [r["gamma0"] for r in tab] == [0.5, 2.0, 3.0]
    # exp(-(n-1)/4) falls below 1e-2 at n = 19.4; its 5-cycle mean two cycles later
    assert tab[0]["quiet_cycle"] == [21, 21, 21] and tab[1]["quiet_cycle"] == [None, None, None]
    assert tab[0]["states"]["absorbing"] == 3 and tab[1]["states"]["active"] == 3
    assert tab[1]["d_yy"] == pytest.approx(0.3, abs=0.01) and tab[1]["eta_prime"] == pytest.approx(3.0)
    est = estimate_threshold(cases, "repulsive")
    assert est.bracket == (0.5, 2.0) and 0.5 <= est.gamma_c < 2.0
    assert estimate_threshold(cases, "adhesive") is None
    law_rows = [{"case": "a", "gamma0": "0.1", "sr_repl": "0.001", "stop_reason": "absorbing", "n_absorbing": "300",
                 "cycles": "300"},
                {"case": "b", "gamma0": "0.2", "sr_repl": "0.01", "stop_reason": "cap", "n_absorbing": "2000",
                 "cycles": "2000"},
                {"case": "c", "gamma0": "0.2", "sr_repl": "0.1", "stop_reason": "cap", "n_absorbing": "2000",
                 "cycles": "2000"}]
    adh = [{"strain_amplitude": 0.1, "sr_attr": 0.08, "stop_reason": "cap", "n_cycles": 200}]
    pts = phase_points(cases, law_rows, adh, law_msd={"b": ([1, 2, 3], [0.3, 1e-3, 1e-6]), "c": ([1, 2], [0.3, 0.3])})
    assert len(pts) == len(cases) + 4
    none = [p for p in pts if p["source"] == "threshold" and p["sr"] is None]
    assert len(none) == 3 and all(p["state"] == "relaxing" and p["bound"] and p["n_state"] == 60 for p in none)
    act = [p for p in pts if p["source"] == "threshold" and p["state"] == "active"]
    assert act and all(not p["bound"] for p in act)
    law = [p for p in pts if p["source"] == "law"]
    assert [(p["state"], p["n_state"], p["bound"]) for p in law] == [
        ("absorbing", 300.0, False), ("quiet", 2.0, False), ("relaxing", 2000.0, True)]
    assert [p["state"] for p in pts if p["panel"] == "adhesive"] == ["aggregating"]
    d = {"repulsive": est.to_dict(), "none": None}
    assert figure_threshold(cases, tmp_path / "t.png", d).stat().st_size > 10000
    assert figure_phase_map(pts, tmp_path / "p.png", d).stat().st_size > 10000


def test_the_study_sweep_files_expand_and_keep_the_largest_rate():
    """examples/threshold: every sweep file loads (each case validated), and every OS case of the
    threshold and steady sweeps has gamma0 omega = 0.01 and kn = 2000 (the design: the ratios of
    the force scales to the viscous one do not change with the amplitude)."""
    from pathlib import Path

    from rheodem.sweep.spec import load_sweep
    here = Path(__file__).resolve().parents[1] / "examples" / "threshold"
    expected = {"threshold_repulsive": 36, "threshold_none": 36, "threshold_repulsive_long": 18,
                "threshold_none_long": 15, "adhesive_long": 2, "steady_os_repulsive": 21,
                "steady_os_adhesive": 21, "steady_ss_repulsive": 21, "steady_ss_adhesive": 21}
    for name, count in expected.items():
        spec = load_sweep(here / f"{name}.toml")
        assert len(spec.cases) == count, name
        for case in spec.cases:
            flow = case.config["flow"]
            if name.startswith(("threshold", "steady_os")):
                assert flow["strain_amplitude"] * flow["angular_frequency"] == pytest.approx(0.01, rel=1e-3)
                assert case.config["contact"]["kn"] == 2000.0


def test_steady_fig2_points_count_only_steady_runs_and_fit_the_slope(tmp_path):
    from rheodem.figures.threshold import figure_steady_viscosity
    from rheodem.sweep.threshold_study import steady_fits, steady_viscosity
    rows = []
    rng = np.random.default_rng(3)
    srs = [1e-3, 3.162e-3, 1e-2, 3.162e-2, 1e-1, 3.162e-1, 1.0]
    for seed in (1, 2, 3):
        for sr in srs:
            eta = 5.0 * sr ** 0.1 * (1 + rng.normal(0, 0.005))
            stop = "cap" if (seed == 3 and sr == 1.0) else "steady"
            rows.append({"flow": "oscillatory", "status": "finished", "stop_reason": stop, "sr_repl": sr,
                         "repulsion_force": 1.0, "repulsion.sr": sr, "eta_star": eta, "eta_star_err": 0.01})
            rows.append({"flow": "steady", "status": "finished", "sr_repl": sr, "repulsion_force": 1.0,
                         "repulsion.sr": sr, "eta_r": 6.0 * (1 + rng.normal(0, 0.005)), "eta_r_err": 0.02})
    os_pts = steady_viscosity(rows, "repulsive", "oscillatory")
    assert [p["packings"] for p in os_pts] == [3] * 6 + [2] and os_pts[-1]["not_steady"] == 1
    f = steady_fits(os_pts)
    assert f["power_law"]["slope"] == pytest.approx(0.1, abs=0.01)
    lo, hi = f["power_law"]["slope_ci95"]
    assert lo < 0.1 < hi
    assert f["two_regime"]["preferred"] in ("power_law", "two_regime")
    # the two-regime fit is made on the 20 counted runs (the capped one left out), its slope the law's
    assert (f["two_regime"]["on"], f["two_regime"]["n"]) == ("runs", 20)
    assert f["two_regime"]["estimate"]["slope"] == pytest.approx(0.1, abs=0.01)
    ss = steady_fits(steady_viscosity(rows, "repulsive", "steady"))
    assert abs(ss["power_law"]["slope"]) < 0.01 and ss["two_regime"]["preferred"] == "plateau"
    assert steady_viscosity(rows, "adhesive", "oscillatory") == []
    pts = {("repulsive", "oscillatory"): os_pts, ("repulsive", "steady"): steady_viscosity(rows, "repulsive", "steady")}
    fits = {k: steady_fits(v) for k, v in pts.items()}
    assert figure_steady_viscosity(pts, fits, tmp_path / "f.png", gamma0=2.0).stat().st_size > 10000


def test_quiet_cycle_counts_from_the_last_burst():
    """The time to the quiet state: the last cycle whose 5-cycle mean D_yy is above 1e-2; a run
    that bursts again after a quiet spell counts from its last burst; one that ends active is
    censored (None)."""
    d = np.full(60, 1e-4)
    d[:10] = 0.05           # active for 10 cycles
    d[30:33] = 0.1          # a burst at cycles 31-33
    c = _case("none", 1.1, 1, d, "steady")
    # 5-cycle means stay above 1e-2 through cycle 37 (the burst's 0.3 / 5 = 0.06 until it leaves the window)
    assert quiet_cycle(c) == 37
    assert quiet_cycle(_case("none", 1.1, 1, np.full(30, 1e-4), "steady")) == 0
    assert quiet_cycle(_case("none", 1.5, 1, np.full(30, 0.2), "steady")) is None
    gap = d.copy()
    gap[35:37] = np.nan  # cycles without an activity row: left out, the cycle numbers kept
    c.activity["msd_y"] = _msd(gap)
    assert quiet_cycle(c) == 37


def test_active_stationarity_sees_a_slow_drift_and_a_flat_plateau():
    """The early window of a long active run against its last 50 cycles: a flat plateau gives no
    change, a drift of 0.01 per cycle its slope and the change it accumulates; quiet and short
    runs are left out."""
    from rheodem.analysis.threshold import ActivityRelaxation
    from rheodem.sweep.threshold_study import ThresholdCase, active_stationarity

    def case(name, state, eta):
        rel = ActivityRelaxation(state=state, cycles=eta.size, tau=1.0, tau_err=0.0, tau_censored=False,
                                 f_first=1.0, f_last=1.0, f_last_err=0.0, d_yy=0.1, d_yy_err=0.01,
                                 n_absorbing=math.nan, drift_steady=True)
        return ThresholdCase(case=name, kind="repulsive", sr=0.01, gamma0=1.4, packing="random seed 1", phi=0.4,
                             status="finished", stop_reason="steady", eta_prime=eta, eta_star=eta,
                             contact_share=np.zeros(eta.size), relaxation=rel)

    n = np.arange(1, 121, dtype=float)
    rng = np.random.default_rng(0)
    flat = 5.0 + rng.normal(0, 0.05, n.size)
    drift = 5.0 + 0.01 * n
    rows = active_stationarity([case("flat", "active", flat), case("drift", "active", drift),
                                case("quiet", "quiet", flat), case("short", "active", flat[:40])])
    by = {r["case"]: r for r in rows}
    assert sorted(by) == ["drift", "flat"]
    assert abs(by["flat"]["change"]) < 0.01 and abs(by["flat"]["slope"]) < 1e-3
    assert by["drift"]["slope"] == pytest.approx(0.01, rel=1e-9)
    assert by["drift"]["late"] - by["drift"]["early"] == pytest.approx(0.01 * (95.5 - 16), rel=1e-9)
