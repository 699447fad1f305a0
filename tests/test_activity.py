"""Stroboscopic activity, the per-step interaction record and the absorbing stop.

Two-sphere cases with known answers (a pair that never comes into range under affine
shear: absorbing after one cycle, eta' = 1 + 2.5 phi exactly; a pair that passes inside
the lubrication range without touching: counted, and, two-body Stokes lubrication being
reversible, absorbing; the same pair with repulsion: not absorbing), the record against the
pairs seen in the frames, exact restarts of the record, and the helpers against closed
forms.
"""

from __future__ import annotations

import json
from pathlib import Path

import gsd.fl
import gsd.hoomd
import numpy as np
import pytest

from rheodem import Simulation, open_run
from rheodem.analysis.activity import (ACTIVITY_COLUMNS, StroboscopicActivity, affine_min_gap,
                                       displacement_stats, read_activity, read_strobe)
from rheodem.model.box import Box
from rheodem.config import ConfigError, resolve_config
from rheodem.integrators.overdamped.activity import (A_DROPPED, N_ACC, SEEN_CYCLE, SEEN_NOW, InteractionRecord,
                                                     record_interactions, transfer_seen)
from rheodem.model.neighbors import find_pairs


def _two_spheres(path: Path, dx: float, dy: float) -> Path:
    """Two unit spheres in a 20^3 box, sphere 2 at (dx, dy, 0) from sphere 1 (x flow, y gradient)."""
    path.write_text("# np1 np2 vf lx ly lz vf1 vf2 disp\n# 2 0 0.001 20 20 20 0.001 0 0\n"
                    f"5 10 10 1\n{5 + dx} {10 + dy} 10 1\n")
    return path


def _two_sphere_case(conf: Path, gamma0: float, cycles: float, sections: dict | None = None, **flow) -> dict:
    return resolve_config({**(sections or {}),
        "system": {"configuration": str(conf), "configuration_axes": "rheodem"},
        "flow": {"type": "oscillatory", "strain_amplitude": gamma0, "angular_frequency": 1.0, "cycles": cycles,
                 **flow},
        "output": {"stress_samples_per_cycle": 40, "frames_per_cycle": 0, "checkpoint_interval": 1e9}})


def test_affine_min_gap_closed_form():
    box = Box(20.0, 20.0, 20.0)
    pos = np.array([[5.0, 10.0, 10.0], [7.5, 12.0, 10.0]])
    r = np.ones(2)
    # |r(gamma)|^2 = (2.5 + 2 gamma)^2 + 4: smallest at gamma = -gamma0 while 2.5 - 2 gamma0 > 0
    for g0 in (0.5, 1.0):
        expect = np.sqrt((2.5 - 2 * g0) ** 2 + 4.0) - 2.0
        assert affine_min_gap(pos, r, box, 0.0, g0, 0.2) == pytest.approx(expect, rel=1e-12)
    # too far apart to come near the range at all (gap 1.2 > 0.2 + 2 gamma0 (2 + 0.2)): inf
    assert affine_min_gap(pos, r, box, 0.0, 0.1, 0.2) == np.inf
    # past the aligned position (gamma = -1.25) the minimum is the head-on gap 0
    assert affine_min_gap(pos, r, box, 0.0, 2.0, 0.2) == pytest.approx(0.0, abs=1e-12)
    # brute force over a fine strain grid, in a random packing with Lees–Edwards images
    rng = np.random.default_rng(4)
    box = Box(8.0, 8.0, 8.0)
    pos = rng.uniform(0, 8.0, (40, 3))
    rad = np.ones(40)
    g0 = 0.3
    best = np.inf
    for g in np.linspace(-g0, g0, 1201):
        p = pos.copy()
        p[:, 0] += g * (p[:, 1] - 4.0)
        _, _, _, h = find_pairs(p, rad, box, g, 2.0)
        if h.size:
            best = min(best, h.min())
    exact = affine_min_gap(pos, rad, box, 0.0, g0, 0.2)
    assert exact <= best + 1e-12 and best - exact < 1e-3


def test_displacement_stats():
    prev = np.zeros((4, 3))
    now = np.array([[0.0, 0.0, 0.0], [0.005, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.03]])
    s = displacement_stats(prev, now, 0.01)
    assert s["active_fraction"] == 0.5
    assert s["mean_displacement"] == pytest.approx((0.005 + 0.02 + 0.03) / 4)
    assert s["msd"] == pytest.approx((0.005**2 + 0.02**2 + 0.03**2) / 4)
    assert s["msd_y"] == pytest.approx(0.02**2 / 4) and s["msd_z"] == pytest.approx(0.03**2 / 4)
    assert s["max_displacement"] == pytest.approx(0.03)


def test_transfer_seen_counts_pairs_that_leave_the_list():
    acc = np.zeros(N_ACC)
    old_i, old_j = np.array([0, 0, 1]), np.array([1, 2, 2])
    seen = np.array([SEEN_CYCLE, 0, SEEN_CYCLE | SEEN_NOW], np.int8)
    new = transfer_seen(old_i, old_j, seen, np.array([0, 1]), np.array([1, 3]), acc)
    assert new.tolist() == [SEEN_CYCLE, 0]
    assert acc[A_DROPPED] == 1  # (1, 2) interacted and left; (0, 2) had not interacted
    rec = InteractionRecord(4)
    rec.seen_pair = new
    rec.acc[:] = acc
    assert rec.summary()["interacting_pairs"] == 2


def test_pair_out_of_range_is_absorbing_after_one_cycle(tmp_path):
    """gamma0 = 0.5: the smallest gap is 0.5 > reach 0.2, no force ever acts."""
    conf = _two_spheres(tmp_path / "two.dat", 2.5, 2.0)
    cfg = _two_sphere_case(conf, 0.5, 5)
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    run = open_run(tmp_path / "r")
    assert run.status == "finished" and run.stop["reason"] == "absorbing"
    assert run.stop["cycle"] == pytest.approx(1.0)
    eta = run.cycles_frame()["eta_prime"].to_numpy()
    assert len(eta) == 1 and eta[0] == pytest.approx(1 + 2.5 * run.volume_fraction, rel=1e-12)
    a = read_activity(tmp_path / "r")
    assert a["cycle"].tolist() == [1.0]
    assert a["absorbing"][0] == 1 and a["interacting_pairs"][0] == 0 and a["max_pairs_in_range"][0] == 0
    assert a["affine_min_gap"][0] == pytest.approx(0.5, abs=1e-4)
    assert a["active_fraction"][0] == 0 and a["max_displacement"][0] < 1e-6
    assert run.stop["activity"]["absorbing"] == 1.0
    # the switch: the same case runs all its cycles, each one absorbing
    cfg2 = _two_sphere_case(conf, 0.5, 3, absorbing_stop=False)
    Simulation(cfg2, tmp_path / "r2", quiet=True).run()
    assert open_run(tmp_path / "r2").stop["reason"] == "end"
    assert read_activity(tmp_path / "r2")["absorbing"].tolist() == [1.0, 1.0, 1.0]


def test_lubricated_pair_is_reversible_and_absorbing(tmp_path):
    """gamma0 = 1, no repulsion: the pair passes within 0.06 of contact each half cycle, inside
    h_out but never touching. Lubrication alone is reversible (two-body Stokes flow), so the
    cycle is absorbing although the pair is counted, and its eta' keeps the lubrication part."""
    conf = _two_spheres(tmp_path / "two.dat", 2.5, 2.0)
    Simulation(_two_sphere_case(conf, 1.0, 3), tmp_path / "r", quiet=True).run()
    run = open_run(tmp_path / "r")
    assert run.stop["reason"] == "absorbing" and run.stop["cycle"] == pytest.approx(1.0)
    a = read_activity(tmp_path / "r")
    assert a["cycle"].tolist() == [1.0]
    assert a["interacting_pairs"][0] == 1 and a["interacting_fraction"][0] == 1
    assert a["max_pairs_in_range"][0] == 1 and a["max_contacts"][0] == 0 and a["max_forced_pairs"][0] == 0
    assert a["absorbing"][0] == 1 and a["active_fraction"][0] == 0 and a["max_displacement"][0] < 1e-4
    assert a["pairs_h_out_start"][0] == 0  # gap 1.2 at the cycle starts
    assert a["affine_min_gap"][0] < 0.2
    eta = run.cycles_frame()["eta_prime"].to_numpy()
    assert eta[0] > 1 + 2.5 * run.volume_fraction + 1e-9  # the lubrication dissipates


def test_repulsive_pair_is_counted_and_not_absorbing(tmp_path):
    """The same encounter with repulsion (cutoff 0.2 a): a force that is not hydrodynamic acts
    each half cycle, so no cycle is absorbing and the run goes on to its end."""
    conf = _two_spheres(tmp_path / "two.dat", 2.5, 2.0)
    cfg = _two_sphere_case(conf, 1.0, 3, sections={"repulsion": {"sr": 1e-2}})
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    run = open_run(tmp_path / "r")
    assert run.stop["reason"] == "end"
    a = read_activity(tmp_path / "r")
    assert a["cycle"].tolist() == [1.0, 2.0, 3.0]
    assert a["interacting_pairs"].tolist() == [1.0, 1.0, 1.0]
    assert a["max_forced_pairs"].tolist() == [1.0, 1.0, 1.0] and a["max_contacts"].tolist() == [0.0, 0.0, 0.0]
    assert (a["absorbing"] == 0).all()


def test_forced_pairs_are_contacts_and_pairs_inside_the_force_reach():
    """record_interactions: a pair inside the reach counts as forced when it overlaps or its gap
    is below the force reach (acc[A_FORCE_REACH]); with reach 0 only contacts are forced."""
    from rheodem.integrators.overdamped.activity import A_MAX_FORCED
    from rheodem.integrators.overdamped.solver import G_ACTIVE, G_H, N_GEO
    geo = np.zeros((4, N_GEO))
    geo[:, G_ACTIVE] = [1.0, 1.0, 1.0, 0.0]
    geo[:, G_H] = [-1e-4, 0.05, 0.15, 0.3]
    pi, pj = np.array([0, 0, 1, 2]), np.array([1, 2, 2, 3])
    for reach, forced in ((0.0, 1), (0.1, 2), (0.2, 3)):
        rec = InteractionRecord(4, reach)
        record_interactions(geo, pi, pj, rec.sized(4), rec.seen_part, rec.acc)
        assert rec.summary()["max_forced_pairs"] == forced
        assert rec.summary()["max_pairs_in_range"] == 3 and rec.summary()["max_contacts"] == 1
    rec.reset(pi, pj)  # the next cycle starts from the last solve's count
    assert rec.acc[A_MAX_FORCED] == 3


def test_resume_upgrades_an_activity_file_of_0_2(tmp_path):
    """A 0.2 activity.csv (no max_forced_pairs) gets the column (NOT_RECORDED), the torn line dropped."""
    from rheodem.analysis.activity import NOT_RECORDED
    from rheodem.observers.strobe import _COLUMNS_0_2, upgrade_activity_file
    path = tmp_path / "activity.csv"
    row = ",".join(str(float(k)) for k in range(len(_COLUMNS_0_2)))
    path.write_text(",".join(_COLUMNS_0_2) + "\n" + row + "\n" + row + "\n" + row[:7])
    assert upgrade_activity_file(path)
    a = read_activity(tmp_path)
    assert list(a) == list(ACTIVITY_COLUMNS) and a["cycle"].size == 2
    assert (a["max_forced_pairs"] == NOT_RECORDED).all()
    assert (a["affine_min_gap"] == _COLUMNS_0_2.index("affine_min_gap")).all()
    assert not upgrade_activity_file(path)  # already today's layout


def test_strobe_follows_a_sphere_through_the_lees_edwards_boundary(tmp_path):
    """The same reversible pair, placed so that the lower sphere dips through y = 0 during the
    encounter and comes back: its unwrapped trajectory must be the lab-frame one (affine
    velocity of its unwrapped height), so its stroboscopic displacement stays ~0. Following the
    wrapped height instead would leave Ly (gamma_out - gamma_back) ~ 20 x O(0.1) in x."""
    conf = tmp_path / "two.dat"
    conf.write_text("# np1 np2 vf lx ly lz vf1 vf2 disp\n# 2 0 0.001 20 20 20 0.001 0 0\n"
                    "5 0.02 10 1\n7.5 2.02 10 1\n")
    cfg = _two_sphere_case(conf, 1.0, 2)
    cfg["output"]["frames_per_cycle"] = 200
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    with gsd.hoomd.open(str(tmp_path / "r" / "trajectory.gsd")) as traj:
        y = np.array([f.log["particles/position64"][0, 1] + 10.0 for f in traj])  # frames are centred
        uy = np.array([f.log["particles/unwrapped_position"][0, 1] for f in traj])
    box_y = 20.0
    y_lab = np.where(y > box_y / 2, y - box_y, y)
    assert (uy < 0).any() and (y > box_y / 2).any(), "the sphere must cross y = 0 and come back"
    assert np.allclose(uy, y_lab, atol=1e-9)
    a = read_activity(tmp_path / "r")
    assert (a["interacting_pairs"] == 1).all()
    assert (a["max_displacement"] < 1e-3).all(), a["max_displacement"].tolist()


def _small_os(tmp: Path | None = None, **output) -> dict:
    return resolve_config({
        "system": {"n_particles": 60, "volume_fraction": 0.40, "size_ratio": 1.4, "seed": 5},
        "flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0, "cycles": 3},
        "contact": {"friction": 0.5}, "repulsion": {"sr": 0.05},
        "output": {"stress_samples_per_cycle": 40, "frames_per_cycle": 20, "checkpoint_interval": 1e9, **output}})


@pytest.mark.parametrize("scheme", ["heun_events", "heun"])
def test_record_against_frames_and_restart(tmp_path, scheme):
    cfg = _small_os()
    cfg["integrator"]["scheme"] = scheme
    whole = Simulation(cfg, tmp_path / "whole", quiet=True)
    end = whole.run()
    a = read_activity(tmp_path / "whole")
    assert list(a) == list(ACTIVITY_COLUMNS) and a["cycle"].tolist() == [1.0, 2.0, 3.0]
    # every pair in range at a frame of cycle n (frames are at step times) was recorded
    s = whole.system
    with gsd.hoomd.open(tmp_path / "whole" / "trajectory.gsd") as f:
        frames = [(float(fr.log["rheodem/cycle"][0]), float(fr.log["rheodem/strain"][0]),
                   np.array(fr.log["particles/position64"]) + np.array([s.box.lx, s.box.ly, s.box.lz]) / 2)
                  for fr in f]
    stress = open_run(tmp_path / "whole").stress
    for n in (1, 2, 3):
        seen, most = set(), 0
        for cyc, strain, pos in frames:
            if n - 1 <= cyc <= n + 1e-9:
                i, j, _, _ = find_pairs(pos, s.radius, s.box, strain, s.reach)
                seen |= set(zip(i.tolist(), j.tolist()))
                most = max(most, len(i))
        k = n - 1
        assert a["interacting_pairs"][k] >= len(seen) > 0
        assert a["max_pairs_in_range"][k] >= most
        cyc_t = stress["t"] / whole.schedule.unit_time
        sel = (cyc_t >= n - 1 - 1e-9) & (cyc_t <= n + 1e-9)
        assert a["max_pairs_in_range"][k] >= stress["n_pairs"][sel].max()
        assert a["max_contacts"][k] >= stress["n_contacts"][sel].max()
        parts = {p for pr in seen for p in pr}
        assert a["interacting_fraction"][k] >= len(parts) / s.n
    # strobe positions: the state's unwrapped positions at each cycle start
    times, pos = read_strobe(tmp_path / "whole")
    assert np.allclose(times / whole.schedule.unit_time, [0, 1, 2, 3], atol=1e-9)
    assert np.array_equal(pos[-1], end.unwrapped)
    with gsd.fl.open(str(tmp_path / "whole" / "strobe.gsd"), "r") as f:  # the header travels with frame 0
        head = json.loads(bytes(f.read_chunk(0, "log/rheodem/run_json")))
    assert head["rheodem_version"] and head["seed"] == 5 and "sr_repl" in head["groups"]
    act = StroboscopicActivity(threshold=cfg["analysis"]["activity_threshold"]).compute(tmp_path / "whole")
    assert np.allclose(act.active_fraction, a["active_fraction"]) and np.allclose(act.msd, a["msd"])
    # a kill mid-cycle and a resume: the same record
    stop = max(end.step // 2 + 7, 1)
    Simulation(cfg, tmp_path / "part", quiet=True).run(stop_at_step=stop)
    Simulation(cfg, tmp_path / "part", quiet=True).run(resume=True)
    assert (tmp_path / "whole" / "activity.csv").read_bytes() == (tmp_path / "part" / "activity.csv").read_bytes()
    t2, p2 = read_strobe(tmp_path / "part")
    assert np.array_equal(times, t2) and np.array_equal(pos, p2)


def test_resume_cuts_the_record_back_to_the_checkpoint(tmp_path):
    """Rows and frames written after the last checkpoint (a kill) are dropped on resume."""
    cfg = _small_os()
    Simulation(cfg, tmp_path / "whole", quiet=True).run()
    part = tmp_path / "part"
    Simulation(cfg, part, quiet=True).run(stop_at_step=1)  # checkpoint before cycle 1 ends
    full = (tmp_path / "whole" / "activity.csv").read_text().splitlines(keepends=True)
    with (part / "activity.csv").open("a") as fh:  # a row past the checkpoint, as a kill leaves it
        fh.write(full[1])
    with gsd.fl.open(str(part / "strobe.gsd"), "r+") as f:
        f.write_chunk("log/rheodem/time", np.array([1e9]))
        f.write_chunk("log/particles/unwrapped_position", np.zeros((60, 3)))
        f.end_frame()
    Simulation(cfg, part, quiet=True).run(resume=True)
    assert (tmp_path / "whole" / "activity.csv").read_bytes() == (part / "activity.csv").read_bytes()
    assert len(read_strobe(part)[0]) == 4
    notes = [n for r in json.loads((part / "run.json").read_text())["resumes"] for n in r["notes"]]
    assert any("activity.csv" in n for n in notes) and any("strobe.gsd" in n for n in notes)


@pytest.mark.parametrize("section,key,value", [("analysis", "activity_threshold", 0.0),
                                               ("analysis", "activity_threshold", 20.0),
                                               ("flow", "absorbing_stop", "yes")])
def test_bad_activity_settings_name_the_key(section, key, value):
    raw = {"flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0}}
    raw.setdefault(section, {})[key] = value
    with pytest.raises(ConfigError) as e:
        resolve_config(raw)
    assert f"[{section}] {key}" in str(e.value)


def test_steady_shear_and_protocols_keep_no_strobe(tmp_path):
    cfg = resolve_config({"system": {"n_particles": 40, "volume_fraction": 0.3, "seed": 2},
                          "flow": {"type": "steady", "shear_rate": 0.01, "strain": 0.02},
                          "output": {"checkpoint_interval": 1e9}})
    Simulation(cfg, tmp_path / "ss", quiet=True).run()
    assert not (tmp_path / "ss" / "activity.csv").exists() and not (tmp_path / "ss" / "strobe.gsd").exists()


def test_every_cycle_has_its_row_at_large_times(tmp_path):
    """omega = 0.01 (T = 628): a cycle start k T and the kernel's sample time 100 k (T / 100)
    differ by an ulp for many k, and past t ~ 3e4 an ulp exceeds the kernel's landing
    tolerance: the chunk must still stop at every cycle start (a row per cycle, none merged)."""
    conf = _two_spheres(tmp_path / "two.dat", 2.5, 2.0)
    cfg = resolve_config({
        "system": {"configuration": str(conf), "configuration_axes": "rheodem"},
        "flow": {"type": "oscillatory", "strain_amplitude": 0.01, "angular_frequency": 0.01, "cycles": 130,
                 "absorbing_stop": False},
        "output": {"stress_samples_per_cycle": 100, "frames_per_cycle": 0, "checkpoint_interval": 1e9}})
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    a = read_activity(tmp_path / "r")
    assert a["cycle"].tolist() == [float(k) for k in range(1, 131)]
    _, pos = read_strobe(tmp_path / "r")
    assert pos.shape[0] == 131


@pytest.mark.parametrize("sample_times", ["exact", "interpolated"])
def test_every_cycle_start_lands_at_large_times(tmp_path, sample_times):
    """At t ~ 1e5 (omega 0.009091, the threshold study's gamma0 = 1.1) an ulp of t exceeds 1e-12
    of a sample interval, and the frame grid (k T) and the sample grid (100 k (T/100)) differ by
    one: steps that landed on a cycle start were not recognised as on it, the sample there and
    the cycle's stroboscopic row were lost (before the fix: 120 of 130 rows, 12 974 of 13 001
    samples). The landing tolerance is now at least 8 ulps of the call's largest time."""
    conf = _two_spheres(tmp_path / "two.dat", 2.5, 2.0)
    cfg = _two_sphere_case(conf, 1.1, 130, {"integrator": {"max_strain_step": 0.05}},
                           angular_frequency=0.009091, absorbing_stop=False)
    cfg["output"]["stress_samples_per_cycle"] = 100
    cfg["output"]["sample_times"] = sample_times
    Simulation(cfg, tmp_path / "r", quiet=True).run()
    a = read_activity(tmp_path / "r")
    assert a["cycle"].tolist() == [float(n) for n in range(1, 131)]
    t = np.asarray(open_run(tmp_path / "r").stress["t"])
    assert t.size == 130 * 100 + 1
    assert np.allclose(t / (2 * np.pi / 0.009091) * 100, np.arange(t.size), rtol=0, atol=1e-6)
