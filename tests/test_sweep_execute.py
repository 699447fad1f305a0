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
    for name in ("checkpoint.npz", "checkpoint.prev.npz"):  # every generation corrupt: resume must fail
        (d / name).write_bytes(b"not a checkpoint")
    out = run_case(str(d), case.config)
    assert out["action"] == "resumed" and out["status"] == "failed" and out["error"]
    assert "checkpoint.npz" in out["error"] and "checkpoint.prev.npz" in out["error"]
    assert json.loads((d / OUTCOME_FILE).read_text())["status"] == "failed"
    assert inspect_case(d, case.config) == "failed"  # kept as failed on the next sweep
    assert run_case(str(d), case.config)["action"] == "kept"


def test_a_corrupt_newest_checkpoint_resumes_from_the_previous_one(tmp_path, spec):
    case = spec.cases[0]
    ref = tmp_path / "ref"
    Simulation(case.config, ref, quiet=True).run()
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=500)
    (d / "checkpoint.npz").write_bytes(b"not a checkpoint")
    out = run_case(str(d), case.config)
    assert out["action"] == "resumed" and out["status"] == "finished", out.get("error")
    assert out["resumed_from"]["file"] == "checkpoint.prev.npz"
    np.testing.assert_array_equal(_stress(d), _stress(ref))  # the same numbers from the older generation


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


# ---------------------------------------------------------------------- locks, stops, output failures
HOLDER = """
import sys
from rheodem.storage.runlock import RunLock
lock = RunLock(sys.argv[1], owner="another sweep").acquire()
print("held", flush=True)
sys.stdin.read()
lock.release()
"""


def _holder(d):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(d)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_case_held_by_a_live_process_is_not_touched(tmp_path, spec):
    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    proc = _holder(d)
    try:
        assert inspect_case(d, case.config, check_lock=True) == "running"
        assert inspect_case(d, case.config) == "new"  # without the lock check: as before
        out = run_case(str(d), case.config, lock_wait=0.5)
        assert out["status"] == "busy" and out["action"] == "deferred"
        assert f"pid {proc.pid}" in out["error"] and "another sweep" in out["error"]
        assert sorted(p.name for p in d.iterdir()) == ["case.json", "run.lock"]  # nothing written
    finally:
        proc.stdin.close()
        proc.wait(timeout=20)
    out = run_case(str(d), case.config)
    assert out["status"] == "finished" and out["action"] == "started" and "lock_takeover" not in out
    assert not (d / "run.lock").exists()


def test_the_lock_of_a_killed_worker_is_taken_over_and_recorded(tmp_path, spec):
    import os
    import signal

    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=700)
    proc = _holder(d)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with pytest.warns(UserWarning, match="took over the stale lock"):
        out = run_case(str(d), case.config)
    assert out["status"] == "finished" and out["action"] == "resumed"
    assert f"pid {proc.pid}" in out["lock_takeover"] and "no longer exists" in out["lock_takeover"]
    assert out["resumed_from"]["step"] == 700


def test_a_disk_full_failure_is_resumed_not_kept(tmp_path, spec, monkeypatch):
    import errno

    import rheodem.simulation as simmod
    from rheodem.storage.safeio import OutputError

    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=600)
    real = simmod.Simulation.run

    def full(self, *a, **k):
        raise OutputError(d / "stress.csv", "no space left on the device", errno.ENOSPC)

    monkeypatch.setattr(simmod.Simulation, "run", full)
    out = run_case(str(d), case.config)
    assert out["status"] == "failed" and out["resumable"] and "stress.csv: no space left" in out["error"]
    assert inspect_case(d, case.config) == "resume"  # not "failed": the checkpoint is intact
    monkeypatch.setattr(simmod.Simulation, "run", real)
    again = run_case(str(d), case.config)
    assert again["action"] == "resumed" and again["status"] == "finished"
    assert again["previous"][-1]["status"] == "failed"  # the history of attempts is kept


class _FakePlugin:
    def __init__(self):
        from rheodem.storage.interrupt import StopSignals

        self.stop = StopSignals(install=False)
        self.calls = []

    def case_started(self, cooperative):
        self.calls.append(("started", cooperative))

    def case_finished(self, cooperative):
        self.calls.append(("finished", cooperative))


def test_the_worker_stop_flag_reaches_an_engine_that_accepts_it(tmp_path, spec, monkeypatch):
    """Against an engine with ``run(resume, stop)`` (as the new driver has): stop polled, interrupted recorded."""
    import rheodem.simulation as simmod
    import rheodem.sweep.execute as ex

    plugin = _FakePlugin()
    monkeypatch.setattr(ex, "_stop_plugin", lambda: plugin)
    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    Simulation(case.config, d, quiet=True).run(stop_at_step=500)
    seen = {}

    def run(self, resume=False, stop=None):
        seen["resume"], seen["stop"] = resume, stop
        plugin.stop.request("SIGTERM")  # a signal arrives during the run
        assert stop() == "SIGTERM"
        meta = json.loads((d / "run.json").read_text())
        meta["status"] = "interrupted"
        (d / "run.json").write_text(json.dumps(meta))

    monkeypatch.setattr(simmod.Simulation, "run", run)
    out = run_case(str(d), case.config)
    assert seen["resume"] is True and seen["stop"] is plugin.stop
    assert plugin.calls == [("started", True), ("finished", True)]
    assert out["status"] == "interrupted" and out["stop_reason"] == "SIGTERM" and out["action"] == "resumed"
    assert inspect_case(d, case.config) == "resume"
    # once the worker is stopping, a newly arriving case is not even started
    later = run_case(str(d), case.config)
    assert later["action"] == "deferred" and later["status"] == "interrupted" and "stopping" in later["error"]


def test_without_stop_in_the_engine_nothing_is_passed(tmp_path, spec, monkeypatch):
    import rheodem.sweep.execute as ex

    plugin = _FakePlugin()
    monkeypatch.setattr(ex, "_stop_plugin", lambda: plugin)
    monkeypatch.setattr(ex, "_engine_accepts", lambda name: False)
    case = spec.cases[0]
    d = prepare_case(tmp_path / "sw", case, spec)
    out = run_case(str(d), case.config)
    assert out["status"] == "finished" and plugin.calls == [("started", False), ("finished", False)]
