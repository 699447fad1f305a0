"""Collection: one row per case with parameters, groups and the analyze --json fields; CSV and parquet."""

from __future__ import annotations

import json
import math
import os
import sys
import tomllib

import pytest
from sweep_helpers import TINY_OS, TINY_SS

from rheodem.analysis.summary import analyze_run
from rheodem.cli import main
from rheodem.sweep.collect import (ParquetUnavailable, collect, read_results_csv, table_columns,
                                   write_tables)
from rheodem.sweep.execute import prepare_case, run_case
from rheodem.sweep.spec import expand


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """A sweep directory with a repulsive SS case, an adhesive OS case and a failed case."""
    root = tmp_path_factory.mktemp("collect") / "sw"
    ss = tomllib.loads(TINY_SS)
    ss["repulsion"] = {"sr": 2.0}
    os_ = tomllib.loads(TINY_OS)
    os_["repulsion"] = {"sr": 1.0}
    os_["attraction"] = {"hamaker": 0.05}
    cases = (expand(ss, {"repulsion.sr": [2.0]}, {}) + expand(os_, {"attraction.hamaker": [0.05]}, {})
             + expand(tomllib.loads(TINY_SS), {"system.n_particles": [10]}, {}))
    for k, case in enumerate(cases):
        object.__setattr__(case, "index", k)
        d = prepare_case(root, case)
        run_case(str(d), case.config)
    return root, cases


def test_one_row_per_case_with_params_groups_and_analysis(sweep_dir):
    root, cases = sweep_dir
    rows = collect(root)
    assert [r["case"] for r in rows] == [c.hash for c in cases]
    ss, os_, bad = rows
    assert ss["repulsion.sr"] == 2.0 and os_["attraction.hamaker"] == 0.05 and bad["system.n_particles"] == 10
    for row in (ss, os_):
        assert row["status"] == "finished" and row["error"] is None
        d = root / "cases" / row["case"]
        ref = analyze_run(d).to_dict()
        for key, value in ref.items():
            if key == "path" or isinstance(value, (list, dict)):
                continue
            assert row[key] == value, key
        for c, share in ref["budget"].items():
            assert row[f"budget.{c}"] == share
            assert row[f"budget_values.{c}.value"] == ref["budget_values"][c]["value"]
        assert json.loads(row["gap_histogram.counts"]) == ref["gap_histogram"]["counts"]
        groups = json.loads((d / "run.json").read_text())["groups"]
        assert row["stokes_number"] == groups["stokes_number"]
        assert row["repulsion_force"] == pytest.approx(groups["repulsion_force"])
    assert ss["flow"] == "steady" and ss["eta_r"] > 1 and ss.get("eta_star") is None
    assert ss["sr_repl"] == pytest.approx(2.0) and ss["sr_attr"] is None  # repulsive: no Sr_attr
    assert os_["flow"] == "oscillatory" and os_["eta_star"] > 1 and os_.get("eta_r") is None
    assert os_["sr_attr"] is not None and os_["sr_attr"] > 0 and os_["attraction_force_at_contact"] > 0
    assert math.isinf(ss["friction_scaled_rate"])


def test_failed_case_row(sweep_dir):
    root, cases = sweep_dir
    bad = collect(root)[2]
    assert bad["status"] == "failed" and "box edge" in bad["error"]
    assert bad["stokes_number"] == pytest.approx(0.01)  # derived from the configuration
    assert "eta_r" not in bad and "flow" not in bad


def test_tables_round_trip(sweep_dir, tmp_path):
    root, _ = sweep_dir
    rows = collect(root)
    csv_path, pq_path = write_tables(rows, tmp_path)
    cols = table_columns(rows)
    assert cols[:4] == ["case", "sweep", "status", "error"]
    back = read_results_csv(csv_path)
    assert len(back) == 3
    for r, b in zip(rows, back):
        for c in cols:
            v = r.get(c)
            if isinstance(v, float) and math.isinf(v):
                assert math.isinf(b[c])
            else:
                assert b[c] == v, c
    import pyarrow.parquet as pq

    table = pq.read_table(pq_path)
    assert table.column_names == cols
    assert table.schema.field("eta_r").type == "double" and table.schema.field("case").type == "string"
    got = table.to_pylist()
    assert got[0]["eta_r"] == rows[0]["eta_r"] and got[2]["eta_r"] is None
    assert got[2]["error"] == rows[2]["error"]


def test_missing_pyarrow_still_writes_the_csv_and_says_how_to_install(sweep_dir, tmp_path, monkeypatch, capsys):
    root, _ = sweep_dir
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(ParquetUnavailable, match=r"pip install 'rheodem\[sweep\]'"):
        write_tables(collect(root), tmp_path)
    assert (tmp_path / "results.csv").is_file() and not (tmp_path / "results.parquet").exists()
    (root / "results.parquet").unlink(missing_ok=True)
    assert main(["collect", str(root), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "pyarrow is not installed" in err and "pip install" in err


def test_analysis_is_cached_and_refreshed_when_the_run_changes(sweep_dir, monkeypatch):
    root, cases = sweep_dir
    collect(root)  # fills the caches
    d = root / "cases" / cases[0].hash
    assert (d / "analysis.json").is_file()

    def boom(*a, **k):
        raise RuntimeError("analysis called")

    monkeypatch.setattr("rheodem.analysis.summary.analyze_run", boom)
    rows = collect(root)
    assert "analysis_error" not in rows[0] and rows[0]["eta_r"] is not None  # from the cache
    st = (d / "stress.csv").stat()
    os.utime(d / "stress.csv", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    rows = collect(root)
    assert rows[0]["analysis_error"] == "RuntimeError: analysis called"  # stale cache: recomputed
    assert rows[1]["eta_star"] is not None  # the other case's cache is still valid


def test_collect_of_a_non_sweep_directory(tmp_path, capsys):
    assert main(["collect", str(tmp_path)]) == 1
    assert "no 'cases' folder" in capsys.readouterr().err


def test_only_the_cases_of_the_last_run_are_collected(sweep_dir, tmp_path):
    """A case directory left by an earlier expansion (another hash) is not part of the
    sweep as last run (sweep.json) and must not be mixed into its table."""
    import shutil

    root, cases = sweep_dir
    copy = tmp_path / "sw"
    shutil.copytree(root, copy)
    listed = [{"hash": c.hash, "index": k} for k, c in enumerate(cases[:2])]
    (copy / "sweep.json").write_text(json.dumps({"sweep": "sw", "cases": listed}))
    rows = collect(copy)
    assert [r["case"] for r in rows] == [c.hash for c in cases[:2]]
    (copy / "sweep.json").unlink()  # without a record of the last run: every case directory
    assert len(collect(copy)) == len(cases)
