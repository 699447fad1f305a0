"""A sweep on a real SLURM, end to end: worker jobs submitted with sbatch by
``dask_jobqueue.SLURMCluster`` (built by ``rheodem.sweep.cluster`` with TLS), one job
``scancel``-ed mid-case, jobs ended at their time limit after SLURM's pre-emption signal
(``#SBATCH --signal=B:TERM@...``), and every case finished, the interrupted ones resumed from
their checkpoints, ``rheodem collect`` equal to the fault-free table.

Not part of ``make test``: marked ``slurm`` (skipped without ``--run-slurm``) and skipped where
no SLURM answers. ``make slurm`` starts a single-node SLURM on a Debian machine
(scripts/slurm_up.sh), ``make test-slurm`` runs this file.

Timeline (one-minute jobs, the shortest SLURM allows): the pre-emption SIGTERM is due 45 s
before the end, i.e. 15 s into each job; slurmctld checks time limits about every 30 s, so it
arrives 15-45 s in. The scancel comes earlier: as soon as the first case of a job is past a
checkpoint (a few seconds after the job's worker connects).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slurm

pytest.importorskip("dask_jobqueue")

from rheodem.cli import main  # noqa: E402
from rheodem.sweep.cluster import slurm_settings  # noqa: E402
from rheodem.sweep.collect import collect  # noqa: E402
from rheodem.sweep.execute import run_sweep  # noqa: E402
from rheodem.sweep.spec import load_sweep  # noqa: E402

#: 60 spheres in oscillatory shear (tests/run_helpers.py OS_CASE), 40 cycles: ~6 s of compute on
#: a quiet core, checkpointed every 0.2 s wall.
CASE = """\
[system]
n_particles = 60
volume_fraction = 0.35
size_ratio = 1.4
seed = 1
[flow]
type = "oscillatory"
strain_amplitude = 0.05
angular_frequency = 1.0
cycles = 40
[contact]
friction = 0.5
[output]
stress_samples_per_cycle = 100
frames_per_cycle = 10
checkpoint_interval = 0.2
"""

SWEEP = """\
base = "case.toml"
[grid]
"system.seed" = [1, 2, 3, 4, 5, 6]
[cluster]
walltime = "00:01:00"
signal_seconds = 45
memory = "1500MB"
workers = 3
death_timeout = 30
prologue = ["renice -n 10 -p $$ >/dev/null"]
"""


def _slurm_answers() -> bool:
    if shutil.which("sbatch") is None or shutil.which("scontrol") is None:
        return False
    try:
        out = subprocess.run(["scontrol", "ping"], capture_output=True, text=True, timeout=20).stdout
    except (OSError, subprocess.SubprocessError):
        return False
    return "UP" in out


if not _slurm_answers():
    pytest.skip("no SLURM here (sbatch / `scontrol ping`): `make slurm` starts one", allow_module_level=True)


def _job_of(pid: int) -> str | None:
    """SLURM_JOB_ID of a local process (this test runs on the single SLURM node)."""
    try:
        env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    except OSError:
        return None
    for item in env:
        if item.startswith(b"SLURM_JOB_ID="):
            return item.split(b"=", 1)[1].decode()
    return None


def _running_cases(cases: Path) -> dict[str, tuple[int, int]]:
    """case hash -> (pid of the worker holding its lock, checkpoint step) for cases past a checkpoint."""
    from rheodem.storage.checkpoint import CheckpointStore

    out = {}
    for d in cases.iterdir() if cases.exists() else ():
        lock = d / "run.lock"
        if not lock.exists() or (d / "outcome.json").exists() and json.loads(
                (d / "outcome.json").read_text()).get("status") == "finished":
            continue
        try:
            pid = int(json.loads(lock.read_text())["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        info = CheckpointStore(d).peek()
        if info is not None and info.step and info.step > 200:
            out[d.name] = (pid, info.step)
    return out


def test_sweep_on_slurm_survives_scancel_and_time_limits(tmp_path):
    (tmp_path / "case.toml").write_text(CASE)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    spec = load_sweep(tmp_path / "sweep.toml")
    settings = slurm_settings(spec.cluster)
    assert settings.jobs == 3 and settings.walltime == "00:01:00"

    # the fault-free reference, on a local cluster
    t0 = time.monotonic()
    ref = run_sweep(spec, tmp_path / "ref", workers=2, quiet=True, refresh=0.2)
    t_ref = time.monotonic() - t0
    assert ref.ok

    # the same sweep on SLURM, with faults
    sweep_dir = tmp_path / "slurm"
    job_of_pid: dict[int, str] = {}
    cancelled: dict = {}
    done = threading.Event()

    def watch() -> None:  # map worker pids to their jobs; scancel the first job seen mid-case
        while not done.is_set():
            for h, (pid, step) in _running_cases(sweep_dir / "cases").items():
                job = _job_of(pid)
                if job is None:
                    continue
                job_of_pid[pid] = job
                if not cancelled:
                    subprocess.run(["scancel", job], check=True)
                    cancelled.update(job=job, case=h, pid=pid, step=step, at=time.monotonic() - t1)
            time.sleep(0.2)

    t1 = time.monotonic()
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        res = run_sweep(spec, sweep_dir, slurm=settings, quiet=True, refresh=0.5, job_poll=5.0)
    finally:
        done.set()
        watcher.join(timeout=10)
    t_slurm = time.monotonic() - t1
    print(f"\nSLURM e2e: reference (local, 2 workers) {t_ref:.1f} s; SLURM sweep {t_slurm:.1f} s; "
          f"scancel of job {cancelled.get('job')} at {cancelled.get('at', float('nan')):.1f} s")

    assert res.ok, {h: (o.get("status"), o.get("error")) for h, o in res.outcomes.items()}
    assert len(res.outcomes) == 6
    assert cancelled, "no case was seen running mid-case in a SLURM job"
    cases = sweep_dir / "cases"
    outcomes = {h: json.loads((cases / h / "outcome.json").read_text()) for h in res.outcomes}

    # the scancel-ed case resumed from its checkpoint
    o = outcomes[cancelled["case"]]
    assert o["status"] == "finished" and o["action"] == "resumed", o
    assert o["resumed_from"]["step"] >= cancelled["step"] > 0
    hit = [p for p in o.get("previous") or [] if p.get("pid") == cancelled["pid"]]
    assert hit and hit[-1]["status"] in ("interrupted", "failed"), o  # checkpointed at SIGTERM (or lost)

    # cases interrupted in jobs that were not cancelled: ended by the pre-emption signal
    preempted = []
    for h, out in outcomes.items():
        for p in out.get("previous") or []:
            job = job_of_pid.get(p.get("pid"))
            if p.get("status") == "interrupted" and job is not None and job != cancelled["job"]:
                preempted.append((h, job, p.get("stop_reason")))
    assert preempted, ("no case was interrupted by a job's time limit", outcomes)
    for h, job, _ in preempted:
        assert outcomes[h]["status"] == "finished"
    print(f"pre-empted at the time limit: {len(preempted)} attempt(s) in job(s) "
          f"{sorted({j for _, j, _ in preempted})}; stop reasons {sorted({str(r) for *_, r in preempted})}")
    logs = "".join(p.read_text() for p in (sweep_dir / "slurm-logs").glob("*.err"))
    assert f"JOB {cancelled['job']} ON" in logs and "CANCELLED" in logs  # slurmstepd's scancel line

    # the same numbers and the same table as without faults
    for case in spec.cases:
        for name in ("stress.csv", "stress_tensors.csv"):
            assert (cases / case.hash / name).read_bytes() == (tmp_path / "ref" / "cases" / case.hash
                                                               / name).read_bytes(), (case.hash, name)
    assert main(["collect", str(sweep_dir), "--quiet"]) == 0
    assert main(["collect", str(tmp_path / "ref"), "--quiet"]) == 0
    rows, rows_ref = collect(sweep_dir), collect(tmp_path / "ref")
    assert json.dumps(rows, sort_keys=True, default=str) == json.dumps(rows_ref, sort_keys=True, default=str)
    assert (sweep_dir / "cycles.csv").read_text() == (tmp_path / "ref" / "cycles.csv").read_text()

    # the cluster was shut down: no job of ours is left
    time.sleep(2)
    left = subprocess.run(["squeue", "-h", "-o", "%i %T"], capture_output=True, text=True).stdout.split("\n")
    assert not [j for j in left if j.strip() and "COMPLETING" not in j], left
    os.environ.get("SLURM_E2E_KEEP") or shutil.rmtree(sweep_dir / ".cluster", ignore_errors=True)


LOST = SWEEP.replace('walltime = "00:01:00"\nsignal_seconds = 45', 'walltime = "00:10:00"\nsignal_seconds = 60') \
    .replace("workers = 3", "workers = 2").replace('"system.seed" = [1, 2, 3, 4, 5, 6]', '"system.seed" = [1, 2, 3, 4]')


def test_a_lost_scheduler_leaves_every_case_resumable(tmp_path):
    """``rheodem sweep`` (the scheduler's process) is SIGKILL-ed mid-sweep: its worker jobs
    outlive it, lose the scheduler and end after ``death_timeout`` with their cases
    checkpointed; the same command again resumes them and finishes every case."""
    import signal
    import sys

    (tmp_path / "case.toml").write_text(CASE)
    (tmp_path / "sweep.toml").write_text(LOST)
    spec = load_sweep(tmp_path / "sweep.toml")
    sweep_dir = tmp_path / "lost"
    cmd = [sys.executable, "-m", "rheodem.cli", "sweep", str(tmp_path / "sweep.toml"), "--out", str(sweep_dir),
           "--quiet"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while len(_running_cases(sweep_dir / "cases")) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no two cases running in SLURM jobs"
            time.sleep(0.2)
        jobs = {_job_of(pid) for pid, _ in _running_cases(sweep_dir / "cases").values()} - {None}
        assert jobs
        proc.send_signal(signal.SIGKILL)  # the scheduler dies with it: nobody cancels the jobs
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    t_kill = time.monotonic() - t0
    # the orphaned jobs end by themselves (death_timeout = 30 s, + the cases' checkpoint)
    deadline = time.monotonic() + 180
    while True:
        queued = set(subprocess.run(["squeue", "-h", "-o", "%i"], capture_output=True, text=True).stdout.split())
        if not queued & jobs:
            break
        assert time.monotonic() < deadline, f"jobs {sorted(queued & jobs)} outlived their scheduler"
        time.sleep(2)
    t_gone = time.monotonic() - t0
    from rheodem.sweep.cases import inspect_case

    states = {c.hash: inspect_case(sweep_dir / "cases" / c.hash, c.config) for c in spec.cases
              if (sweep_dir / "cases" / c.hash).exists()}
    assert "resume" in states.values() and "failed" not in states.values(), states
    # the same command again: everything finishes, the interrupted cases resumed
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    t_end = time.monotonic() - t0
    print(f"\nlost scheduler: killed at {t_kill:.1f} s, orphaned jobs gone at {t_gone:.1f} s, "
          f"second sweep done at {t_end:.1f} s; states after the loss {sorted(states.values())}")
    assert r.returncode == 0, r.stdout + r.stderr
    for c in spec.cases:
        o = json.loads((sweep_dir / "cases" / c.hash / "outcome.json").read_text())
        assert o["status"] == "finished", o
        if states.get(c.hash) == "resume":
            assert o["action"] == "resumed" and o["resumed_from"]["step"] > 0, o
