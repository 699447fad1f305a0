"""The threshold study's record (examples/threshold/results): runs written with the study's
writers read back as the same runs, the merge of archived and live runs in threshold.py, and the
committed record rebuilt by threshold.py with no sweep directory at all."""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from rheodem.sweep.tables import CYCLE_ACTIVITY_COLUMNS, CycleTable
from rheodem.sweep.threshold_study import (RECORD_ACTIVITY, archived_cases, archived_costs, cost_per_cycle,
                                           threshold_cases, write_cases_csv, write_cycles_csv)

THRESHOLD = Path(__file__).resolve().parents[1] / "examples" / "threshold"


def _script():
    spec = importlib.util.spec_from_file_location("threshold_script", THRESHOLD / "threshold.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _d_yy(shape: str, n: np.ndarray, rng) -> np.ndarray:
    """Gradient diffusivity series of a known state."""
    if shape == "absorbing":
        return 0.05 * np.exp(-(n - 1) / 4.0)
    if shape == "quiet":
        return 1e-4 * (1 + 0.1 * rng.random(n.size)) + 0.05 * np.exp(-(n - 1) / 3.0)
    if shape == "active":
        return 0.3 + 0.5 * np.exp(-(n - 1) / 3.0) + rng.normal(0, 0.01, n.size)
    return 0.5 * np.exp(-(n - 1) / 500.0)  # relaxing


def _sweep(specs, seed: int = 0):
    """Result rows and a cycle table as ``rheodem collect`` gives them. Per run: (hash, kind,
    gamma0, packing seed, shape, cycles, stop reason, status, cycle whose activity row is
    missing or None)."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {k: [] for k in ("case", "kind", "flow", "strain_amplitude", "sr_repl", "system.seed", "n",
                                             "eta_prime", "eta_star", "eta_prime_contact", *CYCLE_ACTIVITY_COLUMNS)}
    rows = []
    for case, kind, g, pk, shape, cycles, reason, status, gap in specs:
        n = np.arange(1, cycles + 1, dtype=float)
        d = _d_yy(shape, n, np.random.default_rng(sum(map(ord, case))))
        f = np.clip(10 * d, 0, 1)
        e1 = 3.0 + 0.5 * np.exp(-n / 5.0) + rng.normal(0, 0.01, n.size)
        for k in range(cycles):
            act = {"active_fraction": f[k], "msd": 6 * d[k], "msd_y": 2 * d[k], "msd_z": 2 * d[k],
                   "interacting_fraction": f[k], "max_contacts": float(int(300 * f[k])),
                   "max_forced_pairs": float(int(400 * f[k])), "absorbing": float(shape == "absorbing" and k == cycles - 1)}
            for key, val in (("case", case), ("kind", kind), ("flow", "oscillatory"), ("strain_amplitude", g),
                             ("sr_repl", 1e-2 if kind == "repulsive" else np.nan), ("system.seed", pk), ("n", k + 1),
                             ("eta_prime", e1[k]), ("eta_star", 1.01 * e1[k]), ("eta_prime_contact", 0.1 * e1[k] * f[k])):
                cols[key].append(val)
            for c in CYCLE_ACTIVITY_COLUMNS:
                cols[c].append(np.nan if k + 1 == gap else act.get(c, 0.0))
        rows.append({"case": case, "status": status, "flow": "oscillatory", "volume_fraction": 0.4, "stop_reason": reason})
    arrays = {k: np.array(v, dtype=object if k in ("case", "kind", "flow") else float) for k, v in cols.items()}
    arrays["n"] = arrays["n"].astype(np.int64)
    return rows, CycleTable(arrays)


SPECS = [("absorb", "repulsive", 0.5, 1, "absorbing", 30, "absorbing", "finished", None),
         ("quiet", "none", 1.0, 1, "quiet", 40, "steady", "finished", None),
         ("active", "repulsive", 2.0, 1, "active", 60, "steady", "finished", None),
         ("relax", "repulsive", 1.2, 2, "relaxing", 50, None, "incomplete", 20),  # a merged row at 20
         ("short", "repulsive", 1.5, 1, "active", 5, None, "incomplete", None)]   # too short: left out
COSTS = {"absorb": {"steps": 3001, "cycles": 30, "cpu_seconds": 12.3, "rejected_steps": 4, "max_overlap": 1.234e-4},
         "active": {"steps": 360500, "cycles": 61, "cpu_seconds": 1270.4, "rejected_steps": 120, "max_overlap": 6.1e-3}}


def _record(tmp_path: Path):
    cases = threshold_cases(*_sweep(SPECS))
    write_cases_csv(tmp_path / "threshold_cases.csv", cases, COSTS)
    write_cycles_csv(tmp_path / "threshold_cycles.csv", cases)
    return cases


def test_the_record_reads_back_as_the_runs_that_wrote_it(tmp_path):
    cases = _record(tmp_path)
    assert sorted(c.case for c in cases) == ["absorb", "active", "quiet", "relax"]
    back = {c.case: c for c in archived_cases(tmp_path / "threshold_cases.csv", tmp_path / "threshold_cycles.csv")}
    assert sorted(back) == sorted(c.case for c in cases)
    for c in cases:
        b, r, rb = back[c.case], c.relaxation, back[c.case].relaxation
        assert (b.kind, b.sr, b.gamma0, b.packing, b.status, b.stop_reason) == (
            c.kind, c.sr, c.gamma0, c.packing, c.status, c.stop_reason)
        assert (rb.state, rb.cycles, rb.tau_censored, rb.n_state, rb.n_state_bound) == (
            r.state, r.cycles, r.tau_censored, r.n_state, r.n_state_bound)
        assert rb.tau == pytest.approx(r.tau, rel=1e-4, nan_ok=True)
        assert rb.d_yy == pytest.approx(r.d_yy, rel=1e-5, abs=1e-12)
        assert rb.f_last == pytest.approx(r.f_last, rel=1e-5)
        np.testing.assert_allclose(b.eta_prime, c.eta_prime, rtol=1e-7)
        np.testing.assert_allclose(b.eta_star, c.eta_star, rtol=1e-7)
        np.testing.assert_allclose(b.contact_share, c.contact_share, rtol=1e-4, atol=1e-12)
        for col in RECORD_ACTIVITY:
            np.testing.assert_allclose(b.activity[col], c.activity[col], rtol=1e-5, atol=1e-12)
    assert [c.relaxation.state for c in cases] == ["absorbing", "quiet", "active", "relaxing"]
    assert np.isnan(back["relax"].activity["msd_y"][19]) and back["relax"].relaxation.cycles == 50
    # written again from what was read: the same series; the rows differ at most where a fit on
    # the rounded series crosses a rounding of its printed value (tau 492.3 -> 492.4 here, a
    # run of 50 cycles with a decay time of 500), and from then on the record stays as it is
    gens = []
    src = tmp_path
    for k in (1, 2):
        d = tmp_path / f"gen{k}"
        d.mkdir()
        runs = archived_cases(src / "threshold_cases.csv", src / "threshold_cycles.csv")
        write_cases_csv(d / "threshold_cases.csv", runs, archived_costs(src / "threshold_cases.csv"))
        write_cycles_csv(d / "threshold_cycles.csv", runs)
        gens.append([(d / f).read_text() for f in ("threshold_cases.csv", "threshold_cycles.csv")])
        src = d
    assert gens[0][1] == (tmp_path / "threshold_cycles.csv").read_text()
    assert gens[1] == gens[0]
    with (tmp_path / "threshold_cases.csv").open() as fh:
        first = list(csv.DictReader(fh))
    with (tmp_path / "gen1" / "threshold_cases.csv").open() as fh:
        again = list(csv.DictReader(fh))
    for r, a in zip(first, again):
        assert {k: v for k, v in r.items() if k not in ("tau", "tau_err")} == {
            k: v for k, v in a.items() if k not in ("tau", "tau_err")}


def test_archived_costs_have_the_live_format_and_repeat_the_row(tmp_path):
    _record(tmp_path)
    costs = archived_costs(tmp_path / "threshold_cases.csv")
    a = costs["active"]
    assert set(COSTS["active"]) <= set(a)
    # per cycle over run.json's 61 cycles, as the row printed it; steps = that x the run's 60 cycles
    assert a["steps_per_cycle"] == round(360500 / 61) and a["steps"] == round(360500 / 61) * 60
    assert a["cycles"] == 60 and a["cpu_seconds"] == 1270 and a["rejected_steps"] == 120 and a["max_overlap"] == 6.1e-3
    assert cost_per_cycle(a) == (5910.0, 20.8)
    q = costs["quiet"]
    assert q["steps"] is None and q["cpu_seconds"] is None and q["rejected_steps"] is None and q["max_overlap"] is None
    assert cost_per_cycle(q, 40) == (None, None)


def test_merge_of_archived_and_live_runs(tmp_path):
    th = _script()
    _record(tmp_path)
    archived = archived_cases(tmp_path / "threshold_cases.csv", tmp_path / "threshold_cycles.csv")
    rows, table = _sweep([
        ("active", "repulsive", 2.0, 1, "active", 40, "request", "incomplete", None),   # same hash, fewer cycles
        ("quiet", "none", 1.0, 1, "quiet", 60, "steady", "finished", None),              # same hash, more cycles
        ("relax_long", "repulsive", 1.2, 2, "relaxing", 100, "cap", "finished", None),   # long run of relax's key
        ("absorb_long", "repulsive", 0.5, 1, "absorbing", 20, None, "incomplete", None)], seed=1)  # fewer than absorb's
    live = threshold_cases(rows, table)
    hashes = {r["case"] for r in rows}
    merged, taken, notes = th._merge_archive(live, archived, hashes)
    cases, superseded = th._latest_runs(merged, {h: 1 for h in hashes})
    kept = {c.case: c for c in cases}
    assert sorted(kept) == ["absorb", "active", "quiet", "relax_long"]
    assert superseded == ["absorb_long", "relax"]
    assert kept["active"].relaxation.cycles == 60 and any(kept["active"] is a for a in archived)
    assert any("active" in n and "40 cycles" in n for n in notes)
    assert kept["quiet"].relaxation.cycles == 60 and any(kept["quiet"] is c for c in live)
    assert sorted(taken) == ["absorb", "active", "relax"]
    assert sorted(h for h in taken if h in kept) == ["absorb", "active"]  # threshold.json's archived_runs


def test_threshold_py_without_sweep_directories_rebuilds_the_committed_record(tmp_path, monkeypatch, capsys):
    """threshold.py --no-collect on a copy of examples/threshold/results and no sweep directory:
    every committed run comes back with its state, cycles and tau, the phase map keeps its
    points, the adhesive and steady-state sections are carried."""
    th = _script()
    out = tmp_path / "results"
    shutil.copytree(THRESHOLD / "results", out)
    old_json = json.loads((out / "threshold.json").read_text())
    with (out / "threshold_cases.csv").open() as fh:
        old = {r["case"]: r for r in csv.DictReader(fh)}
    none = tmp_path / "absent"
    monkeypatch.setattr(sys, "argv", ["threshold.py", str(none / "a"), str(none / "b"), "--adhesive", str(none / "c"),
                                      "--steady", str(none / "d"), "--no-collect", "--bootstrap", "0", "--out", str(out)])
    assert th.main() == 0
    assert "raw data not present" in capsys.readouterr().out
    with (out / "threshold_cases.csv").open() as fh:
        new = {r["case"]: r for r in csv.DictReader(fh)}
    assert sorted(new) == sorted(old)
    for h, r in old.items():
        assert (new[h]["state"], new[h]["cycles"], new[h]["tau"], new[h]["steps_per_cycle"],
                new[h]["cpu_s_per_cycle"]) == (r["state"], r["cycles"], r["tau"], r["steps_per_cycle"],
                                               r["cpu_s_per_cycle"]), h
    j = json.loads((out / "threshold.json").read_text())
    assert j["archived_runs"] == sorted(old) and j["runs"] == old_json["runs"]
    assert j["superseded_runs"] == old_json["superseded_runs"]
    assert j["phase_map"]["points"] == old_json["phase_map"]["points"]
    assert j["phase_map"]["by_state"] == old_json["phase_map"]["by_state"]
    assert [(v["case"], v["verdict"], v["cycles"]) for v in j["adhesive_long"]] == [
        (v["case"], v["verdict"], v["cycles"]) for v in old_json["adhesive_long"]]
    assert j["steady_fig2"]["points"] == old_json["steady_fig2"]["points"]
    kept = (out / "fig11_steady_viscosity.png").read_bytes()
    assert kept == (THRESHOLD / "results" / "fig11_steady_viscosity.png").read_bytes()


def _steady_row(case: str, flow: str, seed: int, sr: float, eta: float, stop: str = "steady",
                status: str = "finished") -> dict:
    """A steady Fig. 2 sweep row (repulsive) as ``rheodem collect`` gives it."""
    r = {"case": case, "status": status, "flow": flow, "packing": f"random seed {seed}", "repulsion.sr": sr,
         "sr_repl": sr * 1.0000001, "repulsion_force": 0.01 / sr, "contact_number": 0.9, "steady": True}
    if flow == "oscillatory":
        r.update({"stop_reason": stop, "strain_amplitude": 2.0, "angular_frequency": 0.005, "n_cycles": 21.0,
                  "eta_star": eta, "eta_star_err": 0.0123456789, "stop.drift.drift_bound": 0.031})
    else:
        r.update({"stop_reason": "end", "shear_rate": 0.01, "strain": 20.0, "eta_r": eta, "eta_r_err": 0.02})
    return r


def _steady_rows(shift: float = 0.0) -> list[dict]:
    rng = np.random.default_rng(5)
    return [_steady_row(f"{flow[:2]}{seed}{k}", flow, seed, sr, 7.0 + 0.3 * k + shift + rng.normal(0, 0.01),
                        stop="cap" if (flow == "oscillatory" and seed == 3 and k == 0) else "steady")
            for flow in ("oscillatory", "steady") for seed in (1, 2, 3) for k, sr in enumerate((1e-3, 1e-2, 1e-1, 1.0))]


def test_steady_record_reads_back_as_the_rows_that_wrote_it(tmp_path):
    """steady_runs.csv keeps what the points and fits need to the last bit: the points rebuilt
    from it equal those of the sweep rows, per-packing values included."""
    from rheodem.sweep.threshold_study import archived_steady_rows, steady_viscosity, write_steady_csv
    rows = _steady_rows()
    write_steady_csv(tmp_path / "steady_runs.csv", rows, {"os10": {"cpu_seconds": 431.5, "steps": 123000}})
    back = archived_steady_rows(tmp_path / "steady_runs.csv")
    assert len(back) == len(rows)
    for flow in ("oscillatory", "steady"):
        assert steady_viscosity(back, "repulsive", flow) == steady_viscosity(rows, "repulsive", flow)
    pts = steady_viscosity(back, "repulsive", "oscillatory")
    assert [p["packings"] for p in pts] == [2, 3, 3, 3]
    assert [r["counted"] for r in pts[0]["runs"]] == [True, True, False]
    by = {r["case"]: r for r in back}
    assert by["os10"]["cpu_seconds"] == 431.5 and by["os20"]["cpu_seconds"] is None
    assert by["st10"]["eta_star"] is None and by["st10"]["flow"] == "steady"


def test_steady_section_merges_live_and_archived_runs_by_case(tmp_path, monkeypatch):
    """A live sweep with a few steady runs does not drop the record's other runs: a finished live
    run replaces its archived case, an unfinished one does not, new cases join."""
    from rheodem.sweep.threshold_study import archived_steady_rows, write_steady_csv
    th = _script()
    write_steady_csv(tmp_path / "steady_runs.csv", _steady_rows())
    archived = archived_steady_rows(tmp_path / "steady_runs.csv")
    live = [_steady_row("os21", "oscillatory", 2, 1e-2, 9.5),                       # finished: replaces
            _steady_row("os22", "oscillatory", 2, 1e-1, 1.0, stop=None, status="incomplete"),  # keeps archived
            _steady_row("st43", "steady", 4, 1.0, 8.2)]                              # a new packing
    monkeypatch.setattr(th, "collect_tables", lambda d: (live, CycleTable({"case": np.array([], dtype=object),
                                                                            "n": np.array([], np.int64)})))
    notes: list[str] = []
    out = tmp_path / "out"
    out.mkdir()
    section, _, _ = th._steady_section([tmp_path / "live"], {"json": {}, "steady": archived}, out, None, notes)
    assert section["runs"] == 25 and len(section["archived_runs"]) == 23
    assert any("os22" in n and "incomplete" in n for n in notes)
    os_pts = {round(p["sr"], 6): p for p in section["points"]["repulsive/oscillatory"]}
    vals = {r["case"]: r["eta"] for r in os_pts[0.01]["runs"]}
    assert vals["os21"] == 9.5 and vals["os11"] == pytest.approx(7.3, abs=0.05)
    assert {r["case"]: r["eta"] for r in os_pts[0.1]["runs"]}["os22"] == pytest.approx(7.6, abs=0.05)
    ss = {round(p["sr"], 6): p for p in section["points"]["repulsive/steady"]}
    assert ss[1.0]["packings"] == 4
    rewritten = archived_steady_rows(out / "steady_runs.csv")
    assert len(rewritten) == 25 and (out / "fig11_steady_viscosity.png").exists()
