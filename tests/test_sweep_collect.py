"""Collection: one row per case with parameters, groups and the analyze --json fields; CSV and parquet;
the per-cycle table of the oscillatory cases (fabricated long logs, no engine run)."""

from __future__ import annotations

import json
import math
import os
import sys
import tomllib

import numpy as np
import pytest
from cycle_helpers import (TORN_REST, os_config, os_transient_stress, ss_config, ss_stress, write_case,
                           write_sweep_json)
from sweep_helpers import TINY_OS, TINY_SS

from rheodem.analysis.cycles import CycleViscosity, read_stress_columns
from rheodem.analysis.rheology import OscillatoryShearRheology
from rheodem.analysis.summary import analyze_run
from rheodem.cli import main
from rheodem.sweep.collect import (CYCLE_VALUE_COLUMNS, CycleTable, ParquetUnavailable, case_cycles, collect,
                                   collect_tables, read_cycle_table, read_results_csv, table_columns,
                                   write_cycle_tables, write_tables)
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


# ------------------------------------------------------------------ the per-cycle table


@pytest.fixture()
def cycle_sweep(tmp_path):
    """Fabricated OS cases (steady-stopped, capped, interrupted with a torn last line, failed,
    adhesive without stop record) and an SS case; the hashes look like numbers on purpose."""
    root = tmp_path / "cyc"
    spc = 40
    specs = [  # hash, status, stop, n_cycles, sr, hamaker, g0
        ("120e45678901", "finished", {"reason": "steady", "cycle": 25}, 25, 0.1, None, 0.1),
        ("220e45678902", "finished", {"reason": "cap", "cycle": 40}, 40, 10.0, None, 0.05),
        ("320e45678903", "running", None, 17, 1.0, None, 0.1),
        ("420e45678904", "failed", None, 12, 1.0, None, 0.1),
        ("520e45678905", "finished", None, 30, 1.0, 3e-4, 0.1),
    ]
    made = {}
    for k, (h, status, stop, ncyc, sr, ham, g0) in enumerate(specs):
        cfg = os_config(g0=g0, cycles=ncyc, sr_repl=sr, hamaker=ham, samples_per_cycle=spc)
        stress = os_transient_stress(g0, 0.1, ncyc, eta_inf=5.0 * sr**0.1, delta=1.0, tau=8.0, samples_per_cycle=spc,
                                     noise=0.01, rng=np.random.default_rng(k))
        params = {"repulsion.sr": sr, "flow.strain_amplitude": g0}
        if ham is not None:
            params["attraction.hamaker"] = ham
        write_case(root, h, k, params, cfg, stress, status=status, stop=stop, checkpoint=status == "running",
                   torn_tail=status == "running")
        made[h] = (cfg, stress, ncyc)
    cfg = ss_config()
    write_case(root, "f00000000000", len(specs), {"repulsion.sr": 1.0}, cfg, ss_stress(0.01, 2.0, 6.0),
               stop={"reason": "end", "cycle": None})
    write_sweep_json(root, [s[0] for s in specs] + ["f00000000000"])
    return root, made


def test_cycle_table_rows_values_and_results_fields(cycle_sweep):
    root, made = cycle_sweep
    rows, table = collect_tables(root)
    by = {r["case"]: r for r in rows}
    assert [r["status"] for r in rows] == ["finished", "finished", "incomplete", "failed", "finished", "finished"]
    # results rows: cycles in the log and the engine's stop record
    assert by["120e45678901"]["n_cycles_run"] == 25 and by["120e45678901"]["stop_reason"] == "steady"
    assert by["120e45678901"]["stop_cycle"] == 25
    assert by["220e45678902"]["stop_reason"] == "cap" and by["220e45678902"]["n_cycles_run"] == 40
    assert by["320e45678903"]["n_cycles_run"] == 17 and by["320e45678903"]["stop_reason"] is None
    assert by["420e45678904"]["n_cycles_run"] is None  # failed: not tabulated
    assert by["520e45678905"]["stop_reason"] is None and by["520e45678905"]["n_cycles_run"] == 30
    assert by["f00000000000"]["n_cycles_run"] is None and by["f00000000000"]["stop_reason"] == "end"
    # one row per (case, cycle) of the finished and incomplete OS cases, in sweep order
    assert table.cases() == ["120e45678901", "220e45678902", "320e45678903", "520e45678905"]
    assert len(table) == 25 + 40 + 17 + 30
    assert table.names[:3] == ["case", "sweep", "status"] and table.names[-len(CYCLE_VALUE_COLUMNS):] == list(
        CYCLE_VALUE_COLUMNS)
    groups = table.by_case()
    for h, idx in groups.items():
        cfg, stress, ncyc = made[h]
        g0 = cfg["flow"]["strain_amplitude"]
        const = table.case_constants(idx)
        assert const["kind"] == ("adhesive" if h == "520e45678905" else "repulsive")
        assert const["flow"] == "oscillatory" and const["size_ratio"] == 1.4 and const["angular_frequency"] == 0.1
        assert const["strain_amplitude"] == g0 and const["repulsion.sr"] == cfg["repulsion"]["sr"]
        assert const["sr_repl"] == pytest.approx(cfg["repulsion"]["sr"])
        assert const["status"] == by[h]["status"]
        n = table["n"][idx]
        assert n.dtype == np.int64 and list(n) == list(range(1, ncyc + 1))
        assert np.allclose(table["gamma_tot"][idx], 4 * g0 * n)
        # the same numbers as the analysis of the run (OscillatoryShearRheology)
        ref = OscillatoryShearRheology(g0, 0.1).compute(stress)
        assert np.allclose(table["eta_prime"][idx], ref.eta_prime, rtol=1e-12, atol=1e-12)
        assert np.allclose(table["eta_double_prime"][idx], ref.eta_double_prime, rtol=1e-12, atol=1e-12)
        assert np.allclose(table["eta_star"][idx], ref.eta_star, rtol=1e-12)
        parts = sum(table[f"eta_prime_{c}"][idx] for c in ("stokes", "lubrication", "contact", "repulsion",
                                                             "attraction"))
        assert np.allclose(parts, table["eta_prime"][idx], rtol=1e-12)
        # a known signal: eta'_k = eta_inf + exp(-k/8) within the sampling error (40 samples per cycle)
        eta_inf = 5.0 * cfg["repulsion"]["sr"] ** 0.1
        assert np.allclose(table["eta_prime"][idx], eta_inf + np.exp(-n / 8.0), atol=0.03)
        assert np.allclose(table["eta_prime_contact"][idx] / table["eta_prime"][idx], 0.17, atol=0.01)
    # measured sr_attr of the finished adhesive case is carried (None here: no trajectory)
    assert table.case_constants(groups["520e45678905"])["sr_attr"] == by["520e45678905"].get("sr_attr")


def test_torn_last_line_is_ignored(cycle_sweep):
    root, made = cycle_sweep
    path = root / "cases" / "320e45678903" / "stress.csv"
    assert not path.read_text().endswith("\n")
    for engine in ("pyarrow", "numpy"):
        cols = read_stress_columns(path, engine=engine)
        assert cols["t"].size == 17 * 40 + 1
        assert np.array_equal(cols["sxy"], made["320e45678903"][1]["sxy"])
    assert read_stress_columns(path, ["nope"]) == {}


def test_cycles_are_cached_and_recomputed_when_the_log_changes(cycle_sweep, monkeypatch):
    root, _ = cycle_sweep
    collect_tables(root)  # fills the caches
    d = root / "cases" / "320e45678903"
    assert (d / "cycles.npz").is_file()

    def boom(*a, **k):
        raise RuntimeError("stress.csv read")

    monkeypatch.setattr("rheodem.analysis.cycles.read_stress_columns", boom)
    rows, table = collect_tables(root)
    assert all("cycles_error" not in r for r in rows) and len(table) == 112
    # the run goes on: its last row completed -> that case only is recomputed
    with (d / "stress.csv").open("a") as fh:
        fh.write(TORN_REST)
    rows, table = collect_tables(root)
    bad = [r["case"] for r in rows if r.get("cycles_error")]
    assert bad == ["320e45678903"] and "stress.csv read" in rows[2]["cycles_error"]
    monkeypatch.undo()
    rows, table = collect_tables(root, refresh=True)
    assert all("cycles_error" not in r for r in rows)


def test_a_growing_log_gains_cycles(tmp_path):
    cfg = os_config(cycles=20, samples_per_cycle=20)
    full = os_transient_stress(0.1, 0.1, 20, samples_per_cycle=20)
    part = {k: v[: 7 * 20 + 11] for k, v in full.items()}  # 7 whole cycles and a half
    d = write_case(tmp_path, "abc", 0, {}, cfg, part, status="running", checkpoint=True)
    assert case_cycles(d, 0.1, 0.1)["n"].tolist() == list(range(1, 8))
    write_case(tmp_path, "abc", 0, {}, cfg, full, status="running", checkpoint=True)
    got = case_cycles(d, 0.1, 0.1)
    assert got["n"].size == 20
    ref = CycleViscosity(0.1, 0.1).compute(full)
    assert np.array_equal(got["eta_prime"], ref.eta_prime)
    # no whole cycle yet: zero cycles, not an error
    write_case(tmp_path, "abc", 0, {}, cfg, {k: v[:5] for k, v in full.items()}, status="running", checkpoint=True)
    assert case_cycles(d, 0.1, 0.1)["n"].size == 0


def test_cycle_tables_round_trip(cycle_sweep, tmp_path):
    root, _ = cycle_sweep
    _, table = collect_tables(root)
    csv_path, pq_path = write_cycle_tables(table, tmp_path)
    for back in (read_cycle_table(csv_path), read_cycle_table(pq_path)):
        assert back.names == table.names and len(back) == len(table)
        assert back.cases() == table.cases()  # hashes such as 120e45678901 stay text
        for c in table.names:
            a, b = table[c], back[c]
            if a.dtype.kind == "f":
                assert np.array_equal(a, np.asarray(b, float), equal_nan=True), c
            else:
                assert [None if v is None else v for v in a.tolist()] == b.tolist(), c
    header = csv_path.read_text().splitlines()[0]
    assert header.replace('"', "").split(",") == table.names


def test_cycle_tables_without_pyarrow(cycle_sweep, tmp_path, monkeypatch):
    root, _ = cycle_sweep
    _, table = collect_tables(root)
    for mod in ("pyarrow", "pyarrow.csv", "pyarrow.parquet"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(ParquetUnavailable, match="pip install"):
        write_cycle_tables(table, tmp_path)
    assert not (tmp_path / "cycles.parquet").exists()
    back = read_cycle_table(tmp_path / "cycles.csv")  # csv-module reader
    assert back.cases() == table.cases() and np.array_equal(back["n"], table["n"])
    assert np.allclose(back["eta_star"], table["eta_star"], rtol=0, atol=0)
    assert back["sr_attr"].dtype.kind == "f" and np.isnan(back["sr_attr"]).all()
    # the numpy fallback of the stress reader gives the same cycles
    d = root / "cases" / "120e45678901"
    (d / "cycles.npz").unlink()
    got = case_cycles(d, 0.1, 0.1)
    assert np.array_equal(got["eta_prime"], table["eta_prime"][table.by_case()["120e45678901"]])


def test_collect_command_writes_the_cycle_tables(cycle_sweep, capsys):
    root, _ = cycle_sweep
    assert main(["collect", str(root), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "cycles.csv" in out and "112 rows: 4 oscillatory cases" in out
    assert (root / "cycles.csv").is_file() and (root / "cycles.parquet").is_file()
    back = read_results_csv(root / "results.csv")
    assert [r["stop_reason"] for r in back][:2] == ["steady", "cap"] and back[0]["n_cycles_run"] == 25
    assert isinstance(read_cycle_table(root / "cycles.csv"), CycleTable)
    (root / "cycles.csv").unlink()
    assert main(["collect", str(root), "--quiet", "--no-cycles"]) == 0
    assert not (root / "cycles.csv").exists()


def test_stop_records_as_the_engine_writes_them(tmp_path):
    """The engine stores the cycle reached as t omega / 2 pi (a float) and adds step, t, window."""
    cfg = os_config(cycles=12, samples_per_cycle=20)
    stop = {"reason": "steady", "step": 1234, "t": 753.98, "cycle": 11.999999999999998, "until_steady": True,
            "window": 10}
    write_case(tmp_path, "a1", 0, {}, cfg, os_transient_stress(0.1, 0.1, 12, samples_per_cycle=20), stop=stop)
    write_case(tmp_path, "a2", 1, {}, cfg, os_transient_stress(0.1, 0.1, 12, samples_per_cycle=20),
               status="running", stop={"reason": "signal", "signal": "SIGTERM", "cycle": 7.25}, checkpoint=True)
    write_case(tmp_path, "a3", 2, {}, ss_config(), ss_stress(0.01, 2.0, 6.0), stop={"reason": "cap", "strain": 2.0})
    rows = collect(tmp_path)
    assert (rows[0]["stop_reason"], rows[0]["stop_cycle"]) == ("steady", 12)
    assert isinstance(rows[0]["stop_cycle"], int)
    assert (rows[1]["stop_reason"], rows[1]["stop_cycle"], rows[1]["status"]) == ("signal", 7.25, "incomplete")
    assert (rows[2]["stop_reason"], rows[2]["stop_strain"], rows[2]["stop_cycle"]) == ("cap", 2, None)


def test_a_subset_file_run_into_the_directory_does_not_hide_the_full_files_cases(tmp_path):
    """sweep.json keeps every sweep file's cases as that file was last run here: collect takes the
    union, so a subset file (a few cases re-run or added) hides nothing, while a case that the
    same file no longer expands to (an earlier expansion) is still left out."""
    from sweep_helpers import write_sweep

    from rheodem.sweep.execute import run_sweep
    from rheodem.sweep.spec import load_sweep

    full = load_sweep(write_sweep(tmp_path, grid='"flow.shear_rate" = [0.01, 0.02, 0.03]', name="full"))
    sweep_dir = tmp_path / "sw"
    for case in full.cases:  # run here, so that the sweeps below only skip (no cluster)
        run_case(str(prepare_case(sweep_dir, case, full)), case.config)
    assert run_sweep(full, sweep_dir, quiet=True).count(action="skipped") == 3
    subset = load_sweep(write_sweep(tmp_path, grid='"flow.shear_rate" = [0.02]', name="subset"))
    assert [c.hash for c in subset.cases] == [full.cases[1].hash]  # the same case identity
    assert run_sweep(subset, sweep_dir, quiet=True).count(action="skipped") == 1
    status = json.loads((sweep_dir / "sweep.json").read_text())
    assert [c["hash"] for c in status["cases"]] == [full.cases[1].hash]  # the last run: the subset
    assert sorted(r["case"] for r in collect(sweep_dir)) == sorted(c.hash for c in full.cases)
    # the full file shrinks: its dropped cases leave the table, the subset's case stays
    shrunk = load_sweep(write_sweep(tmp_path, grid='"flow.shear_rate" = [0.01]', name="full"))
    run_sweep(shrunk, sweep_dir, quiet=True)
    assert sorted(r["case"] for r in collect(sweep_dir)) == sorted(c.hash for c in full.cases[:2])
    # a sweep.json from before the record (no "files"): its own cases are kept as that file's
    doc = json.loads((sweep_dir / "sweep.json").read_text())
    legacy = {k: v for k, v in doc.items() if k != "files"}
    legacy["cases"] = [{"hash": full.cases[2].hash}]
    (sweep_dir / "sweep.json").write_text(json.dumps(legacy))
    run_sweep(subset, sweep_dir, quiet=True)
    assert sorted(r["case"] for r in collect(sweep_dir)) == sorted(c.hash for c in full.cases[1:])
