"""Reading run directories: partial files, symmetrised budget columns, snapshots."""

from __future__ import annotations

import numpy as np
import pytest

from analysis_helpers import CONTRIBUTIONS, RunSpec, os_stress_rows, write_run
from rheodem.analysis.rheology import OscillatoryShearRheology
from rheodem.analysis.summary import summarize_run
from rheodem.analysis.rundir import RunDir, RunDirError


def test_partial_last_line_is_ignored(tmp_path):
    cols = os_stress_rows(0.1, 0.1, 2, 5.0, 1.5)
    path = write_run(tmp_path / "r", RunSpec(), cols)
    with open(path / "stress.csv", "a") as f:
        f.write("999,1.0,0.1,0.2")  # a row being written
    run = RunDir(path)
    assert run.stress["t"].size == cols["t"].size
    assert run.flow == "oscillatory" and run.reference_rate == pytest.approx(0.01)
    assert run.contributions == list(CONTRIBUTIONS)
    assert not run.has_trajectory and run.n_frames == 0


def test_missing_files_raise(tmp_path):
    with pytest.raises(RunDirError, match="not a run directory"):
        RunDir(tmp_path / "nope")
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(RunDirError, match="invalid JSON"):
        RunDir(tmp_path)
    (tmp_path / "run.json").write_text("{}")
    (tmp_path / "stress.csv").write_text("t,strain\n")
    with pytest.raises(RunDirError, match="missing column"):
        RunDir(tmp_path)


def test_budget_uses_symmetrised_contributions(tmp_path):
    """sxy is symmetrised; the tangential F r stresslet is not: the budget must still add up."""
    g0, w = 0.1, 0.1
    cols = os_stress_rows(g0, w, 4, 5.0, 1.5, shares={"stokes": 0.3, "lubrication": 0.5,
                                                       "contact_tangential": 0.2})
    n = cols["t"].size
    tens = {"step": cols["step"], "t": cols["t"]}
    skew = 0.05 * np.cos(w * cols["t"])
    for c in CONTRIBUTIONS:
        for comp in ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz"):
            tens[f"{c}_{comp}"] = np.zeros(n)
        tens[f"{c}_xy"] = cols[f"sxy_{c}"].copy()
        tens[f"{c}_yx"] = cols[f"sxy_{c}"].copy()
    tens["contact_tangential_xy"] += skew  # antisymmetric part, absent from the total sxy
    tens["contact_tangential_yx"] -= skew
    cols["sxy_contact_tangential"] = tens["contact_tangential_xy"].copy()  # raw F_x r_y as logged
    path = write_run(tmp_path / "r", RunSpec(strain_amplitude=g0, angular_frequency=w), cols)
    names = list(tens)
    np.savetxt(path / "stress_tensors.csv", np.column_stack([tens[k] for k in names]), delimiter=",",
               header=",".join(names), comments="", fmt="%.17g")
    run = RunDir(path)
    raw = OscillatoryShearRheology(g0, w).compute(run.stress)
    assert sum(s.share for s in raw.budget.values()) > 1.05
    sym = OscillatoryShearRheology(g0, w).compute(run.budget_stress())
    assert sum(s.share for s in sym.budget.values()) == pytest.approx(1.0, rel=1e-9)
    assert sym.budget["contact_tangential"].share == pytest.approx(0.2, rel=1e-6)


def test_summarize_run_line(tmp_path):
    cols = os_stress_rows(0.1, 0.1, 12, 5.0, 1.5)
    path = write_run(tmp_path / "r", RunSpec(), cols)
    line = summarize_run(path)
    assert "|eta*| = 5.22" in line and "last 10 of 12 cycles" in line
    assert "no rheology summary" in summarize_run(tmp_path / "missing")
