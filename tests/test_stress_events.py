"""Imposed shear stress with ``scheme = "heun_events"``: the two-solve decomposition at both
stages (Sigma_xy on target at every sample), the strain clock and the segments of a stress
sequence, agreement with Euler, restart, convergence with the error tolerance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rheodem import Simulation, open_run
from rheodem.config import resolve_config


def _cfg(flow: dict, n: int = 40, phi: float = 0.40, seed: int = 5, scheme: str = "heun_events", **sections) -> dict:
    raw = {"system": {"n_particles": n, "volume_fraction": phi, "size_ratio": 1.4, "seed": seed}, "flow": flow,
           "contact": {"friction": 0.5}, "repulsion": {"force": 0.001}, "integrator": {"scheme": scheme},
           "output": {"checkpoint_interval": 1e9, "frames_per_unit_strain": 0, "stress_samples_per_unit_strain": 20}}
    for k, v in sections.items():
        raw.setdefault(k, {}).update(v)
    return resolve_config(raw)


def test_auto_picks_heun_events_for_imposed_stress():
    for flow in ({"type": "stress", "shear_stress": 0.1},
                 {"type": "reversal", "shear_stress": 0.1, "pre_strain": 1.0},
                 {"type": "sequence", "segments": [{"shear_rate": 0.01, "strain": 1.0},
                                                   {"shear_stress": 0.1, "strain": 1.0}]}):
        assert resolve_config({"flow": flow})["integrator"]["scheme"] == "heun_events"
    assert resolve_config({"flow": {"type": "reversal", "shear_rate": 0.01, "pre_strain": 1.0}}
                          )["integrator"]["scheme"] == "euler"


def test_stress_on_target_at_every_sample_and_samples_on_their_strains(tmp_path):
    """Sigma_xy of every sample is the target to round-off (the decomposition is exact for the
    velocities it returns, whatever the CG tolerance); the strain clock lands every sample."""
    sigma = 0.05
    Simulation(_cfg({"type": "stress", "shear_stress": sigma, "strain": 0.5}), tmp_path / "r", quiet=True).run()
    s = open_run(tmp_path / "r").stress
    assert np.allclose(s["sxy"], sigma, rtol=1e-10)
    k = np.round(s["strain_total"] * 20.0)
    assert np.array_equal(k, np.arange(len(k))) and np.allclose(s["strain_total"], k / 20.0, rtol=0, atol=1e-12)
    assert np.all(s["rate"] > 0) and np.all(np.diff(s["t"]) > 0)
    meta = json.loads((tmp_path / "r" / "run.json").read_text())["integrator"]
    assert meta["scheme"] == "heun_events" and meta["landing_steps"] == len(k) - 1
    assert meta["max_landing_step_mismatch"] < 0.1


def test_rate_and_viscosity_agree_with_euler_at_tight_settings(tmp_path):
    """Over a short strain (before the trajectories part), the rate of every sample agrees with
    Euler at small steps: both integrate the same stress-controlled dynamics."""
    flow = {"type": "stress", "shear_stress": 0.05, "strain": 0.3}
    Simulation(_cfg(flow, integrator={"error_tolerance": 1e-5, "cg_tolerance": 1e-8}), tmp_path / "h",
               quiet=True).run()
    Simulation(_cfg(flow, scheme="euler", integrator={"max_displacement": 2e-4, "cg_tolerance": 1e-8}),
               tmp_path / "e", quiet=True).run()
    h, e = open_run(tmp_path / "h").stress, open_run(tmp_path / "e").stress
    assert np.array_equal(np.round(h["strain_total"] * 20), np.round(e["strain_total"] * 20))
    assert np.allclose(h["rate"], e["rate"], rtol=1e-2)  # (Euler: first order, 2e-4 a per step)
    eta_h, eta_e = 0.05 / h["rate"].mean(), 0.05 / e["rate"].mean()
    assert eta_h == pytest.approx(eta_e, rel=3e-3)
    assert h["t"][-1] == pytest.approx(e["t"][-1], rel=3e-3)  # the time to reach the strain


def test_restart_equals_uninterrupted(tmp_path):
    cfg = _cfg({"type": "stress", "shear_stress": 0.05, "strain": 0.3})
    a = Simulation(cfg, tmp_path / "a", quiet=True).run()
    part = Simulation(cfg, tmp_path / "b", quiet=True)
    part.run(stop_at_step=41)
    assert json.loads((tmp_path / "b" / "run.json").read_text())["status"] == "stopped"
    b = Simulation(cfg, tmp_path / "b", quiet=True).run(resume=True)
    assert np.array_equal(a.position, b.position) and a.strain == b.strain and a.rate == b.rate
    assert (tmp_path / "a" / "stress.csv").read_text() == (tmp_path / "b" / "stress.csv").read_text()


def test_stress_sequence_lands_its_samples(tmp_path):
    """A rate segment, a strain-limited stress segment and a duration-limited (creep) one, then
    the stress reversed: each segment's samples on its own clock, two rows at each boundary,
    the stress on target in the stress segments."""
    segs = [{"shear_rate": 0.01, "strain": 0.1, "samples": 4}, {"shear_stress": 0.05, "strain": 0.15, "samples": 5},
            {"shear_stress": 0.02, "duration": 5.0, "samples": 4}, {"shear_stress": -0.05, "strain": 0.1, "samples": 2}]
    Simulation(_cfg({"type": "sequence", "segments": segs}), tmp_path / "q", quiet=True).run()
    s = open_run(tmp_path / "q").stress
    seg = s["segment"].astype(int)
    assert [int(np.sum(seg == k)) for k in range(4)] == [5, 6, 5, 3]
    r0, r1, r2, r3 = ({c: s[c][seg == k] for c in ("t", "strain", "strain_total", "rate", "sxy")} for k in range(4))
    assert np.allclose(r0["t"], np.linspace(0.0, 10.0, 5), rtol=0, atol=1e-9) and np.allclose(r0["rate"], 0.01)
    assert np.allclose(r1["strain_total"] - r1["strain_total"][0], np.linspace(0, 0.15, 6), rtol=0, atol=1e-12)
    assert np.allclose(r1["sxy"], 0.05, rtol=1e-10)
    assert np.allclose(r2["t"] - r2["t"][0], np.linspace(0, 5.0, 5), rtol=0, atol=1e-9)
    assert np.allclose(r2["sxy"], 0.02, rtol=1e-10) and np.all(r2["rate"] > 0)
    assert np.allclose(r3["strain_total"] - r3["strain_total"][0], [0.0, 0.05, 0.1], rtol=0, atol=1e-12)
    assert np.allclose(r3["sxy"], -0.05, rtol=1e-10) and np.all(r3["rate"] < 0)
    assert r3["strain"][-1] == pytest.approx(r3["strain"][0] - 0.1, abs=1e-12)
    for a, b in ((r0, r1), (r1, r2), (r2, r3)):  # boundaries: the same time, strain and state
        assert a["t"][-1] == b["t"][0] and a["strain"][-1] == b["strain"][0]


def test_converges_with_the_error_tolerance(tmp_path):
    """The time to reach a strain and the rates at the sample strains approach the tightest
    tolerance's as the error tolerance falls (tolerances small enough to set the steps: above
    ~1e-4 the strain step bound does here; the crossing correction of the strain matters: without
    it the time to the strain erred by 2e-3 at every tolerance)."""
    flow = {"type": "stress", "shear_stress": 0.05, "strain": 0.1}
    out = {}
    for tol in (2e-5, 1.25e-6, 1e-7):
        Simulation(_cfg(flow, n=30, integrator={"error_tolerance": tol, "cg_tolerance": 1e-10}),
                   tmp_path / f"{tol:g}", quiet=True).run()
        out[tol] = open_run(tmp_path / f"{tol:g}").stress
    ref = out[1e-7]
    err = {tol: np.abs(out[tol]["rate"] / ref["rate"] - 1).max() + abs(out[tol]["t"][-1] / ref["t"][-1] - 1)
           for tol in (2e-5, 1.25e-6)}
    assert err[1.25e-6] < 0.2 * err[2e-5]
    assert err[2e-5] < 3e-4 and err[1.25e-6] < 2e-5
