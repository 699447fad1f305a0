"""Sweeps on dask.distributed: a local cluster end to end, and an existing scheduler in another process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from sweep_helpers import write_sweep

pytest.importorskip("distributed")

from rheodem.cli import main  # noqa: E402
from rheodem.sweep.collect import read_results_csv  # noqa: E402
from rheodem.sweep.execute import run_sweep  # noqa: E402
from rheodem.sweep.spec import load_sweep  # noqa: E402

SCHEDULER_SCRIPT = """
import sys
from distributed import LocalCluster
cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0",
                       protocol="tcp://", host="127.0.0.1", scheduler_port=0)
print(cluster.scheduler_address, flush=True)
sys.stdin.read()   # serve until the test closes our stdin
cluster.close()
"""


def test_three_case_sweep_on_a_local_cluster(tmp_path, capsys):
    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2, 3]', extra_base="\n[repulsion]\nsr = 0.5\n")
    spec = load_sweep(path)
    lines: list[str] = []
    res = run_sweep(spec, workers=2, quiet=True, refresh=0.2, on_update=lines.append)
    assert res.ok and res.n_workers == 2 and len(res.outcomes) == 3
    assert res.count(action="started") == 3
    assert lines[-1].startswith("cases 3/3 done | 0 running | 0 failed")
    sweep_dir = spec.default_dir()
    status = json.loads((sweep_dir / "sweep.json").read_text())
    assert status["counts"]["finished"] == 3 and status["finished"] is not None
    pids = set()
    for case in spec.cases:
        d = sweep_dir / "cases" / case.hash
        assert json.loads((d / "run.json").read_text())["status"] == "finished"
        out = json.loads((d / "outcome.json").read_text())
        assert out["numba_threads"] == "1"
        pids.add(out["pid"])
    assert os.getpid() not in pids and 1 <= len(pids) <= 2  # ran in the worker processes

    # a second run skips everything without starting a cluster
    t0 = time.perf_counter()
    assert main(["sweep", str(path), "--quiet"]) == 0
    assert time.perf_counter() - t0 < 5.0
    out = capsys.readouterr().out
    assert "3/3 finished (3 skipped, 0 resumed), 0 failed" in out and "on 0 workers" in out

    assert main(["collect", str(sweep_dir), "--quiet"]) == 0
    rows = read_results_csv(sweep_dir / "results.csv")
    assert [r["system.seed"] for r in rows] == [1, 2, 3]
    assert all(r["status"] == "finished" and r["eta_r"] > 1 and r["sr_repl"] == pytest.approx(0.5)
               for r in rows)
    assert all(r["sr_attr"] is None for r in rows)  # purely repulsive: not applicable
    assert (sweep_dir / "results.parquet").stat().st_size > 0
    # the figures read sweep directories too (all three cases share one Sr: no fit, points only)
    assert main(["figure", "viscosity", str(sweep_dir)]) == 0
    assert (sweep_dir / "figures" / "viscosity.png").read_bytes().startswith(b"\x89PNG")


@pytest.fixture()
def external_scheduler():
    proc = subprocess.Popen([sys.executable, "-c", SCHEDULER_SCRIPT], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    try:
        address = proc.stdout.readline().strip()
        assert address.startswith("tcp://"), address
        yield address, proc.pid
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_scheduler_address_path_and_a_failed_case(tmp_path, external_scheduler, capsys):
    address, pid = external_scheduler
    # the second case fails in the engine (10 spheres: box too small); the first must still finish
    path = write_sweep(tmp_path, zip_='"system.n_particles" = [40, 10]')
    code = main(["sweep", str(path), "--scheduler", address, "--workers", "1", "--quiet"])
    assert code == 1
    out = capsys.readouterr().out
    assert "1/2 finished" in out and "1 failed" in out and "box edge" in out
    spec = load_sweep(path)
    sweep_dir = spec.default_dir()
    ok, bad = (json.loads((sweep_dir / "cases" / c.hash / "outcome.json").read_text()) for c in spec.cases)
    assert ok["status"] == "finished" and ok["pid"] == pid  # ran in the scheduler's process
    assert bad["status"] == "failed" and "box edge" in bad["error"]
    status = json.loads((sweep_dir / "sweep.json").read_text())
    assert status["scheduler"] == address
    assert [c["status"] for c in status["cases"]] == ["finished", "failed"]
    assert "box edge" in status["cases"][1]["error"]

    assert main(["collect", str(sweep_dir), "--quiet"]) == 0
    rows = {r["system.n_particles"]: r for r in read_results_csv(sweep_dir / "results.csv")}
    assert rows[40]["status"] == "finished" and rows[40]["eta_r"] > 1
    failed = rows[10]
    assert failed["status"] == "failed" and "box edge" in failed["error"]
    assert failed["case"] == spec.cases[1].hash
    assert failed["stokes_number"] == pytest.approx(0.01)  # derived groups even without a run
    assert failed["eta_r"] is None and failed["flow"] is None

    # kept as failed on a re-run (no work), then retried on request
    assert main(["sweep", str(path), "--scheduler", address, "--quiet"]) == 1
    assert "1 skipped" in capsys.readouterr().out
    assert main(["sweep", str(path), "--scheduler", address, "--quiet", "--retry-failed"]) == 1
    bad2 = json.loads((sweep_dir / "cases" / spec.cases[1].hash / "outcome.json").read_text())
    assert bad2["action"] == "restarted"
