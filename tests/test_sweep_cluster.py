"""Sweeps on dask.distributed: a local cluster end to end, an existing scheduler in another process,
and workers killed mid-case (SIGTERM, SIGKILL)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import sweep_helpers
from sweep_helpers import FAULT_SS, stoppable_task, write_sweep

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


# ---------------------------------------------------------------------- workers killed mid-case
def _wait(predicate, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _gone(pid: int) -> bool:
    from rheodem.storage.runlock import _proc_stat

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    st = _proc_stat(pid)
    return st is not None and st[0] in ("Z", "X")


def _suspicious(client) -> dict:
    return client.run_on_scheduler(lambda dask_scheduler: {str(k): ts.suspicious
                                                           for k, ts in dask_scheduler.tasks.items()})


@pytest.fixture()
def cluster_client():
    import cloudpickle
    from distributed import Client

    from rheodem.sweep.execute import start_local_cluster
    from rheodem.sweep.worker_signals import CaseStopPlugin

    cloudpickle.register_pickle_by_value(sweep_helpers)  # the workers cannot import the tests
    with start_local_cluster(2) as cluster, Client(cluster) as client:
        client.register_plugin(CaseStopPlugin(grace=20.0))
        yield client
    cloudpickle.unregister_pickle_by_value(sweep_helpers)


def _start_two(client, marker: Path, cooperative: bool):
    futs = [client.submit(stoppable_task, str(marker), 5.0, cooperative, key=f"task-{i}", pure=False)
            for i in range(2)]
    started = _wait(lambda: sorted(marker.glob("started-*")) if len(list(marker.glob("started-*"))) == 2 else None,
                    30, "both tasks to start")
    return futs, [int(p.name.split("-")[1]) for p in started]


def test_sigterm_stops_a_cooperative_task_and_the_worker_retires_cleanly(tmp_path, cluster_client):
    client = cluster_client
    futs, (victim, other) = _start_two(client, tmp_path, cooperative=True)
    os.kill(victim, signal.SIGTERM)
    stopped = _wait(lambda: (tmp_path / f"stopped-{victim}").exists(), 5, "the task to stop")
    assert stopped and (tmp_path / f"stopped-{victim}").read_text() == "SIGTERM"
    _wait(lambda: _gone(victim), 30, "the worker process to exit")
    results = client.gather(futs)
    assert [r[0] for r in results] == ["done", "done"]  # the stopped one ran again elsewhere
    assert victim not in {r[1] for r in results}
    assert not (tmp_path / f"stopped-{other}").exists()
    assert set(_suspicious(client).values()) == {0}  # retired, not lost: no failure counted
    client.wait_for_workers(2, timeout=30)  # the nanny started a fresh worker process


def test_sigterm_with_a_task_that_cannot_stop_ends_the_worker_at_once(tmp_path, cluster_client):
    client = cluster_client
    futs, (victim, _) = _start_two(client, tmp_path, cooperative=False)
    t0 = time.monotonic()
    os.kill(victim, signal.SIGTERM)
    _wait(lambda: _gone(victim), 5, "the worker process to die")
    assert time.monotonic() - t0 < 2.0
    assert not list(tmp_path.glob("stopped-*"))
    assert [r[0] for r in client.gather(futs)] == ["done", "done"]
    assert sorted(_suspicious(client).values()) == [0, 1]  # as without the plugin: the task counts one failure


def _running_cases(sweep_dir: Path, pids: set[int]) -> dict[int, tuple[str, int]]:
    """worker pid -> (case hash, checkpoint step) for cases running in those workers past a checkpoint."""
    from rheodem.storage.checkpoint import CheckpointStore
    from rheodem.storage.runlock import lock_status

    out = {}
    cases = sweep_dir / "cases"
    if not cases.exists():
        return out
    for d in cases.iterdir():
        st = lock_status(d)
        if not (st.running and st.pid in pids):
            continue
        try:
            if json.loads((d / "run.json").read_text()).get("status") == "finished":
                continue
        except (OSError, ValueError):
            continue
        info = CheckpointStore(d).peek()
        if info is not None and info.step:
            out[st.pid] = (d.name, info.step)
    return out


def test_sweep_survives_sigterm_and_sigkill_of_workers(tmp_path):
    """Six cases on two workers; mid-case, one worker gets SIGTERM and the other SIGKILL.

    Every case must finish, the two hit cases resumed from their checkpoints (not started
    again), and collect must give the same table as a fault-free sweep (and the runs the
    same numbers). With an engine whose ``Simulation.run`` accepts ``stop`` (the driver
    being rewritten), the SIGTERM case must also have been *interrupted* -- checkpointed at
    the signal, lock released -- before it resumed; with today's engine SIGTERM ends the
    worker like SIGKILL and that last part is marked xfail.
    """
    from distributed import Client

    from rheodem.sweep.collect import collect
    from rheodem.sweep.execute import _engine_accepts, start_local_cluster

    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2, 3, 4, 5, 6]', base=FAULT_SS)
    spec = load_sweep(path)
    with start_local_cluster(2) as cluster, Client(cluster) as client:
        ref = run_sweep(spec, tmp_path / "ref", client=client, quiet=True, refresh=0.1)
        assert ref.ok and ref.count(action="started") == 6
        pids = set(client.run(os.getpid).values())
        box: dict = {}

        def faulty():
            try:
                box["result"] = run_sweep(spec, tmp_path / "faulty", client=client, quiet=True, refresh=0.1)
            except BaseException as exc:  # noqa: BLE001 -- reported below
                box["error"] = exc

        th = threading.Thread(target=faulty)
        th.start()
        victims = _wait(lambda: (lambda r: r if len(r) == 2 else None)(_running_cases(tmp_path / "faulty", pids)),
                        60, "two cases running past a checkpoint")
        (term_pid, (term_case, term_step)), (kill_pid, (kill_case, kill_step)) = sorted(victims.items())
        os.kill(term_pid, signal.SIGTERM)
        os.kill(kill_pid, signal.SIGKILL)
        th.join(timeout=180)
        assert not th.is_alive(), "the sweep did not end"
    assert "error" not in box, box.get("error")
    res = box["result"]
    assert res.ok and len(res.outcomes) == 6, res.outcomes
    case_dir = tmp_path / "faulty" / "cases"
    outcomes = {h: json.loads((case_dir / h / "outcome.json").read_text()) for h in res.outcomes}
    for h, step in ((term_case, term_step), (kill_case, kill_step)):
        o = outcomes[h]
        assert o["status"] == "finished" and o["action"] == "resumed", o
        assert o["resumed_from"]["step"] >= step > 0  # from a checkpoint, not from scratch
    assert f"pid {kill_pid}" in outcomes[kill_case]["lock_takeover"]
    # same numbers and the same table as without faults
    for case in spec.cases:
        for name in ("stress.csv", "stress_tensors.csv"):
            assert (case_dir / case.hash / name).read_bytes() == (tmp_path / "ref" / "cases" / case.hash
                                                                  / name).read_bytes(), (case.hash, name)
    rows_ref = collect(tmp_path / "ref")
    rows = collect(tmp_path / "faulty")
    assert json.dumps(rows, sort_keys=True, default=str) == json.dumps(rows_ref, sort_keys=True, default=str)

    term = outcomes[term_case]
    if not _engine_accepts("stop"):
        pytest.xfail("Simulation.run has no `stop` argument yet: SIGTERM ended the worker like SIGKILL")
    interrupted = [p for p in term.get("previous") or [] if p.get("status") == "interrupted"]
    assert interrupted and interrupted[-1]["stop_reason"] in ("SIGTERM", "worker closing"), term
    assert "lock_takeover" not in term  # the interrupted run released its lock


HOLDER = """
import sys
from rheodem.storage.runlock import RunLock
lock = RunLock(sys.argv[1], owner="another sweep").acquire()
print("held", flush=True)
sys.stdin.read()
lock.release()
"""


def test_a_case_running_in_another_process_waits_for_it(tmp_path):
    from rheodem.sweep.execute import prepare_case

    spec = load_sweep(write_sweep(tmp_path, grid='"system.seed" = [1, 2]'))
    sweep_dir = tmp_path / "sw"
    held = prepare_case(sweep_dir, spec.cases[0], spec)
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(held)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    box: dict = {}
    th = threading.Thread(target=lambda: box.setdefault("res", run_sweep(spec, sweep_dir, workers=1, quiet=True,
                                                                          refresh=0.1)))
    th.start()
    try:
        other = sweep_dir / "cases" / spec.cases[1].hash / "outcome.json"
        _wait(lambda: other.exists(), 60, "the free case to finish")
        status = _wait(lambda: (lambda d: d if d["counts"]["finished"] == 1 else None)(
            json.loads((sweep_dir / "sweep.json").read_text())), 20, "sweep.json to count it")
        assert [c["status"] for c in status["cases"]] == ["running", "finished"]
        assert not (held / "run.json").exists()  # never touched while the other process holds it
    finally:
        proc.stdin.close()
        proc.wait(timeout=20)
    th.join(timeout=60)
    res = box["res"]
    assert res.ok and res.outcomes[spec.cases[0].hash]["action"] == "started"


LONG_SS = FAULT_SS.replace("strain = 0.25", "strain = 1.0").replace(
    "checkpoint_interval = 0.2", "checkpoint_interval = 1e9")


def test_sigterm_to_the_sweep_command_checkpoints_the_running_case(tmp_path):
    """SIGTERM to ``rheodem sweep`` itself (a SLURM step or a batch system ending the command,
    `kill` from a shell) stops it like Ctrl-C: the local cluster's worker checkpoints its
    running case at the signal (not at its last periodic checkpoint: there is none here), the
    command exits 143, and running it again resumes the case from there."""
    from run_helpers import start, wait_for

    from rheodem.storage.runlock import lock_status

    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2]', base=LONG_SS)
    out = tmp_path / "sweep"
    proc = start("sweep", str(path), "--out", str(out), "--workers", "1", "--quiet")

    def running_case():
        cases = out / "cases"
        if not cases.exists():
            return None
        for d in cases.iterdir():
            rows = d / "stress.csv"
            if lock_status(d).running and rows.exists() and rows.stat().st_size > 20000:
                return d
        return None

    case = wait_for(running_case, 180, "a case running well into its loop", proc)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 143, err
    assert "stopped by SIGTERM" in err and "the same command resumes" in err, err
    meta = json.loads((case / "run.json").read_text())
    assert meta["status"] == "interrupted", meta.get("status")
    step = meta["checkpoint"]["step"]
    assert step > 0  # checkpointed at the signal: the only periodic checkpoint was the first one
    assert not lock_status(case).running
    again = subprocess.run([sys.executable, "-m", "rheodem.cli", "sweep", str(path), "--out", str(out), "--workers",
                            "1", "--quiet"], capture_output=True, text=True, timeout=600,
                           env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    assert again.returncode == 0, again.stderr
    outcome = json.loads((case / "outcome.json").read_text())
    assert outcome["status"] == "finished" and outcome["action"] == "resumed", outcome
    assert outcome["resumed_from"]["step"] == step
