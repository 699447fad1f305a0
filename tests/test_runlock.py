"""The run-directory lock: live holders refused, stale ones taken over, atomic under races."""

from __future__ import annotations

import errno
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import warnings

import pytest

from rheodem.storage import runlock
from rheodem.storage.runlock import LOCK_FILE, RunLock, RunLockError, RunLockWarning, describe_activity, lock_status
from rheodem.storage.safeio import OutputError

HOLDER = textwrap.dedent("""
    import sys, time
    from rheodem.storage.runlock import RunLock
    lock = RunLock(sys.argv[1], owner="test holder").acquire()
    print("held", flush=True)
    sys.stdin.read()          # hold until the parent closes our stdin
    lock.release()
""")


def _doc(path):
    return json.loads((path / LOCK_FILE).read_text())


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _fake_lock(run_dir, **fields):
    run_dir.mkdir(parents=True, exist_ok=True)
    doc = {"format": "rheodem-lock", "version": 1, "host": runlock._hostname(), "pid": os.getpid(),
           "started": "2026-01-01T00:00:00+00:00", "token": "f" * 32, "owner": "fake", "stale_after": 300.0}
    doc.update(fields)
    (run_dir / LOCK_FILE).write_text(json.dumps(doc))
    return run_dir / LOCK_FILE


def test_acquire_writes_holder_facts_and_release_removes_the_file(tmp_path):
    d = tmp_path / "run"
    with RunLock(d, owner="rheodem run", heartbeat_interval=None) as lock:
        doc = _doc(d)
        assert doc["pid"] == os.getpid() and doc["host"] == runlock._hostname() and doc["owner"] == "rheodem run"
        assert doc["token"] == lock.token and doc["started"].endswith("+00:00")
        st = lock_status(d)
        assert st.held and st.alive is True and st.running and st.pid == os.getpid()
        assert "is running on this host" in st.reason
        assert not list(d.glob(".run.lock.*"))  # the unique link source is gone
    assert not (d / LOCK_FILE).exists()
    assert not lock_status(d).held and not lock_status(d).running


def test_a_live_process_holding_the_lock_is_refused_with_host_pid_and_start(tmp_path):
    d = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(d)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(RunLockError) as info:
            RunLock(d).acquire()
        msg = str(info.value)
        started = _doc(d)["started"]
        assert f"pid {proc.pid}" in msg and runlock._hostname() in msg and started in msg
        assert "kill -TERM" in msg and "test holder" in msg
        assert info.value.status.alive is True
        t0 = time.monotonic()
        with pytest.raises(RunLockError):
            RunLock(d).acquire(timeout=0.6, poll=0.1)  # waits, then gives up
        assert time.monotonic() - t0 >= 0.5
    finally:
        proc.stdin.close()
        proc.wait(timeout=20)
    assert not (d / LOCK_FILE).exists()  # the holder released it
    with RunLock(d):
        pass


def test_the_lock_of_a_killed_process_is_taken_over_with_a_warning(tmp_path):
    d = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(d)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    st = lock_status(d)
    assert st.held and st.alive is False and not st.running and "no longer exists" in st.reason
    with pytest.warns(RunLockWarning, match=f"took over the stale lock of pid {proc.pid}"):
        lock = RunLock(d, heartbeat_interval=None).acquire()
    assert lock.took_over is not None and lock.took_over.pid == proc.pid
    assert _doc(d)["pid"] == os.getpid()
    lock.release()


def test_a_zombie_holder_counts_as_gone(tmp_path):
    d = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(d)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    os.kill(proc.pid, signal.SIGKILL)
    time.sleep(0.3)  # not reaped yet: a zombie whose pid still "exists"
    if runlock._proc_stat(proc.pid) is None:
        proc.wait()
        pytest.skip("no /proc on this system")
    try:
        st = lock_status(d)
        assert st.alive is False and "zombie" in st.reason
    finally:
        proc.wait()


@pytest.mark.parametrize("fields, why", [
    ({"pid": None}, "no valid pid"),
    ({"boot_id": "another-boot"}, "rebooted"),
    ({"pid_start": -5}, "belongs to another process"),
])
def test_stale_locks_of_this_host(tmp_path, fields, why):
    if "pid" in fields:
        fields = {"pid": _dead_pid()} if fields["pid"] is None else fields
        why = "no longer exists"
    if "boot_id" in fields and runlock._boot_id() is None:
        pytest.skip("no boot id on this system")
    if "pid_start" in fields and runlock._proc_stat(os.getpid()) is None:
        pytest.skip("no /proc on this system")
    d = tmp_path / "run"
    _fake_lock(d, **fields)
    st = lock_status(d)
    assert st.alive is False and why in st.reason
    with pytest.warns(RunLockWarning):
        with RunLock(d, heartbeat_interval=None) as lock:
            assert lock.took_over.reason == st.reason


def test_a_lock_of_another_host_is_judged_by_its_heartbeat(tmp_path):
    d = tmp_path / "run"
    path = _fake_lock(d, host="other-node", pid=12345, stale_after=60.0)
    st = lock_status(d)
    assert st.held and st.alive is None and st.running and "other-node" in st.reason and "last heartbeat" in st.reason
    with pytest.raises(RunLockError, match="pid 12345 on other-node.*stale 60 s after its last heartbeat"):
        RunLock(d).acquire()
    old = time.time() - 120
    os.utime(path, (old, old))
    st = lock_status(d)
    assert st.alive is False and "no heartbeat for" in st.reason
    with pytest.warns(RunLockWarning, match="other-node"):
        with RunLock(d, heartbeat_interval=None):
            assert _doc(d)["host"] == runlock._hostname()


def test_an_unreadable_lock_is_busy_while_young_and_stale_when_old(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    path = d / LOCK_FILE
    path.write_bytes(b"\0\0\0garbage")
    st = lock_status(d)
    assert st.held and st.alive is None and "being written" in st.reason
    with pytest.raises(RunLockError):
        RunLock(d).acquire()
    old = time.time() - 60
    os.utime(path, (old, old))
    assert "damaged" in lock_status(d).reason
    with pytest.warns(RunLockWarning):
        with RunLock(d, heartbeat_interval=None):
            pass


def test_re_entrant_in_one_thread_refused_in_another(tmp_path):
    d = tmp_path / "run"
    outer = RunLock(d, heartbeat_interval=None).acquire()
    inner = RunLock(d).acquire()  # the engine inside a sweep case
    assert inner.token == outer.token
    errors = []

    def other():
        try:
            RunLock(d).acquire()
        except RunLockError as exc:
            errors.append(exc)

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert len(errors) == 1 and f"pid {os.getpid()}" in str(errors[0])
    inner.release()
    assert (d / LOCK_FILE).exists()  # still held by the outer one
    outer.release()
    assert not (d / LOCK_FILE).exists()


def test_release_only_removes_our_own_lock(tmp_path):
    d = tmp_path / "run"
    lock = RunLock(d, heartbeat_interval=None).acquire()
    _fake_lock(d, token="0" * 32, owner="someone else")
    with pytest.warns(RunLockWarning, match="no longer ours"):
        assert lock.heartbeat() is False and lock.lost
    with pytest.warns(RunLockWarning, match="taken over"):
        lock.release()
    assert _doc(d)["owner"] == "someone else"


def test_heartbeat_refreshes_the_time_stamp(tmp_path):
    d = tmp_path / "run"
    with RunLock(d, heartbeat_interval=0.05) as lock:
        path = d / LOCK_FILE
        old = time.time() - 100
        os.utime(path, (old, old))
        time.sleep(0.3)
        assert time.time() - path.stat().st_mtime < 5  # the thread beat
        os.utime(path, (old, old))
        assert lock.heartbeat() and time.time() - path.stat().st_mtime < 5
    assert lock._thread is None


def _race(args):
    d, barrier, results = args
    barrier.wait()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lock = RunLock(d, heartbeat_interval=None).acquire()
    except RunLockError:
        results.put("refused")
        return
    results.put("won")
    time.sleep(1.5)
    lock.release()


@pytest.mark.parametrize("stale", [False, True])
def test_exactly_one_of_many_racing_processes_wins(tmp_path, stale):
    d = tmp_path / "run"
    d.mkdir()
    if stale:
        _fake_lock(d, pid=_dead_pid())
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    barrier = ctx.Barrier(8)
    results = ctx.Queue()
    procs = [ctx.Process(target=_race, args=((d, barrier, results),)) for _ in range(8)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=30)
    outcomes = sorted(results.get(timeout=5) for _ in procs)
    assert outcomes.count("won") == 1, outcomes
    assert not (d / LOCK_FILE).exists() and not list(d.glob("run.lock.break"))


def test_without_hard_links_o_excl_is_used(tmp_path, monkeypatch):
    def no_link(*a, **k):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_link)
    d = tmp_path / "run"
    with RunLock(d, heartbeat_interval=None) as lock:
        assert _doc(d)["token"] == lock.token
        with pytest.raises(RunLockError):
            _other_thread_acquire(d)
    assert not (d / LOCK_FILE).exists()


def _other_thread_acquire(d):
    box = []
    t = threading.Thread(target=lambda: box.append(_try(d)))
    t.start()
    t.join()
    if isinstance(box[0], Exception):
        raise box[0]


def _try(d):
    try:
        return RunLock(d).acquire()
    except Exception as exc:  # noqa: BLE001
        return exc


def test_a_lost_nfs_reply_of_a_link_that_worked_still_acquires(tmp_path, monkeypatch):
    real = os.link

    def lossy(src, dst, *a, **k):
        real(src, dst)
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "link", lossy)
    with RunLock(tmp_path / "run", heartbeat_interval=None) as lock:
        assert _doc(tmp_path / "run")["token"] == lock.token


def test_read_only_directory_is_an_output_error(tmp_path, monkeypatch):
    d = tmp_path / "run"
    d.mkdir()
    real = os.open

    def ro(path, flags, *a, **k):
        if flags & os.O_CREAT:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", ro)
    with pytest.raises(OutputError, match="read-only"):
        RunLock(d).acquire()


def test_describe_activity_says_running_only_for_a_live_holder(tmp_path):
    from rheodem.storage.checkpoint import CheckpointStore
    import numpy as np

    d = tmp_path / "run"
    CheckpointStore(d).save({"step": np.asarray(1200), "position": np.zeros((2, 3))}, {"step": 1200, "time": 0.24})
    with RunLock(d, owner="rheodem run", heartbeat_interval=None):
        assert describe_activity(d, "running").startswith(f"running (pid {os.getpid()} on ")
    text = describe_activity(d, "running")
    assert text.startswith("stopped (no live process; last checkpoint at step 1200, t = 0.24, written ")
    _fake_lock(d, pid=_dead_pid())
    assert describe_activity(d, "running").startswith("stopped (no live process;")
    assert describe_activity(d, "interrupted").startswith("interrupted (no live process;")
    assert describe_activity(d, "finished") == "finished"
    assert "no readable checkpoint" in describe_activity(tmp_path / "empty", None)
