"""Real signals to a real ``rheodem run``, and the run directory's lock between processes.

- SIGTERM / SIGINT / SIGHUP: the run finishes its chunk, checkpoints, records the signal,
  step and time in run.json, closes the trajectory and exits with 128 + signum; ``--resume``
  then gives byte-identical stress files and the same frames as an uninterrupted run.
- A second signal ends the process at once; the run still resumes exactly.
- The lock: a second ``rheodem run`` (fresh or ``--resume``) is refused while the first is
  alive, ``rheodem info`` says running only then, a killed holder's lock is taken over, and
  a run whose lock is taken from it stops without writing anything more.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import warnings
from pathlib import Path

import pytest
from run_helpers import (
    assert_same_outputs,
    checkpoint_step,
    past_a_checkpoint,
    reference,
    rheodem,
    run_json,
    start,
    wait_for,
    write_case,
)

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")

CYCLES = 12  # about 2 s of compute: signalled at 2 % of it (a checkpoint past step 100 of 2401)


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return reference(tmp_path_factory.mktemp("signals"), CYCLES)


def _caught(pid: int) -> int:
    """The process's mask of caught signals (/proc/PID/status SigCgt)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return int(line.split()[1], 16)
    raise AssertionError("no SigCgt line")


def _frozen(proc: subprocess.Popen, timeout: float = 5.0) -> bool:
    """After SIGSTOP: True once the process is stopped, False if it has exited."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        state = next(line for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines()
                     if line.startswith("State:")).split()[1]
        if state == "T":
            return True
        if state in ("Z", "X"):
            return False
        time.sleep(0.005)
    raise AssertionError("SIGSTOP did not stop the run")


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGHUP"])
def test_a_signal_checkpoints_exits_128_plus_signum_and_resume_is_exact(tmp_path, ref, sig):
    cfg, ref_dir = ref
    out = tmp_path / "run"
    proc = start("run", str(cfg), "--out", str(out), "--quiet")
    wait_for(past_a_checkpoint(out), 60, "a checkpoint past the start", proc)
    t0 = time.monotonic()
    proc.send_signal(getattr(signal, sig))
    _, stderr = proc.communicate(timeout=30)
    latency = time.monotonic() - t0
    assert proc.returncode == 128 + getattr(signal, sig), stderr
    assert latency < 5.0, latency  # one chunk (~0.5 s) + checkpoint + exit, with slack for a busy machine
    assert f"{sig} received" in stderr and "--resume" in stderr
    meta = run_json(out)
    stop = meta["stop"]
    assert meta["status"] == "interrupted" and meta["resumable"] is True and meta["error"] is None
    assert stop["reason"] == "signal" and stop["signal"] == sig
    assert stop["step"] > 0 and stop["t"] > 0 and 0 < stop["cycle"] < CYCLES
    ck = meta["checkpoint"]
    assert (ck["step"], ck["t"]) == (stop["step"], stop["t"]) == (meta["progress"]["step"], meta["progress"]["t"])
    assert checkpoint_step(out) == stop["step"]  # the checkpoint was written at the signal
    assert ck["rows"] == (out / "stress.csv").read_text().count("\n") - 1  # every row is there, none beyond
    assert not (out / "run.lock").exists()  # released
    import gsd.hoomd

    with gsd.hoomd.open(out / "trajectory.gsd", "r") as f:  # closed properly: it opens, frame count recorded
        assert len(f) == ck["frames"]

    info = rheodem("info", str(out))
    assert info.returncode == 0
    assert "state      interrupted (no live process; last checkpoint at step" in info.stdout
    assert f"interrupted by {sig}" in info.stdout

    started = meta["started"]
    r = rheodem("run", str(cfg), "--out", str(out), "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert_same_outputs(ref_dir, out)
    meta = run_json(out)
    assert meta["status"] == "finished" and meta["stop"]["reason"] == "end" and meta["started"] == started
    assert [(x["step"], x["t"]) for x in meta["resumes"]] == [(stop["step"], stop["t"])]


def test_a_second_signal_ends_the_run_at_once_and_it_still_resumes_exactly(tmp_path, ref):
    cfg, ref_dir = ref
    proc = None
    missed = []  # attempts the run ended before it could be frozen between the two signals
    try:
        for attempt in range(3):  # the window between the two signals is short: again if it was missed
            out = tmp_path / f"run{attempt}"
            proc = start("run", str(cfg), "--out", str(out), "--quiet")
            wait_for(past_a_checkpoint(out), 60, "a checkpoint past the start", proc)
            proc.send_signal(signal.SIGTERM)
            line = proc.stderr.readline()
            while line and "received" not in line:
                line = proc.stderr.readline()
            os.kill(proc.pid, signal.SIGSTOP)  # freeze it between the two signals (a zombie ignores it)
            if _frozen(proc):
                break
            _, rest = proc.communicate(timeout=30)
            # It ended first: cleanly after the first signal (143), or -- seen once in CI, cause not
            # found -- killed by a SIGTERM at the default disposition. Either way nothing written is
            # lost: that directory must resume to the uninterrupted result too.
            assert proc.returncode in (143, -signal.SIGTERM), (proc.returncode, line, rest)
            missed.append((proc.returncode, bool(line), rest[-300:]))
            r = rheodem("run", str(cfg), "--out", str(out), "--resume", "--quiet")
            assert r.returncode == 0, (missed, r.stderr)
            assert_same_outputs(ref_dir, out)
        else:
            pytest.skip(f"could not catch the run between the two signals: {missed}")
        # the first signal reset the handlers: SIGTERM, SIGINT and SIGHUP are no longer caught
        mask = _caught(proc.pid)
        assert all(not mask & (1 << (s - 1)) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)), hex(mask)
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGCONT)
        proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGTERM  # killed by the signal (a shell shows 143)
        assert time.monotonic() - t0 < 2.0
    finally:
        if proc is not None and proc.poll() is None:  # never leave a frozen run behind
            proc.kill()
            proc.communicate()
    # whatever the second signal cut short, the directory resumes from a checkpoint to the same result
    r = rheodem("run", str(cfg), "--out", str(out), "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert_same_outputs(ref_dir, out)


def test_the_lock_refuses_a_second_process_and_is_taken_over_when_its_holder_dies(tmp_path):
    cfg = write_case(tmp_path / "long.toml", cycles=400)  # never finishes during the test
    out = tmp_path / "run"
    first = start("run", str(cfg), "--out", str(out), "--quiet")
    try:
        wait_for(past_a_checkpoint(out, 0), 60, "the first checkpoint", first)
        for extra in ([], ["--resume"]):
            r = rheodem("run", str(cfg), "--out", str(out), "--quiet", *extra)
            assert r.returncode == 75, r.stderr
            assert f"is in use by pid {first.pid} on " in r.stderr and "rheodem run" in r.stderr
            assert f"kill -TERM {first.pid}" in r.stderr
            assert "already holds a run" not in r.stderr  # not misled into a concurrent --resume
        info = rheodem("info", str(out))
        assert info.returncode == 0 and f"state      running (pid {first.pid} on " in info.stdout, info.stdout
        d = json.loads(rheodem("info", str(out), "--json").stdout)
        assert d["status"] == "running" and d["lock"]["pid"] == first.pid and d["lock"]["alive"] is True
        assert d["activity"].startswith(f"running (pid {first.pid}")
    finally:
        first.kill()
        first.communicate()
    assert (out / "run.lock").exists()  # left behind by the killed process
    step = checkpoint_step(out)
    info = rheodem("info", str(out))
    assert f"state      stopped (no live process; last checkpoint at step {step}, t = " in info.stdout, info.stdout
    assert "[stopped]" in info.stdout and "written " in info.stdout
    d = json.loads(rheodem("info", str(out), "--json").stdout)
    assert d["status"] == "stopped" and d["recorded_status"] == "running" and d["lock"]["alive"] is False
    assert d["activity"].startswith(f"stopped (no live process; last checkpoint at step {step}")

    second = start("run", str(cfg), "--out", str(out), "--resume", "--quiet")
    wait_for(lambda: checkpoint_step(out) > step, 60, "the resumed run to checkpoint", second)
    assert json.loads((out / "run.lock").read_text())["pid"] == second.pid
    second.send_signal(signal.SIGTERM)
    _, stderr = second.communicate(timeout=30)
    assert second.returncode == 143, stderr
    assert f"took over the stale lock of pid {first.pid} on " in stderr and "no longer exists" in stderr
    assert "RunLockWarning" not in stderr  # said once, in the driver's words
    meta = run_json(out)
    assert f"pid {first.pid}" in meta["lock_takeover"] and meta["resumes"][-1]["step"] == step
    assert not (out / "run.lock").exists()


def test_a_run_whose_lock_is_taken_stops_without_writing_more(tmp_path):
    """Another process (here: another host whose heartbeat we pretend is fresh) takes the lock."""
    from engine_helpers import small_config

    from rheodem.storage.runlock import RunLockWarning
    from rheodem.simulation import RunLockLost, Simulation

    cfg = small_config(flow={"shear_rate": 0.01, "strain": 0.02}, output={"checkpoint_interval": 1e-9})
    out = tmp_path / "run"
    seen = {}

    def take_it(report):
        if "taken" not in seen and report.steps > 0:
            doc = json.loads((out / "run.lock").read_text())
            doc.update(host="elsewhere", pid=4242, token="f" * 32, owner="rheodem run (another node)")
            (out / "run.lock").write_text(json.dumps(doc))
            seen["taken"] = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    sim = Simulation(cfg, out, quiet=True)
    with pytest.raises(RunLockLost, match="taken over by pid 4242 on elsewhere") as info, warnings.catch_warnings():
        warnings.simplefilter("ignore", RunLockWarning)  # release(): "taken over; not removed"
        sim.run(progress=take_it)
    assert "without writing anything more" in str(info.value)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == seen["taken"]  # no row, frame, checkpoint or run.json written after the take-over
    assert json.loads((out / "run.lock").read_text())["token"] == "f" * 32  # not removed: it is theirs


def test_a_stop_callback_without_a_signal_is_recorded_as_a_request(tmp_path):
    from engine_helpers import small_config

    from rheodem.simulation import Simulation

    cfg = small_config(flow={"shear_rate": 0.01, "strain": 0.02})
    out = tmp_path / "run"
    calls = []

    def stop():
        calls.append(1)
        return "worker closing" if len(calls) >= 2 else None

    sim = Simulation(cfg, out, quiet=True)
    sim.run(stop=stop)
    assert sim.status == "interrupted"
    meta = run_json(out)
    assert meta["status"] == "interrupted" and meta["resumable"] is True
    assert meta["stop"]["reason"] == "request" and meta["stop"]["request"] == "worker closing"
    assert meta["stop"]["signal"] is None and meta["stop"]["step"] == sim.state.step == meta["checkpoint"]["step"]
    assert not (out / "run.lock").exists()
    whole = Simulation(cfg, tmp_path / "whole", quiet=True)
    whole.run()
    Simulation(cfg, out, quiet=True).run(resume=True)
    assert_same_outputs(tmp_path / "whole", out)


def test_interrupted_run_in_a_subprocess_with_sigint_ignored_keeps_running(tmp_path):
    """A background job (SIGINT ignored, as a shell starts it) is not stopped by SIGINT."""
    import sys

    from run_helpers import env, write_case

    cfg = write_case(tmp_path / "long.toml", cycles=200)  # long enough to outlast the waits below
    out = tmp_path / "run"

    proc = subprocess.Popen([sys.executable, "-m", "rheodem.cli", "run", str(cfg), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        wait_for(past_a_checkpoint(out), 60, "a checkpoint past the start", proc)
        proc.send_signal(signal.SIGINT)
        step = checkpoint_step(out)
        wait_for(lambda: checkpoint_step(out) > step + 50, 30, "the run to go on after SIGINT", proc)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)
        assert proc.returncode == 143
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
