"""Imposed shear stress, shear reversal and sequences: the stress-controlled solve at fixed
configuration, the dilute limit, rate control against stress control, the analysis of
segmented runs and the configuration rules of the new flows."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from rheodem import Simulation, open_run
from rheodem.config import ConfigError, resolve_config
from rheodem.model.forces.pairs import N_STATS

COMMON = {"contact": {"friction": 0.5}, "output": {"checkpoint_interval": 1e9, "frames_per_unit_strain": 0}}


def _case(flow: dict, n: int = 60, phi: float = 0.40, seed: int = 5, **sections) -> dict:
    raw = {"system": {"n_particles": n, "volume_fraction": phi, "size_ratio": 1.4, "seed": seed}, "flow": flow}
    raw.update({k: dict(v) for k, v in COMMON.items()})
    for k, v in sections.items():
        raw.setdefault(k, {}).update(v)
    return resolve_config(raw)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("flow,key", [
    ({"type": "stress", "shear_stress": 0.1, "shear_rate": 0.01}, "[flow] shear_rate"),
    ({"type": "stress"}, "[flow] shear_stress"),
    ({"type": "sequence", "segments": [{"shear_rate": 0.01, "strain": 1.0}, {"shear_stress": 0.1, "strain": 0.0}]},
     "[flow] segments[1].strain"),
    ({"type": "sequence", "segments": [{"shear_stress": 0.1, "duration": 0}]}, "[flow] segments[0].duration"),
    ({"type": "sequence", "segments": [{"shear_stress": 0.0, "strain": 2.0}]}, "[flow] segments[0].shear_stress"),
    ({"type": "sequence", "segments": [{"shear_rate": 0.01}]}, "[flow] segments[0]"),
    ({"type": "sequence", "segments": [{"shear_rate": 0.01, "shear_stress": 1.0, "strain": 1.0}]},
     "[flow] segments[0]"),
    ({"type": "sequence"}, "[flow] segments"),
    ({"type": "reversal", "shear_rate": 0.01, "strain": 2.0}, "[flow] pre_strain"),
    ({"type": "reversal", "pre_strain": 1.0, "until_steady": True, "max_strain": 20}, "[flow] until_steady"),
    ({"type": "steady", "shear_rate": 0.01, "shear_stress": 1.0}, "[flow] shear_stress"),
])
def test_bad_protocol_input_fails_before_any_work_naming_the_key(tmp_path, flow, key):
    with pytest.raises(ConfigError) as e:
        Simulation({"flow": flow}, tmp_path / "r", quiet=True)
    assert key in str(e.value)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("raw,key", [
    ({"flow": {"type": "stress", "shear_stress": 0.1}, "integrator": {"scheme": "heun"}}, "[integrator] scheme"),
    ({"flow": {"type": "reversal", "pre_strain": 1.0}, "integrator": {"type": "inertial"}}, "[integrator] type"),
    ({"flow": {"type": "stress", "shear_stress": 2.0, "stress_units": "repulsion"}, "repulsion": {"sr": 1.0}},
     "[repulsion] force"),
    ({"flow": {"type": "stress", "shear_stress": 2.0, "stress_units": "critical_load"}},
     "[contact] critical_load"),
])
def test_protocol_integrator_and_unit_rules(raw, key):
    with pytest.raises(ConfigError) as e:
        resolve_config(raw)
    assert key in str(e.value)


def test_stress_units_scale_the_target_like_lfdem():
    """-s 4r of LF_DEM: sigma = 4 F_r / a^2; the segments carry the stress in code units."""
    from rheodem.protocol.schedule import make_schedule
    from rheodem.protocol.flow import Flow

    cfg = resolve_config({"flow": {"type": "stress", "shear_stress": 4.0, "stress_units": "repulsion"},
                          "repulsion": {"force": 0.025}})
    seg = make_schedule(cfg, Flow.from_config(cfg["flow"], cfg)).segments[0]
    assert seg.flow.is_stress and seg.flow.amplitude == pytest.approx(0.1)
    cfg = resolve_config({"flow": {"type": "stress", "shear_stress": 3.0, "stress_units": "critical_load"},
                          "contact": {"critical_load": 0.02}})
    assert make_schedule(cfg, Flow.from_config(cfg["flow"], cfg)).segments[0].flow.amplitude == pytest.approx(0.06)
    assert resolve_config({"flow": {"type": "stress", "shear_stress": 0.1}})["integrator"]["scheme"] == "heun_events"


# ------------------------------------------------------------------ the solve at fixed configuration
def _sheared(tmp_path):
    """A frictional phi = 0.50 suspension after a strain of 0.3: contacts, sticking and sliding."""
    cfg = _case({"type": "steady", "shear_rate": 0.01, "strain": 0.3}, n=80, phi=0.50, seed=2,
                repulsion={"sr": 0.05}, output={"stress_samples_per_unit_strain": 10})
    sim = Simulation(cfg, tmp_path / "ss", quiet=True)
    return sim, sim.run()


def test_stress_controlled_solve_hits_the_target_and_balances_forces(tmp_path):
    """At fixed configuration the solved rate gives Sigma_xy = sigma to round-off; the velocities
    solve the force balance at that rate; a rate-controlled solve at that rate gives sigma."""
    from rheodem.integrators.overdamped.assembly import finish_step, pair_scratch, right_hand_side
    from rheodem.integrators.overdamped.imposed_stress import pair_shear_stress as _shear
    from rheodem.integrators.overdamped.imposed_stress import stress_controlled_solve
    from rheodem.integrators.overdamped.solver import active_pairs, block_preconditioner, pcg, resistance_matvec

    sim, st = _sheared(tmp_path)
    rows = open_run(tmp_path / "ss").stress
    assert rows["n_contacts"][-1] > 5 and rows["n_frictional"][-1] > 0
    s, box = sim.system, sim.system.box
    n, P = st.n, len(st.pair_i)
    vol, phi = box.volume, s.phi
    geo, mode, ft_applied, ft_trial, xi_new, fric_new = pair_scratch(P)
    aux = (np.zeros((6, 3, 3)), np.zeros(N_STATS), np.zeros((P, 3)), np.zeros(P, np.int8), np.zeros((P, 3)))
    U, U0 = np.zeros((n, 6)), np.zeros((n, 6))
    Uh = np.zeros((n, 6))
    Uh[:, 0] = st.position[:, 1] - s.y0
    Uh[:, 5] = -0.5
    b, b0, inv = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6, 6))
    stress, stats, work = np.zeros((6, 3, 3)), np.zeros(N_STATS), np.zeros(12)
    sigma = 3.0 * float(rows["sxy"][-1])  # well away from the state's own stress: a different rate
    delta, dt = box.offset(st.strain), 0.05
    xi, fric = st.xi.copy(), st.frictional.copy()
    rate, _, _ = stress_controlled_solve(st.position, s.radius, s.species, s.coef, s.prm, s.stokes_diag, st.pair_i,
                                         st.pair_j, xi, fric, box.lx, box.ly, box.lz, delta, dt, s.y0, phi, sigma,
                                         geo, mode, ft_applied, ft_trial, xi_new, fric_new, b, b0, inv, U, U0, Uh,
                                         stress, stats, *aux, True, 1e-12, 100000, work)
    assert rate > 0.01 * 1.5
    sxy = _shear(stress) / vol + rate * (1.0 + 2.5 * phi)
    assert sxy == pytest.approx(sigma, rel=1e-10)
    # the combined velocities solve R U = b(rate) (the same contact modes)
    act = active_pairs(geo, st.pair_i, st.pair_j)
    no_status = np.zeros(0, np.int8)
    bb, q = np.zeros((n, 6)), np.zeros((n, 6))
    right_hand_side(st.position, s.radius, st.pair_i, st.pair_j, geo, ft_applied, s.prm, box.ly, rate, s.y0,
                    s.stokes_diag, bb, no_status, False)
    resistance_matvec(U, geo, act, s.stokes_diag, q)
    assert np.linalg.norm(bb - q) / np.linalg.norm(bb) < 1e-9
    # an independent rate-controlled solve at that rate gives the target stress
    Ur = np.zeros((n, 6))
    block_preconditioner(geo, st.pair_i, st.pair_j, s.stokes_diag, inv)
    pcg(Ur, bb, geo, act, s.stokes_diag, inv, 1e-12, 100000)
    sr = np.zeros((6, 3, 3))
    finish_step(Ur, st.position, st.pair_i, st.pair_j, geo, mode, ft_applied, xi, s.prm, box.ly, rate, dt, True,
                sr, np.zeros(N_STATS), np.zeros((P, 3)), np.zeros(P, np.int8), np.zeros((P, 3)))
    assert _shear(sr) / vol + rate * (1.0 + 2.5 * phi) == pytest.approx(sigma, rel=1e-8)
    # and the parts are those of LF_DEM's decomposition: U = U_0 + rate U_h
    assert np.allclose(U, U0 + rate * Uh, rtol=0, atol=1e-14 * np.abs(U).max())


def test_dilute_stress_control_gives_the_einstein_rate_exactly(tmp_path):
    """No interacting pair: Sigma_xy = mu gamma_dot (1 + 2.5 phi), so the rate is
    sigma / (1 + 2.5 phi) exactly, the strain grows linearly, samples fall on strains."""
    cfg = _case({"type": "stress", "shear_stress": 0.03, "until_steady": True, "max_strain": 12.0}, n=6,
                phi=0.002, seed=1, output={"stress_samples_per_unit_strain": 50}, analysis={"window": 5})
    Simulation(cfg, tmp_path / "d", quiet=True).run()
    run = open_run(tmp_path / "d")
    # steady at the first test with an earlier window to compare with: twice the window (5)
    assert run.stop["reason"] == "steady" and run.stop["strain"] == pytest.approx(10.0)
    assert run.stop["drift"]["unit"] == "strain" and run.stop["drift"]["drift"] == pytest.approx(0.0, abs=1e-12)
    s = run.stress
    assert np.all(s["n_pairs"] == 0)
    phi = run.volume_fraction
    expect = 0.03 / (1.0 + 2.5 * phi)
    assert np.allclose(s["rate"], expect, rtol=1e-12)
    assert np.allclose(s["sxy"], 0.03, rtol=1e-12)
    assert np.allclose(s["strain"], expect * s["t"], rtol=1e-10)
    k = np.round(s["strain_total"] / 0.02)
    assert np.array_equal(k, np.arange(len(k))) and np.allclose(s["strain_total"], 0.02 * k, rtol=0, atol=1e-15)
    d = run.analysis().to_dict()
    assert d["flow"] == "stress" and d["eta_r"] == pytest.approx(1.0 + 2.5 * phi, rel=1e-10)
    assert d["rate"] == pytest.approx(expect, rel=1e-10)


def test_stress_run_at_the_measured_stress_gives_the_rate_runs_viscosity(tmp_path):
    """A rate-controlled run measures eta_r and Sigma_xy; a stress-controlled run at that stress
    (fresh packing, same seed) gives the same eta_r within the combined block errors."""
    # repulsion (a force scale: the viscosity depends on the rate) at phi = 0.35, N = 60
    rate_cfg = _case({"type": "steady", "shear_rate": 0.01, "strain": 6.0}, phi=0.35,
                     repulsion={"force": 0.001}, output={"stress_samples_per_unit_strain": 20})
    Simulation(rate_cfg, tmp_path / "rate", quiet=True).run()
    a = open_run(tmp_path / "rate").analysis(discard_strain=1.0).to_dict()
    sigma = a["eta_r"] * 0.01
    stress_cfg = _case({"type": "stress", "shear_stress": sigma, "strain": 6.0}, phi=0.35,
                       repulsion={"force": 0.001}, output={"stress_samples_per_unit_strain": 20})
    Simulation(stress_cfg, tmp_path / "stress", quiet=True).run()
    b = open_run(tmp_path / "stress").analysis(discard_strain=1.0).to_dict()
    err = math.hypot(a["eta_r_err"], b["eta_r_err"])
    assert 0 < err < 0.15 * a["eta_r"]
    assert abs(a["eta_r"] - b["eta_r"]) < 3.0 * err
    assert abs(b["rate"] - 0.01) < 3.0 * b["rate_err"] + 3.0 * 0.01 * err / a["eta_r"]
    st = open_run(tmp_path / "stress").stress
    assert np.allclose(st["sxy"], sigma, rtol=1e-9)
    # every sample strain is visited (the rate falls and rises along the run: a step whose solved
    # rate comes out below its guess must still land on the sample strain, not creep up on it)
    k = np.round(st["strain_total"] * 20.0)
    assert np.array_equal(k, np.arange(len(k))) and np.allclose(st["strain_total"], k / 20.0, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------- segmented analysis
def test_reversal_and_sequence_analysis(tmp_path):
    """A rate reversal: eta_r drops at the reversal and recovers; `rheodem analyze` gives
    each segment's statistics and the transient; a sequence with creep and recovery."""
    cfg = _case({"type": "reversal", "shear_rate": 0.01, "pre_strain": 2.0, "strain": 2.0}, phi=0.45,
                output={"stress_samples_per_unit_strain": 50})
    Simulation(cfg, tmp_path / "rev", quiet=True).run()
    run = open_run(tmp_path / "rev")
    seg = run.stress["segment"]
    assert set(np.unique(seg)) == {0.0, 1.0}
    i = int(np.argmax(seg == 1))
    assert run.stress["t"][i] == run.stress["t"][i - 1] and run.stress["rate"][i] == -run.stress["rate"][i - 1]
    d = run.analysis().to_dict()
    assert d["flow"] == "reversal" and len(d["segments"]) == 2
    s0, s1 = d["segments"]
    assert s0["mean_rate"] == pytest.approx(0.01) and s1["mean_rate"] == pytest.approx(-0.01)
    rev = d["reversal"]
    assert rev["eta_min"] < rev["eta_before"] and rev["eta_min"] < rev["eta_after"]
    assert 0.0 <= rev["strain_min"] < 1.0
    out = subprocess.run([sys.executable, "-m", "rheodem.cli", "analyze", str(tmp_path / "rev")],
                         capture_output=True, text=True, check=True).stdout
    assert "reversal:" in out and "forward" in out and "reversed" in out
    info = subprocess.run([sys.executable, "-m", "rheodem.cli", "info", str(tmp_path / "rev")],
                          capture_output=True, text=True, check=True).stdout
    assert "reversal" in info and "segment 2 of 2" in info

    seq = _case({"type": "sequence", "segments": [
        {"shear_rate": 0.01, "strain": 0.5, "label": "pre-shear"},
        {"shear_stress": 0.08, "duration": 40.0, "samples": 20, "label": "creep"},
        {"shear_stress": 0.0, "duration": 20.0, "samples": 10, "label": "recovery"}]}, phi=0.40,
        output={"stress_samples_per_unit_strain": 40})
    Simulation(seq, tmp_path / "seq", quiet=True).run()
    sq = open_run(tmp_path / "seq")
    d = sq.analysis().to_dict()
    creep, rec = d["segments"][1], d["segments"][2]
    assert creep["control"] == "stress" and creep["n_samples"] == 21 and rec["n_samples"] == 11
    assert creep["t1"] - creep["t0"] == pytest.approx(40.0) and creep["mean_rate"] > 0
    rows = sq.stress
    sel = rows["segment"] == 1
    assert np.allclose(rows["sxy"][sel], 0.08, rtol=1e-9)
    assert np.allclose(rows["sxy"][rows["segment"] == 2], 0.0, atol=1e-12)
    # recovery: without stress the strain barely moves compared with the creep
    assert abs(rec["strain1"] - rec["strain0"]) < 0.2 * abs(creep["strain1"] - creep["strain0"])


def test_flow_curve_figure_draws_stress_and_rate_cases(tmp_path):
    from rheodem.figures.sweep import figure_flow_curve
    from rheodem.sweep.series import flow_curve_series

    rows = [{"case": "a", "sweep": "s", "status": "finished", "flow": "stress", "shear_stress": 0.1, "rate": 0.01,
             "rate_err": 0.001, "eta_r": 10.0, "eta_r_err": 0.5, "flow.shear_stress": 0.1},
            {"case": "b", "sweep": "s", "status": "finished", "flow": "stress", "shear_stress": 0.4, "rate": 0.02,
             "rate_err": 0.001, "eta_r": 20.0, "eta_r_err": 0.5, "flow.shear_stress": 0.4},
            {"case": "c", "sweep": "r", "status": "finished", "flow": "steady", "reference_rate": 0.015,
             "eta_r": 15.0, "eta_r_err": 0.4, "flow.shear_rate": 0.015},
            {"case": "d", "sweep": "r", "status": "finished", "flow": "oscillatory", "eta_star": 3.0}]
    series = flow_curve_series(rows)
    assert len(series) == 1
    pts = series[0][1]
    assert [p.control for p in pts] == ["stress", "rate", "stress"]
    assert pts[1].stress == pytest.approx(0.225) and pts[1].rate == 0.015
    out = figure_flow_curve(rows, tmp_path / "fc.png")
    assert out.stat().st_size > 5000


def test_old_checkpoint_state_without_segment_fields_loads():
    from rheodem.model.state import State

    arrays = {"step": np.asarray(3), "time": np.asarray(0.5), "position": np.zeros((2, 3)),
              "velocity": np.zeros((2, 3)), "omega": np.zeros((2, 3)), "unwrapped": np.zeros((2, 3)),
              "pair_i": np.zeros(0, np.int32), "pair_j": np.zeros(0, np.int32), "xi": np.zeros((0, 3)),
              "frictional": np.zeros(0, np.int8), "nonaffine": np.zeros((2, 3)), "max_nonaffine": np.asarray(0.0),
              "strain_travel": np.asarray(0.0), "strain_total": np.asarray(0.1), "rebuilds": np.asarray(1)}
    st = State.from_arrays(arrays)
    assert st.segment == 0 and st.segment_clock0 == 0.0 and st.step == 3
    assert json.dumps({k: v.tolist() for k, v in st.to_arrays().items()})
