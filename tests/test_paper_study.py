"""The paper's study (examples/paper): the sweep files are what make_sweeps.py writes, they expand to
the documented cases, the adhesive Hamaker constants hit their target Sr_attr at the reference gap, and
the claims script reads a results directory."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

PAPER = Path(__file__).resolve().parent.parent / "examples" / "paper"
SHARED = PAPER.parent.parent.parent / "shared" / "configurations"


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, PAPER / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sweep_files_are_those_make_sweeps_writes(tmp_path, monkeypatch):
    ms = _module("make_sweeps")
    monkeypatch.setattr(ms, "HERE", tmp_path)
    ms.main()
    written = sorted(p.name for p in tmp_path.glob("*.toml"))
    assert len(written) == 10  # quick and full: 4 each; the relaxation law: 2
    for name in written:
        assert (tmp_path / name).read_text() == (PAPER / name).read_text(), f"{name} differs: rerun make_sweeps.py"


def test_hamaker_constants_hit_the_target_relative_rates():
    ms = _module("make_sweeps")
    doc = tomllib.loads((PAPER / "quick_os_adhesive.toml").read_text())
    g0 = doc["zip"]["flow.strain_amplitude"]
    ham = doc["zip"]["attraction.hamaker"]
    assert doc["zip"]["repulsion.force"] == ham                                       # F_r = A
    k_a = 1.0 / (12 * 0.07**2 + 12 * 0.1**2)                                          # F_a / A at <h> = 0.07
    b = 6 * math.pi * 1e-3
    srs = [b * g * 0.1 / (k_a * a) for g, a in zip(g0, ham)]
    targets = ms.SR * 2
    assert all(abs(s / t - 1) < 1e-3 for s, t in zip(srs, targets))                 # 4-digit rounding
    assert min(targets) == pytest.approx(1e-4) and max(targets) == pytest.approx(10.0)
    assert len(ms.SR) == 11 and all(b_ / a_ == pytest.approx(10**0.5) for a_, b_ in zip(ms.SR, ms.SR[1:]))


@pytest.mark.skipif(not SHARED.is_dir(), reason="the paper's configurations (../shared) are not here")
@pytest.mark.parametrize("name,n_cases", [("quick_os_repulsive", 44), ("quick_os_adhesive", 22),
                                          ("quick_ss_repulsive", 22), ("quick_ss_adhesive", 22),
                                          ("full_os_repulsive", 88), ("full_os_adhesive", 88)])
def test_sweeps_expand_and_validate(name, n_cases):
    from rheodem.sweep.spec import load_sweep

    spec = load_sweep(PAPER / f"{name}.toml")
    assert len(spec.cases) == n_cases
    for case in spec.cases:
        flow = case.config["flow"]
        if flow["type"] == "oscillatory":
            assert flow["until_steady"] and flow["max_cycles"] == (200 if name.startswith("quick") else 10000)
        assert case.config["system"]["configuration_axes"] == "hlgd"


def test_claims_script_on_a_results_table(tmp_path):
    sys.path.insert(0, str(Path(__file__).parent))
    from test_sweep_figures import _rows

    from rheodem.sweep.collect import write_tables

    rows = _rows()
    for r in rows:
        r["sweep"] = f"quick_{'ss' if r['flow'] == 'steady' else 'os'}_x"
    write_tables(rows, tmp_path, stem="quick_all")
    out = subprocess.run([sys.executable, str(PAPER / "claims.py"), str(tmp_path), "--json", str(tmp_path / "c.json")],
                         capture_output=True, text=True, check=True).stdout
    assert "## SS: eta_R against Sr" in out and "## Stress budget" in out
    import json

    res = json.loads((tmp_path / "c.json").read_text())
    ss = [r for r in res["steady_shear"] if r["kind"] == "repulsive"]
    assert ss and abs(ss[0]["slope"]) < 1e-9                                         # the synthetic SS is flat
    bud = {(r["flow"], r["kind"]): r for r in res["budgets"]}
    assert bud[("steady", "repulsive")]["contact_median"] == pytest.approx(1.0 / 6.0, rel=1e-9)   # 1 of 6.0


def test_law_sweeps_cover_the_design():
    """The relaxation-law sweeps: gamma0 0.02-0.2 x Sr_repl 1e-4-1e-1 (half decades) x three
    random packings, and the paper's file as a separate series, each to the absorbing state or
    2000 cycles; Sr varies slowest (cheap, fast-relaxing points first)."""
    doc = tomllib.loads((PAPER / "law_os_repulsive.toml").read_text())
    grid = doc["grid"]
    assert list(grid) == ["repulsion.sr", "flow.strain_amplitude", "system.seed"]
    assert grid["flow.strain_amplitude"] == [0.02, 0.05, 0.1, 0.2] and grid["system.seed"] == [1, 2, 3]
    sr = grid["repulsion.sr"]
    assert sr[0] == pytest.approx(1e-4) and sr[-1] == pytest.approx(0.1) and len(sr) == 7
    base = tomllib.loads((PAPER / doc["base"]).read_text())
    assert base["flow"]["cycles"] >= 2000 and base["flow"]["absorbing_stop"] is True
    paper = tomllib.loads((PAPER / "law_os_repulsive_paper.toml").read_text())
    assert paper["grid"]["repulsion.sr"] == sr and "system.seed" not in paper["grid"]
