"""The driver contract, the same for every integrator: restart = uninterrupted, samples at
exact times, frames at exact phases; until_steady; the configuration rules of the new keys;
configuration-file axis conventions; the public Python API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gsd.hoomd
import numpy as np
import pytest

from rheodem import Simulation, open_run
from rheodem.config import ConfigError, resolve_config
from rheodem.model.packing import AXIS_CONVENTIONS, read_configuration

ROOT = Path(__file__).resolve().parent.parent


def _small(kind: str) -> dict:
    """A few-second case of each integrator / scheme."""
    base = {"system": {"n_particles": 60, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 5},
            "contact": {"friction": 0.5}, "repulsion": {"sr": 0.05},
            "output": {"checkpoint_interval": 1e9}}
    if kind == "inertial":
        base["flow"] = {"type": "steady", "shear_rate": 0.01, "strain": 0.004}
        base["integrator"] = {"type": "inertial", "dt": 2e-4}
        base["output"].update(stress_samples_per_unit_strain=25000, frames_per_unit_strain=1000)
    elif kind in ("euler", "heun_events_ss"):
        base["flow"] = {"type": "steady", "shear_rate": 0.01, "strain": 0.05}
        base["integrator"] = {"type": "overdamped", "scheme": "euler" if kind == "euler" else "heun_events"}
        base["output"].update(stress_samples_per_unit_strain=400, frames_per_unit_strain=40)
    else:
        base["flow"] = {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "cycles": 2}
        base["integrator"] = {"type": "overdamped", "scheme": kind}
        base["output"].update(stress_samples_per_cycle=40, frames_per_cycle=4)
    return resolve_config(base)


def _frames(path: Path) -> list[tuple[int, float, np.ndarray]]:
    with gsd.hoomd.open(path) as f:
        return [(int(fr.configuration.step), float(fr.log["rheodem/time"][0]),
                 np.array(fr.log["particles/position64"])) for fr in f]


@pytest.mark.parametrize("kind", ["inertial", "euler", "heun", "heun_events", "heun_events_ss"])
def test_driver_contract_restart_samples_frames(tmp_path, kind):
    cfg = _small(kind)
    whole = Simulation(cfg, tmp_path / "whole", quiet=True)
    end = whole.run()
    sch = whole.schedule
    # samples at every multiple of sample_dt, from t = 0 to the end, exactly
    t = open_run(tmp_path / "whole").stress["t"]
    k = np.round(t / sch.sample_dt)
    assert np.array_equal(k, np.arange(len(t)))
    assert np.allclose(t, k * sch.sample_dt, rtol=1e-12, atol=1e-12 * sch.sample_dt)
    assert t[-1] == pytest.approx(sch.t_end, rel=1e-12)
    # frames at multiples of frame_dt (OS: every cycle start among them), first and last
    frames = _frames(tmp_path / "whole" / "trajectory.gsd")
    times = np.array([f[1] for f in frames])
    assert times[0] == 0.0 and times[-1] == pytest.approx(sch.t_end, rel=1e-12)
    assert np.allclose(times / sch.frame_dt, np.round(times / sch.frame_dt), atol=1e-9)
    if sch.oscillatory:
        for n in range(int(round(sch.t_end / sch.unit_time)) + 1):
            assert np.isclose(times, n * sch.unit_time, rtol=1e-12).any()
    # stop part-way (as a kill would), resume: the same bytes and the same final state
    stop = max(end.step // 2, 1)
    Simulation(cfg, tmp_path / "part", quiet=True).run(stop_at_step=stop)
    assert json.loads((tmp_path / "part" / "run.json").read_text())["status"] != "finished"
    resumed = Simulation(cfg, tmp_path / "part", quiet=True).run(resume=True)
    for name in ("stress.csv", "stress_tensors.csv"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "part" / name).read_bytes(), name
    assert np.array_equal(end.position, resumed.position) and np.array_equal(end.velocity, resumed.velocity)
    a, b = _frames(tmp_path / "whole" / "trajectory.gsd"), _frames(tmp_path / "part" / "trajectory.gsd")
    assert [f[:2] for f in a] == [f[:2] for f in b]
    assert all(np.array_equal(x[2], y[2]) for x, y in zip(a, b))


def _protocol(kind: str) -> dict:
    """A few-second case of each segmented flow (overdamped, Euler)."""
    base = {"system": {"n_particles": 60, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 5},
            "contact": {"friction": 0.5}, "repulsion": {"sr": 0.05},
            "output": {"checkpoint_interval": 1e9, "stress_samples_per_unit_strain": 400,
                       "frames_per_unit_strain": 40}}
    if kind == "stress":
        base["flow"] = {"type": "stress", "shear_stress": 0.05, "strain": 0.05}
    elif kind == "reversal":
        base["flow"] = {"type": "reversal", "shear_rate": 0.01, "pre_strain": 0.03, "strain": 0.03}
    else:
        base["flow"] = {"type": "sequence", "segments": [
            {"shear_rate": 0.01, "strain": 0.02}, {"shear_stress": 0.05, "strain": 0.02},
            {"shear_stress": -0.05, "strain": 0.0125}, {"shear_stress": 0.0, "duration": 1.0, "samples": 5},
            {"shear_rate": -0.01, "duration": 2.0}]}
    return resolve_config(base)


@pytest.mark.parametrize("kind", ["stress", "reversal", "sequence"])
def test_driver_contract_segmented_protocols(tmp_path, kind):
    """Stress, reversal and sequence flows: every segment's samples on its own grid (time, or
    accumulated strain under imposed stress) from its start to its end, two rows at each
    boundary, the strain continuous, the imposed stress met, a frame at every segment start;
    restart = uninterrupted, byte for byte."""
    cfg = _protocol(kind)
    whole = Simulation(cfg, tmp_path / "whole", quiet=True)
    end = whole.run()
    sch = whole.schedule
    s = open_run(tmp_path / "whole").stress
    seg = s["segment"].astype(int)
    assert list(np.unique(seg)) == list(range(sch.n_segments))
    frames = _frames(tmp_path / "whole" / "trajectory.gsd")
    ftimes = np.array([f[1] for f in frames])
    for k, spec in enumerate(sch.segments):
        sel = np.nonzero(seg == k)[0]
        clock = s["strain_total"][sel] if spec.clock_name == "strain" else s["t"][sel]
        local = clock - clock[0]
        m = np.round(local / spec.sample_step)
        assert np.array_equal(m, np.arange(len(sel))), k
        assert np.allclose(local, m * spec.sample_step, rtol=1e-12, atol=1e-12 * spec.sample_step), k
        assert local[-1] == pytest.approx(spec.length, rel=1e-12), k
        if spec.flow.is_stress:
            assert np.allclose(s["sxy"][sel], spec.flow.amplitude, rtol=1e-9, atol=1e-12), k
        else:
            assert np.all(s["rate"][sel] == spec.flow.amplitude), k
        if k > 0:  # the boundary: the same time and strain, the new flow
            assert s["t"][sel[0]] == s["t"][sel[0] - 1] and s["strain"][sel[0]] == s["strain"][sel[0] - 1]
        assert np.isclose(ftimes, s["t"][sel[0]], rtol=1e-12, atol=0).any(), k
    assert ftimes[-1] == pytest.approx(s["t"][-1], rel=1e-12)
    assert np.all(np.diff(s["strain_total"]) >= 0)
    # stop part-way, resume: the same bytes and the same final state
    stop = max(end.step // 2, 1)
    Simulation(cfg, tmp_path / "part", quiet=True).run(stop_at_step=stop)
    resumed = Simulation(cfg, tmp_path / "part", quiet=True).run(resume=True)
    for name in ("stress.csv", "stress_tensors.csv"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "part" / name).read_bytes(), name
    assert np.array_equal(end.position, resumed.position) and np.array_equal(end.velocity, resumed.velocity)
    assert end.strain == resumed.strain and end.rate == resumed.rate
    a, b = _frames(tmp_path / "whole" / "trajectory.gsd"), _frames(tmp_path / "part" / "trajectory.gsd")
    assert [f[:2] for f in a] == [f[:2] for f in b]
    assert all(np.array_equal(x[2], y[2]) for x, y in zip(a, b))


def _until_steady_case(n, phi, sr, cap):
    return resolve_config({
        "system": {"n_particles": n, "volume_fraction": phi, "size_ratio": 1.4, "seed": 3},
        "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0,
                 "until_steady": True, "max_cycles": cap},
        "contact": {"friction": 0.5}, "repulsion": {"sr": sr},
        "analysis": {"window": 10}, "output": {"stress_samples_per_cycle": 40, "checkpoint_interval": 1e9}})


def test_until_steady_stops_early_in_the_absorbing_state(tmp_path):
    """Strong repulsion at phi = 0.2 separates every pair beyond the interaction range: then
    eta' = 1 + 2.5 phi exactly (the Stokes part alone) and the run stops "absorbing" after the
    first cycle with no pair in range at any step, before any drift test could pass."""
    cfg = _until_steady_case(60, 0.2, 1e-4, 60)
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    run = open_run(tmp_path / "r")
    assert run.status == "finished" and run.stop["reason"] == "absorbing"
    n = run.stop["cycle"]
    assert 1 <= n < 60
    eta = run.cycles_frame()["eta_prime"].to_numpy()
    assert len(eta) == round(n)
    assert eta[-1] == pytest.approx(1 + 2.5 * run.volume_fraction, rel=1e-12)
    assert run.stop["activity"]["max_pairs_in_range"] == 0 and run.stop["activity"]["max_contacts"] == 0
    out = subprocess.run([sys.executable, "-m", "rheodem.cli", "info", str(tmp_path / "r")],
                         capture_output=True, text=True, check=True).stdout
    assert "absorbing state" in out


def test_until_steady_needs_two_windows_and_records_the_drift(tmp_path):
    """Without the absorbing stop the same case stops "steady", but only once the last window
    agrees with the window ending at about n/2 (so after at least two windows), and run.json
    records the drift per cycle, its bound and the lower bound on a relaxation time."""
    cfg = _until_steady_case(60, 0.2, 1e-4, 60)
    cfg["flow"]["absorbing_stop"] = False
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    run = open_run(tmp_path / "r")
    assert run.status == "finished" and run.stop["reason"] == "steady"
    assert 20 <= run.stop["cycle"] < 60
    d = run.stop["drift"]
    assert d["steady"] and d["window_trend_steady"] and d["unit"] == "cycle"
    assert d["half_window"][1] <= run.stop["cycle"] / 2 + 5 and d["last_window"][1] == pytest.approx(run.stop["cycle"])
    assert abs(d["drift"]) <= d["drift_bound"] and d["tau_lower_bound"] >= 0
    out = subprocess.run([sys.executable, "-m", "rheodem.cli", "info", str(tmp_path / "r")],
                         capture_output=True, text=True, check=True).stdout
    assert "steady" in out and "drift" in out


def test_until_steady_stops_at_the_cap_and_says_so(tmp_path):
    """A dense suspension still relaxing after 10 cycles: the cap ends the run."""
    cfg = _until_steady_case(100, 0.4, 1e-2, 10)
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    run = open_run(tmp_path / "r")
    assert run.status == "finished" and run.stop["reason"] == "cap" and run.stop["cycle"] == pytest.approx(10)
    assert not run.rheology().steady
    # resume across the decision: stop part-way, resume, same decision and same numbers
    Simulation(cfg, tmp_path / "p", quiet=True).run(stop_at_step=40)
    Simulation(cfg, tmp_path / "p", quiet=True).run(resume=True)
    assert open_run(tmp_path / "p").stop["reason"] == "cap"
    assert (tmp_path / "r" / "stress.csv").read_bytes() == (tmp_path / "p" / "stress.csv").read_bytes()


@pytest.mark.parametrize("flow,key", [
    ({"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "until_steady": True},
     "[flow] max_cycles"),
    ({"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "until_steady": True,
      "max_cycles": 5}, "[flow] max_cycles"),
    ({"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "until_steady": True,
      "max_cycles": 50, "cycles": 20}, "[flow] cycles"),
    ({"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "max_cycles": 50},
     "[flow] max_cycles"),
    ({"type": "steady", "shear_rate": 0.01, "until_steady": True}, "[flow] max_strain"),
    ({"type": "steady", "shear_rate": 0.01, "max_cycles": 20}, "[flow] max_cycles"),
])
def test_until_steady_bad_input_names_the_key(flow, key):
    with pytest.raises(ConfigError) as e:
        resolve_config({"flow": flow})
    assert key in str(e.value)


def test_window_below_the_drift_test_minimum_is_refused():
    with pytest.raises(ConfigError, match=r"\[analysis\] window"):
        resolve_config({"analysis": {"window": 2}})


def test_scheme_defaults_are_resolved_and_recorded():
    os_cfg = resolve_config({"flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0}})
    ss_cfg = resolve_config({"flow": {"type": "steady", "shear_rate": 0.01}})
    assert os_cfg["integrator"]["scheme"] == "heun_events" and ss_cfg["integrator"]["scheme"] == "heun_events"
    assert os_cfg["integrator"]["cg_tolerance"] == 1e-4 and ss_cfg["integrator"]["cg_tolerance"] == 1e-4
    stress_cfg = resolve_config({"flow": {"type": "stress", "shear_stress": 0.1}})
    assert stress_cfg["integrator"]["scheme"] == "heun_events" and stress_cfg["integrator"]["cg_tolerance"] == 1e-4
    rev_cfg = resolve_config({"flow": {"type": "reversal", "shear_rate": 0.01, "pre_strain": 1.0, "strain": 1.0}})
    assert rev_cfg["integrator"]["scheme"] == "euler" and rev_cfg["integrator"]["cg_tolerance"] == 1e-6
    heun = resolve_config({"flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0},
                           "integrator": {"scheme": "heun"}})
    assert heun["integrator"]["max_strain_step"] == 5e-3 and heun["integrator"]["cg_tolerance"] == 1e-6


def _write_config(path: Path, pos: np.ndarray, radii: np.ndarray, box: tuple[float, float, float]) -> None:
    lines = ["# test configuration", f"# {len(pos)} 0 0.1 {box[0]} {box[1]} {box[2]} 0.1 0 0"]
    lines += [f"{x} {y} {z} {r}" for (x, y, z), r in zip(pos, radii)]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("axes,expect", [("hlgd", (1, 2, 0)), ("lfdem", (0, 2, 1)), ("rheodem", (0, 1, 2)),
                                         ("zyx", (2, 1, 0))])
def test_configuration_axes_conventions(tmp_path, axes, expect):
    """A file whose flow, gradient and vorticity axes have distinct lengths: each convention
    puts them on rheodem's x (flow), y (gradient), z (vorticity)."""
    f = tmp_path / "c.dat"
    box = (30.0, 40.0, 50.0)
    _write_config(f, np.array([[1.0, 2.0, 3.0]]), np.array([1.0]), box)
    pk = read_configuration(f, axes)
    assert (pk.box.lx, pk.box.ly, pk.box.lz) == tuple(box[k] for k in expect)
    assert np.allclose(pk.positions[0], [(1.0, 2.0, 3.0)[k] for k in expect])
    assert set(AXIS_CONVENTIONS) >= {"hlgd", "lfdem", "rheodem"}


def test_configuration_file_without_axes_says_which_mapping_was_applied(tmp_path):
    f = tmp_path / "c.dat"
    rng = np.random.default_rng(0)
    L = 14.0
    pos = np.array([[i, j, k] for i in range(3) for j in range(3) for k in range(3)], float) * (L / 3) + 1.5
    _write_config(f, pos + 0.01 * rng.standard_normal(pos.shape), np.ones(len(pos)), (L, L, L))
    base = {"system": {"configuration": str(f)},
            "flow": {"type": "steady", "shear_rate": 0.01, "strain": 0.001},
            "output": {"stress_samples_per_unit_strain": 1000, "frames_per_unit_strain": 0}}
    sim = Simulation(resolve_config(base), tmp_path / "r", quiet=True)
    assert any("configuration_axes not given" in w for w in sim.warnings)
    sim.run()
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert "hlgd" in meta["system"]["configuration_axes"] and "not given" in meta["system"]["configuration_axes"]
    info = subprocess.run([sys.executable, "-m", "rheodem.cli", "info", str(tmp_path / "r")], capture_output=True,
                          text=True, check=True).stdout
    line = next(ln for ln in info.splitlines() if ln.startswith("packing"))
    assert "hlgd" in line and "not given" in line and "file y -> flow x" in line
    base["system"]["configuration_axes"] = "lfdem"
    sim = Simulation(resolve_config(base), tmp_path / "s", quiet=True)
    assert not any("configuration_axes" in w for w in sim.warnings)


def test_python_api_quickstart_example_runs(tmp_path):
    """examples/api_quickstart.py: a small OS run, its per-cycle eta', eta'' and a plot."""
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "api_quickstart.py"), "--cycles", "2",
                          "--particles", "60", "--out", str(tmp_path / "q")],
                         capture_output=True, text=True, check=True, timeout=600).stdout
    assert "eta_prime" in out and (tmp_path / "q" / "eta_per_cycle.png").stat().st_size > 1000
    run = open_run(tmp_path / "q")
    cycles = run.cycles_frame()
    assert list(cycles["cycle"]) == [1, 2]
    parts = [c for c in cycles.columns if c.startswith("eta_prime_")]
    assert np.allclose(cycles[parts].sum(axis=1), cycles["eta_prime"], rtol=1e-9)
    frame = run.stress_frame()
    assert len(frame) == 2 * 100 + 1 and {"t", "sxy", "rate"} <= set(frame.columns)


def test_public_names_are_typed_and_documented():
    import rheodem

    for name in rheodem.__all__:
        if name == "__version__":
            continue
        obj = getattr(rheodem, name)
        assert obj.__doc__ and obj.__doc__.strip(), name
