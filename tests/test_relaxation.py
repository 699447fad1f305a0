"""The relaxation-law analysis and the slow-drift test, against series with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rheodem.analysis.drift import slow_drift
from rheodem.analysis.relaxation import RelaxationLaw, case_relaxation, master_curve
from rheodem.analysis.transient import TransientCollapse, relaxation


def test_half_relaxation_of_an_exponential():
    tau = 7.3
    n = np.arange(1, 200)
    eta = 2.0 + 4.0 * np.exp(-(n - 1) / tau)
    r = case_relaxation(eta, 2.0, absorbing_cycle=None)
    assert r.n_half == pytest.approx(1 + tau * math.log(2), rel=1e-12)  # log-linear is exact here
    assert not r.censored and r.excess_first == pytest.approx(4.0)
    assert math.isnan(r.n_absorbing) and r.n_absorbing_bound == n.size


def test_censored_and_absorbing():
    eta = 2.0 + 4.0 * np.exp(-np.arange(30) / 100.0)
    r = case_relaxation(eta, 2.0)
    assert r.censored and math.isnan(r.n_half) and r.n_half_bound == 30 and r.remaining > 0.5
    r = case_relaxation([6.0, 4.0, 2.5, 2.0], 2.0, absorbing_cycle=4)
    assert r.n_absorbing == 4 and r.n_half == pytest.approx(2.0)
    with pytest.raises(ValueError, match="not above the limit"):
        case_relaxation([2.0, 2.0], 2.0)
    x, f = master_curve([6.0, 4.0, 2.5], 2.0, 2.0)
    assert x.tolist() == [0.5, 1.0, 1.5] and f.tolist() == [1.0, 0.5, 0.125]


def test_law_recovers_exponents_and_the_packing_scatter_sets_the_error():
    rng = np.random.default_rng(3)
    sr, g0, pk, tau = [], [], [], []
    for s in (1e-4, 1e-3, 1e-2):
        for g in (0.05, 0.1, 0.2):
            for p in range(4):
                sr.append(s)
                g0.append(g)
                pk.append(p)
                tau.append(3e4 * s**0.9 * g**-1.2 * 10 ** rng.normal(0, 0.05))
    law = RelaxationLaw(n_bootstrap=400, seed=1).compute(tau, sr, g0, pk)
    assert law.a == pytest.approx(0.9, abs=0.05) and law.b == pytest.approx(-1.2, abs=0.08)
    assert law.a_ci[0] < law.a < law.a_ci[1] and law.b_ci[0] < law.b < law.b_ci[1]
    assert law.a_ci[0] - 0.02 < 0.9 < law.a_ci[1] + 0.02 and law.b_ci[0] - 0.03 < -1.2 < law.b_ci[1] + 0.03
    assert law.scatter == pytest.approx(0.05, rel=0.4)
    assert law.predict(1e-3, 0.1) == pytest.approx(3e4 * 1e-3**0.9 * 0.1**-1.2, rel=0.2)
    # a censored point is left out of the fit and said so
    cen = np.zeros(len(tau), bool)
    cen[:4] = True
    law2 = RelaxationLaw(n_bootstrap=0).compute(tau, sr, g0, pk, cen)
    assert law2.n_used == len(tau) - 4
    p = [q for q in law2.points if q["sr"] == 1e-4 and q["gamma0"] == 0.05][0]
    assert p["uncensored"] == 0 and p["runs"] == 4
    with pytest.raises(ValueError, match="at least 4"):
        RelaxationLaw().compute(tau[:3], sr[:3], g0[:3], pk[:3])


def test_slow_drift_sees_what_the_window_cannot():
    """A drift of 1e-3 per cycle under noise 0.01: invisible over a 10-cycle window (slope error
    ~1e-3), obvious between the last window and the one at n/2 (100 cycles apart)."""
    from rheodem.analysis.statistics import plateau

    rng = np.random.default_rng(0)
    n = np.arange(1, 201, dtype=float)
    y = 3.0 - 1e-3 * n + rng.normal(0, 0.01, n.size)
    assert plateau(y, x=n, window=10).steady
    d = slow_drift(y, n, 10, floor=2.0)
    assert not d.steady and d.drift == pytest.approx(-1e-3, rel=0.2)
    assert d.last_window == (191.0, 200.0) and d.half_window == (91.0, 100.0)
    # stationary: steady, and the bound on a relaxation to the floor is (mean - floor) / bound
    y = 3.0 + rng.normal(0, 0.01, n.size)
    d = slow_drift(y, n, 10, floor=2.0)
    assert d.steady and abs(d.drift) <= d.drift_bound
    assert d.tau_lower_bound == pytest.approx((d.last_mean - 2.0) / d.drift_bound)
    assert d.tau_lower_bound > 100
    # shorter than two windows: no verdict
    d = slow_drift(y[:15], n[:15], 10, floor=2.0)
    assert not d.steady and math.isnan(d.drift)
    assert d.as_dict()["drift"] is None and d.as_dict()["half_window"] == [None, None]


def test_relaxation_and_collapse_with_the_exact_limit():
    n = np.arange(1, 6000)
    srs = np.array([1e-4, 1e-3, 1e-2])
    series = [2.0 + 4.0 * np.exp(-n / (3e5 * s)) for s in srs]  # tau = 30, 300, 3000 cycles
    r = relaxation(series[1], eta_inf=2.0)
    assert r.eta_inf == 2.0 and r.eta_inf_source == "exact"
    with pytest.raises(ValueError, match="finite"):
        relaxation(series[1], eta_inf=math.inf)
    c = TransientCollapse(fit_beta=False, eta_inf=2.0, n_bootstrap=0).compute(series, srs)
    assert c.alpha == pytest.approx(-1.0, abs=0.05) and c.collapsed


def _law_tables(tmp_path=None):
    """A synthetic law sweep: eta'(n) = 2 + 4 exp(-n / tau), tau = 3000 Sr^0.9 gamma0^-1 (x packing
    noise), absorbing (eta' = 2 exactly) once the excess is below 1e-9, else capped at 2000 cycles."""
    from rheodem.sweep.collect import CYCLE_ACTIVITY_COLUMNS, CycleTable

    rng = np.random.default_rng(2)
    cols: dict[str, list] = {k: [] for k in ("case", "kind", "flow", "strain_amplitude", "sr_repl", "system.seed", "n",
                                             "eta_prime", "eta_star", *CYCLE_ACTIVITY_COLUMNS)}
    rows = []
    k = 0
    for s in (1e-3, 3e-3, 1e-2):
        for g in (0.1, 0.2):
            for seed in (1, 2, 3):
                tau = 3000 * s**0.9 * g**-1.0 * 10 ** rng.normal(0, 0.03)
                n = np.arange(1, 2001)
                e = 4.0 * np.exp(-n / tau)
                stop = np.nonzero(e < 1e-9)[0]
                last = int(stop[0]) + 1 if stop.size else 2000
                eta = 2.0 + np.where(n >= last, 0.0, e)[:last] if stop.size else 2.0 + e
                name = f"c{k}"
                k += 1
                for m, v in zip(n[:last], eta[:last]):
                    for key, val in (("case", name), ("kind", "repulsive"), ("flow", "oscillatory"),
                                     ("strain_amplitude", g), ("sr_repl", s), ("system.seed", seed), ("n", m),
                                     ("eta_prime", v), ("eta_star", v)):
                        cols[key].append(val)
                    for c in CYCLE_ACTIVITY_COLUMNS:
                        cols[c].append(float(v > 2.0) if c in ("active_fraction", "interacting_fraction") else 0.0)
                rows.append({"case": name, "status": "finished", "flow": "oscillatory", "volume_fraction": 0.4,
                             "stop_reason": "absorbing" if stop.size else "end"})
    arrays = {key: np.array(v, dtype=object if key in ("case", "kind", "flow") else float) for key, v in cols.items()}
    arrays["n"] = arrays["n"].astype(np.int64)
    return rows, CycleTable(arrays)


def test_law_from_sweep_tables_and_its_figures(tmp_path):
    from rheodem.figures.relaxation import figure_relaxation_law, figure_viscosity_law
    from rheodem.sweep.relaxation_study import fit_laws, relaxation_cases, viscosity_at_n

    rows, cycles = _law_tables()
    cases = relaxation_cases(rows, cycles)
    assert len(cases) == 18 and {c.packing for c in cases} == {"seed 1", "seed 2", "seed 3"}
    laws = fit_laws(cases, n_bootstrap=200)
    d = laws["n_half"]
    assert d["a"] == pytest.approx(0.9, abs=0.05) and d["b"] == pytest.approx(-1.0, abs=0.08)
    assert d["strain_exponent_b_plus_1"] == pytest.approx(d["b"] + 1) and d["censored"] == 0
    # the absorbing runs enter later n with their exact limit, capped ones end at the cap
    v = viscosity_at_n(cases, (10, 3000))
    fast = [r for r in v if r["sr"] == 1e-3 and r["gamma0"] == 0.2 and r["n"] == 3000][0]
    assert fast["packings"] == 3 and fast["eta_star"] == pytest.approx(2.0, abs=1e-12)
    slow = [r for r in v if r["sr"] == 1e-2 and r["gamma0"] == 0.1 and r["n"] == 3000][0]
    assert slow["packings"] == 0 and slow["of"] == 3
    assert figure_relaxation_law(rows, tmp_path / "a.png", cycles, n_bootstrap=50).stat().st_size > 10_000
    assert figure_viscosity_law(rows, tmp_path / "b.png", cycles).stat().st_size > 10_000
