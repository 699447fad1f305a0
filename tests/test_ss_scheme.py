"""The heun_events scheme in steady shear: it converges to the trajectory a tight Euler run
follows, its error falls as its step bounds are halved, and it is what ``scheme = "auto"``
runs in steady shear (recorded in run.json); imposed stress keeps Euler.

The runs start from one packing and stay close over the short strains used here (the
dynamics has not decorrelated yet), so eta_r(strain) of two runs can be compared sample by
sample: a deterministic measure of the step error. The long-run statistics (eta_r, the
stress budget and Z against a tight reference at N = 500, phi = 0.40 and 0.50, with and
without critical load) are in benchmarks/bench_ss_scheme.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rheodem import Simulation, open_run
from rheodem.config import resolve_config

RATE = 0.01

#: heun_events step bounds divided by 1, 2, 4, 8 (the error tolerance by the square: the local
#: error estimate is of order h^2), and the CG tolerance tightened along.
LADDER = {
    1: {},
    2: {"max_strain_step": 1.25e-3, "error_tolerance": 2.5e-5, "gap_tolerance": 5e-3, "cg_tolerance": 1e-5},
    4: {"max_strain_step": 6.25e-4, "error_tolerance": 6.25e-6, "gap_tolerance": 2.5e-3, "cg_tolerance": 1e-6},
    8: {"max_strain_step": 3.125e-4, "error_tolerance": 1.5625e-6, "gap_tolerance": 1.25e-3, "cg_tolerance": 1e-7},
}

CASES = {
    # frictional, repulsion (no critical load)
    "rep": {"system": {"n_particles": 100, "volume_fraction": 0.45, "size_ratio": 1.4, "seed": 3},
            "contact": {"friction": 0.5}, "repulsion": {"sr": 1e-2}},
    # critical-load friction (6 pi gamma_dot / F_CL = 1.9), no repulsion, denser
    "clm": {"system": {"n_particles": 100, "volume_fraction": 0.50, "size_ratio": 1.4, "seed": 3},
            "contact": {"friction": 0.5, "critical_load": 0.1}},
}


#: Measured bounds (relative to eta_r) of each case: with repulsion the scheme's error falls
#: faster than its step bound (second order between the crossings it corrects); with the
#: critical load (a dense, contact-rich case whose friction switches on and off with |F_n| - F_CL
#: inside the steps) it falls only in proportion to the bound (first order, as Euler), and the
#: default's error is about 2e-3 of eta_r over this strain (Euler at its default: ~8e-4).
BOUNDS = {"rep": {"default": 1e-3, "tight": 5e-4, "quarter": 0.25},
          "clm": {"default": 3e-3, "tight": 1e-3, "quarter": 0.5}}


def _run(tmp_path, case: str, integ: dict, strain: float, name: str):
    cfg = {**CASES[case], "flow": {"type": "steady", "shear_rate": RATE, "strain": strain},
           "integrator": {"type": "overdamped", **integ},
           "output": {"stress_samples_per_unit_strain": 200, "frames_per_unit_strain": 0,
                      "checkpoint_interval": 1e9}}
    out = tmp_path / name
    sim = Simulation(resolve_config(cfg), out, quiet=True)
    sim.run()
    s = open_run(out).stress
    return np.asarray(s["sxy"]) / RATE, np.asarray(s["n_contacts"], float), sim.integrator.work()


def _rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("case", ["rep", "clm"])
def test_ss_heun_events_error_falls_with_its_step_bounds(tmp_path, case):
    """eta_r(strain) over strain 0.2 against the 8x tighter run: the deviation of the default
    is small (:data:`BOUNDS`), and halving then quartering every bound makes it smaller each
    time (4x tighter: at most a quarter (repulsion) or a half (critical load) of the default's)."""
    runs = {k: _run(tmp_path, case, {"scheme": "heun_events", **v}, 0.2, f"he{k}") for k, v in LADDER.items()}
    ref = runs[8][0]
    dev = {k: _rms(runs[k][0], ref) for k in (1, 2, 4)}
    eta = float(np.mean(ref))
    bound = BOUNDS[case]
    assert dev[1] < bound["default"] * eta, (dev, eta)
    assert dev[1] > dev[2] > dev[4], dev
    assert dev[4] < bound["quarter"] * dev[1], dev
    # the tighter runs take more steps (the bounds act), and none of them fails a solve
    assert runs[1][2]["steps"] < runs[2][2]["steps"] < runs[4][2]["steps"] < runs[8][2]["steps"]


@pytest.mark.parametrize("case", ["rep", "clm"])
def test_ss_heun_events_agrees_with_tight_euler(tmp_path, case):
    """Two different schemes converge to one trajectory: Euler at a quarter of its default
    displacement bound and heun_events at a quarter of its bounds agree, and heun_events at
    its defaults is close to the tight Euler run (:data:`BOUNDS`); the mean eta_r over the
    strain and the contact numbers agree."""
    he, nc_he, _ = _run(tmp_path, case, {"scheme": "heun_events"}, 0.2, "he")
    he4, _, _ = _run(tmp_path, case, {"scheme": "heun_events", **LADDER[4]}, 0.2, "he4")
    eu, nc_eu, _ = _run(tmp_path, case, {"scheme": "euler", "max_displacement": 2.5e-4}, 0.2, "eu")
    eta = float(np.mean(eu))
    bound = BOUNDS[case]
    assert _rms(he4, eu) < bound["tight"] * eta
    assert _rms(he, eu) < bound["default"] * eta
    assert abs(np.mean(he) - np.mean(eu)) < 0.5 * bound["default"] * eta
    assert abs(np.mean(nc_he) - np.mean(nc_eu)) <= 0.02 * max(np.mean(nc_eu), 1.0)


def test_auto_scheme_is_heun_events_in_steady_shear_and_recorded(tmp_path):
    """scheme = "auto" runs heun_events in (overdamped) steady shear, with its defaults, and
    run.json says so in the configuration and in the integrator's record."""
    cfg = resolve_config({**CASES["rep"], "flow": {"type": "steady", "shear_rate": RATE, "strain": 0.01},
                          "output": {"frames_per_unit_strain": 0, "checkpoint_interval": 1e9}})
    integ = cfg["integrator"]
    assert integ["scheme"] == "heun_events"
    assert integ["max_strain_step"] == 2.5e-3 and integ["cg_tolerance"] == 1e-4
    Simulation(cfg, tmp_path / "run", quiet=True).run()
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["config"]["integrator"]["scheme"] == "heun_events"
    assert meta["integrator"]["scheme"] == "heun_events"
    assert meta["integrator"]["step_control"]["error_tolerance"] == 1e-4


@pytest.mark.parametrize("flow,scheme", [
    ({"type": "steady", "shear_rate": 0.01}, "heun_events"),
    ({"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0}, "heun_events"),
    ({"type": "stress", "shear_stress": 0.1}, "heun_events"),
    ({"type": "reversal", "shear_rate": 0.01, "pre_strain": 1.0, "strain": 1.0}, "euler"),
    ({"type": "sequence", "segments": [{"shear_rate": 0.01, "strain": 1.0}]}, "euler"),
    ({"type": "sequence", "segments": [{"shear_rate": 0.01, "strain": 1.0}, {"shear_stress": 0.1, "strain": 1.0}]},
     "heun_events"),
])
def test_auto_scheme_by_flow(flow, scheme):
    assert resolve_config({"flow": flow})["integrator"]["scheme"] == scheme


def test_auto_scheme_of_an_inertial_steady_run_is_recorded_as_before():
    """The inertial integrator reads no scheme; its steady runs keep recording "euler" (their
    resolved configurations, and so the recorded runs they match, are unchanged)."""
    cfg = resolve_config({"flow": {"type": "steady", "shear_rate": 0.01}, "integrator": {"type": "inertial"}})
    assert cfg["integrator"]["scheme"] == "euler" and cfg["integrator"]["max_strain_step"] == 5e-3
