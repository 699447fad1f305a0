"""Case execution without a cluster: skip, resume, failure records, retry; progress and ETA."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from sweep_helpers import write_sweep

from rheodem.simulation import Simulation
from rheodem.sweep.execute import (OUTCOME_FILE, SweepProgress, case_directory, inspect_case, prepare_case,
                                   run_case)
from rheodem.sweep.spec import SweepError, load_sweep


def _stress(d):
    return np.loadtxt(d / "stress.csv", delimiter=",", skiprows=1)


@pytest.fixture()
def spec(tmp_path):
    # case 0 and 1 run, case 2 fails in the engine (box too small for 10 spheres)
    return load_sweep(write_sweep(tmp_path, zip_='"system.n_particles" = [40, 41, 10]'))


def test_fresh_case_runs_and_a_rerun_skips_it(tmp_path, spec):
    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    assert d == case_directory(tmp_path / "sw", case.hash)
    doc = json.loads((d / "case.json").read_text())
    assert doc["params"] == {"system.n_particles": 40} and doc["hash"] == case.hash
    assert inspect_case(d, case.config) == "new"
    out = run_case(str(d), case.config)
    assert out["status"] == "finished" and out["action"] == "started" and out["error"] is None
    assert out["compute_seconds"] > 0
    assert json.loads((d / "run.json").read_text())["status"] == "finished"
    assert json.loads((d / OUTCOME_FILE).read_text())["status"] == "finished"
    mtime = (d / "stress.csv").stat().st_mtime_ns
    again = run_case(str(d), case.config)
    assert again["action"] == "skipped" and again["status"] == "finished"
    assert (d / "stress.csv").stat().st_mtime_ns == mtime  # not run again


def test_interrupted_case_resumes_from_its_checkpoint(tmp_path, spec):
    case = spec.cases[1]
    ref = tmp_path / "ref"
    Simulation(case.config, ref, quiet=True).run()
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=700)  # as if the worker had been killed
    assert inspect_case(d, case.config) == "resume"
    out = run_case(str(d), case.config)
    assert out["action"] == "resumed" and out["status"] == "finished"
    np.testing.assert_allclose(_stress(d), _stress(ref), rtol=0, atol=0)


def test_failed_case_is_recorded_kept_and_retried_on_request(tmp_path, spec):
    case = spec.cases[2]
    d = prepare_case(tmp_path / "sw", case, spec)
    out = run_case(str(d), case.config)
    assert out["status"] == "failed" and "box edge" in out["error"]
    rec = json.loads((d / OUTCOME_FILE).read_text())
    assert rec["status"] == "failed" and "box edge" in rec["error"] and "Traceback" in rec["traceback"]
    assert inspect_case(d, case.config) == "failed"
    kept = run_case(str(d), case.config)
    assert kept["action"] == "kept" and "box edge" in kept["error"]
    retried = run_case(str(d), case.config, retry_failed=True)
    assert retried["action"] == "restarted" and retried["status"] == "failed"


def test_engine_failure_mid_run_is_recorded(tmp_path, spec):
    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=500)
    (d / "checkpoint.npz").write_bytes(b"not a checkpoint")  # a corrupt checkpoint: resume must fail
    out = run_case(str(d), case.config)
    assert out["action"] == "resumed" and out["status"] == "failed" and out["error"]
    assert json.loads((d / OUTCOME_FILE).read_text())["status"] == "failed"
    assert inspect_case(d, case.config) == "failed"  # kept as failed on the next sweep
    assert run_case(str(d), case.config)["action"] == "kept"


def test_lost_worker_is_resumed_not_kept(tmp_path, spec):
    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=500)
    (d / OUTCOME_FILE).write_text(json.dumps({"status": "failed", "action": "lost", "error": "KilledWorker"}))
    assert inspect_case(d, case.config) == "resume"
    assert run_case(str(d), case.config)["action"] == "resumed"


def test_a_different_configuration_is_never_mixed_in(tmp_path, spec):
    a, b = spec.cases[0], spec.cases[1]
    d = prepare_case(tmp_path / "sw", a, spec)
    run_case(str(d), a.config)
    before = (d / "stress.csv").read_bytes()
    out = run_case(str(d), b.config)  # b's config pointed at a's directory
    assert out["status"] == "failed" and "different configuration" in out["error"]
    assert (d / "stress.csv").read_bytes() == before
    with pytest.raises(SweepError, match="different configuration"):
        (d.parent / b.hash).mkdir()
        (d.parent / b.hash / "case.json").write_text((d / "case.json").read_text())
        prepare_case(tmp_path / "sw", b, spec)


def test_progress_line_and_eta():
    buf = io.StringIO()
    p = SweepProgress(10, skipped=2, stream=buf, interval=0.0)
    assert p.eta(30.0, 3, 5) == pytest.approx(50.0)
    assert p.eta(5.0, 0, 5) is None
    line = p.update(4, 2, 1, 50.0, force=True)
    assert line == "cases 4/10 done (2 from before) | 2 running | 1 failed | ETA 0:00:50"
    assert buf.getvalue().strip() == line
    p.update(4, 2, 1, 40.0)  # same counts, not a terminal: no new line
    assert buf.getvalue().count("\n") == 1
    quiet = io.StringIO()
    SweepProgress(3, stream=quiet, quiet=True).update(1, 1, 0, None, force=True)
    assert quiet.getvalue() == ""
