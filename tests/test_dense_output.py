"""Dense output (``[output] sample_times = "interpolated"``): steps land on cycle starts only,
the rows between two solves are interpolated, and every row carries the exact integrals of
Sxy cos / sin over the steps of its interval, from which eta' and eta'' per cycle follow."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rheodem import Simulation, open_run
from rheodem.analysis.cycles import CycleViscosity, read_stress_columns
from rheodem.analysis.rheology import OscillatoryShearRheology
from rheodem.analysis.statistics import interval_sums
from rheodem.config import ConfigError, resolve_config
from rheodem.integrators.samples import dense_integrals
from rheodem.protocol.flow import Flow, OSCILLATORY


def _os(sample_times: str = "auto", cycles: float = 2, **out) -> dict:
    return resolve_config({
        "system": {"n_particles": 60, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 5},
        "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "cycles": cycles},
        "contact": {"friction": 0.5}, "repulsion": {"sr": 0.05},
        "integrator": {"type": "overdamped", "scheme": "heun_events"},
        "output": {"checkpoint_interval": 1e9, "stress_samples_per_cycle": 40, "frames_per_cycle": 0,
                   "sample_times": sample_times, **out}})


def test_step_integrals_are_exact_for_a_linear_stress():
    """Sxy_c linear in t between two solves times cos / sin: Gauss-Legendre against the closed
    form; the Stokes part from the flow's rate exactly (its eta' is 1 + 2.5 phi)."""
    w, g0, phi, vol = 0.7, 0.2, 0.4, 3.0
    fp = Flow(OSCILLATORY, g0, w).params()
    ta, tb = 0.3, 1.1
    sa, sb = np.zeros((6, 3, 3)), np.zeros((6, 3, 3))
    sa[1, 0, 1] = sa[1, 1, 0] = 2.0 * vol   # lubrication: 2 at ta, 5 at tb (per volume)
    sb[1, 0, 1] = sb[1, 1, 0] = 5.0 * vol
    acc = np.zeros(12)
    t_lo, t_hi = 0.5, 0.9
    dense_integrals(acc, ta, sa, tb, sb, t_lo, t_hi, fp, vol, phi)

    def closed(f, a, b):  # int (alpha + beta t) trig(w t) dt, by parts
        beta = 3.0 / (tb - ta)
        alpha = 2.0 - beta * ta
        if f == "cos":
            F = lambda t: (alpha + beta * t) * math.sin(w * t) / w + beta * math.cos(w * t) / w ** 2
        else:
            F = lambda t: -(alpha + beta * t) * math.cos(w * t) / w + beta * math.sin(w * t) / w ** 2
        return F(b) - F(a)

    assert acc[1] == pytest.approx(closed("cos", t_lo, t_hi), rel=1e-10)
    assert acc[7] == pytest.approx(closed("sin", t_lo, t_hi), rel=1e-10)
    # Stokes: (1 + 2.5 phi) g0 w cos(w t) cos(w t)
    k = (1 + 2.5 * phi) * g0 * w
    exact = k * (0.5 * (t_hi - t_lo) + (math.sin(2 * w * t_hi) - math.sin(2 * w * t_lo)) / (4 * w))
    assert acc[0] == pytest.approx(exact, rel=1e-9)
    assert np.all(acc[[2, 3, 4, 5, 8, 9, 10, 11]] == 0.0)


def test_interval_sums_split_at_row_times_only():
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    g = np.array([0.0, 1.0, 2.0, 3.0, 4.0])  # row k: the integral over (t[k-1], t[k]]
    assert interval_sums(t, g, np.array([0.0, 1.0, 2.0])) == pytest.approx([3.0, 7.0])
    assert interval_sums(t, g, np.array([0.0, 0.75, 2.0])) is None  # not a row time


def test_interpolated_os_run_matches_exact_sampling_with_fewer_steps(tmp_path):
    """The same run with exact and with interpolated sample times: the same rows (times), eta'
    and eta'' per cycle within the scheme's error, fewer steps; the cycle starts are solves; the
    interpolated rows' strain and rate are the flow's exactly; the Stokes part of eta' is
    1 + 2.5 phi exactly; rheodem analyze, the per-cycle table and the steady monitor agree."""
    ex = Simulation(_os("exact"), tmp_path / "exact", quiet=True)
    ex.run()
    de = Simulation(_os("auto"), tmp_path / "dense", quiet=True)
    de.run()
    assert de.integrator.sample_times == "interpolated" and ex.integrator.sample_times == "exact"
    meta = json.loads((tmp_path / "dense" / "run.json").read_text())
    assert meta["integrator"]["sample_times"] == "interpolated"
    assert de.integrator.work()["steps"] < ex.integrator.work()["steps"]
    s_ex, s_de = open_run(tmp_path / "exact").stress, open_run(tmp_path / "dense").stress
    assert np.allclose(s_de["t"], s_ex["t"], rtol=1e-12, atol=1e-12)
    T = 2 * math.pi
    flag = np.asarray(s_de["interpolated"])
    on_cycle = np.isclose(np.asarray(s_de["t"]) / T, np.round(np.asarray(s_de["t"]) / T), atol=1e-9)
    assert np.all(flag[on_cycle] == 0) and flag.sum() > 0.5 * len(flag)
    ti = np.asarray(s_de["t"])[flag == 1]
    assert np.allclose(np.asarray(s_de["rate"])[flag == 1], 0.1 * np.cos(ti), rtol=0, atol=1e-15)
    assert np.allclose(np.asarray(s_de["strain"])[flag == 1], 0.1 * np.sin(ti), rtol=0, atol=1e-15)
    cv_ex = CycleViscosity(0.1, 1.0).compute(read_stress_columns(tmp_path / "exact" / "stress.csv"))
    cv_de = CycleViscosity(0.1, 1.0).compute(read_stress_columns(tmp_path / "dense" / "stress.csv"))
    assert cv_de.n_cycles == cv_ex.n_cycles == 2
    assert np.allclose(cv_de.eta_prime, cv_ex.eta_prime, rtol=3e-3)
    assert np.allclose(cv_de.eta_double_prime, cv_ex.eta_double_prime, atol=3e-3 * cv_ex.eta_prime.max())
    assert np.allclose(cv_de.eta_prime_contributions["stokes"], 2.0, rtol=1e-9)
    # the integrals, not the trapezoid on the rows: the analysis classes and the monitor agree
    osr = OscillatoryShearRheology(0.1, 1.0).compute(s_de)
    assert np.allclose(osr.eta_prime, cv_de.eta_prime, rtol=1e-12)
    assert np.allclose(de.monitor.eta1, cv_de.eta_prime, rtol=1e-12)
    assert np.allclose(de.monitor.eta2, cv_de.eta_double_prime, rtol=1e-10, atol=1e-14)


def test_row_integrals_match_the_rows_on_a_grid_finer_than_the_steps(tmp_path):
    """On a sample grid much finer than the steps the rows trace the piecewise-linear stress
    the integrals integrate: the trapezoid on the rows equals the sum of the rows' integrals to
    the grid's own error, (omega dt)^2 / 12 = 2e-7 here for the cos weight, plus the kinks at
    the solves between rows (3e-7 measured)."""
    from rheodem.analysis.statistics import cycle_integrals

    sim = Simulation(_os("interpolated", cycles=1, stress_samples_per_cycle=4000), tmp_path / "r", quiet=True)
    sim.run()
    s = read_stress_columns(tmp_path / "r" / "stress.csv",
                            columns=("t", "sxy", "interpolated") + tuple(
                                f"int_cos_sxy_{c}" for c in ("stokes", "lubrication", "contact_normal",
                                                              "contact_tangential", "repulsion", "attraction")))
    t = s["t"]
    assert (s["interpolated"] == 1).sum() > 0.3 * t.size  # steps span samples
    trap = cycle_integrals(t, s["sxy"] * np.cos(t), np.array([0.0, 2 * math.pi]))[0]
    exact = sum(s[k] for k in s if k.startswith("int_cos_")).sum()
    assert trap == pytest.approx(exact, rel=1e-6)


def test_interpolated_needs_heun_events_in_rate_controlled_shear():
    with pytest.raises(ConfigError, match=r"\[output\] sample_times"):
        resolve_config({"system": {"n_particles": 60, "volume_fraction": 0.4},
                        "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0,
                                 "cycles": 1},
                        "integrator": {"type": "overdamped", "scheme": "heun"},
                        "output": {"sample_times": "interpolated"}})
    with pytest.raises(ConfigError, match=r"\[output\] sample_times"):
        resolve_config({"system": {"n_particles": 60, "volume_fraction": 0.4},
                        "flow": {"type": "stress", "shear_stress": 0.05, "strain": 0.05},
                        "output": {"sample_times": "interpolated"}})
    with pytest.raises(ConfigError, match=r"\[output\] sample_times"):
        resolve_config({"system": {"n_particles": 60, "volume_fraction": 0.4},
                        "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0,
                                 "cycles": 1},
                        "output": {"sample_times": "sometimes"}})


def test_a_run_started_with_exact_samples_resumes_with_them(tmp_path, monkeypatch):
    """A run whose stress.csv was started with exact sample times (an earlier version's
    "auto") resumes with exact sample times: the same bytes as an uninterrupted exact run."""
    import rheodem.integrators.overdamped.integrator as integ_mod

    cfg = _os("auto")
    with monkeypatch.context() as m:
        m.setattr(integ_mod, "dense_output_supported", lambda *a: False)
        whole = Simulation(cfg, tmp_path / "whole", quiet=True)
        end = whole.run()
        assert whole.integrator.sample_times == "exact"
        Simulation(cfg, tmp_path / "part", quiet=True).run(stop_at_step=end.step // 2)
    resumed = Simulation(cfg, tmp_path / "part", quiet=True)
    resumed.run(resume=True)
    assert resumed.integrator.sample_times == "exact"
    for name in ("stress.csv", "stress_tensors.csv"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "part" / name).read_bytes(), name
