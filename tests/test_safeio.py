"""Disk full, read-only and permission errors: OutputError naming the path, old files intact.

Most tests simulate the errors (monkeypatched ``os`` calls); ``tiny_tmpfs`` tests use a
real 256 KiB tmpfs (real ENOSPC, and EROFS after a read-only remount) and run only
where the test process may mount one (root with CAP_SYS_ADMIN); otherwise skipped.
"""

from __future__ import annotations

import errno
import os
import pickle
import shutil
import stat
import subprocess
import uuid

import numpy as np
import pytest

from rheodem.storage.checkpoint import CheckpointStore
from rheodem.storage.runlock import RunLock
from rheodem.storage.safeio import (OutputError, atomic_write_bytes, atomic_write_text, check_writable, guard_output,
                            output_error)


def test_output_error_names_path_reason_and_what_to_do():
    err = OutputError("/runs/a/stress.csv", "no space left on the device", errno.ENOSPC)
    assert isinstance(err, OSError) and err.errno == errno.ENOSPC and err.filename == "/runs/a/stress.csv"
    text = str(err)
    assert text.startswith("cannot write /runs/a/stress.csv: no space left on the device;")
    assert "--resume" in text
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == text and again.errno == errno.ENOSPC


@pytest.mark.parametrize("code, words", [(errno.ENOSPC, "no space left"), (errno.EROFS, "read-only"),
                                         (errno.EACCES, "permission denied"), (errno.EDQUOT, "quota")])
def test_guard_output_converts_output_errnos(tmp_path, code, words):
    with pytest.raises(OutputError) as info:
        with guard_output(tmp_path / "x"):
            raise OSError(code, os.strerror(code))
    assert words in str(info.value) and str(tmp_path / "x") in str(info.value)
    with pytest.raises(OutputError) as info:  # the errno's own file name wins
        with guard_output(tmp_path):
            raise OSError(code, os.strerror(code), "/elsewhere/file")
    assert "/elsewhere/file" in str(info.value)


def test_guard_output_leaves_other_errors_alone(tmp_path):
    with pytest.raises(FileNotFoundError):
        with guard_output(tmp_path):
            raise FileNotFoundError(errno.ENOENT, "No such file")
    with pytest.raises(ValueError):
        with guard_output(tmp_path):
            raise ValueError("not an OS error")
    assert output_error(OSError(errno.EIO, "I/O error")) is None


def test_atomic_write_keeps_the_old_file_when_the_disk_is_full(tmp_path, monkeypatch):
    p = tmp_path / "run.json"
    atomic_write_text(p, '{"status": "running"}\n')

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OutputError, match="run.json: no space left"):
        atomic_write_text(p, '{"status": "finished"}\n')
    monkeypatch.undo()
    assert p.read_text() == '{"status": "running"}\n'
    assert [q.name for q in tmp_path.iterdir()] == ["run.json"]  # no temporary left behind


def test_check_writable_reports_a_read_only_directory(tmp_path, monkeypatch):
    import builtins

    real = builtins.open

    def ro(path, mode="r", *a, **k):
        if "x" in mode or "w" in mode:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real(path, mode, *a, **k)

    monkeypatch.setattr(builtins, "open", ro)
    with pytest.raises(OutputError, match="read-only"):
        check_writable(tmp_path)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores permissions")
def test_check_writable_without_permission(tmp_path):
    d = tmp_path / "locked"
    d.mkdir()
    d.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        with pytest.raises(OutputError, match="permission denied"):
            check_writable(d)
        with pytest.raises(OutputError):
            RunLock(d).acquire()
    finally:
        d.chmod(stat.S_IRWXU)


# ---------------------------------------------------------------------- a real tiny file system
@pytest.fixture()
def tiny_tmpfs(tmp_path):
    if os.name != "posix" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tmpfs")
    mnt = tmp_path / f"tmpfs-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _remount_read_only(mnt):
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True, capture_output=True)


def test_real_full_disk_checkpoint_keeps_the_previous_generations(tiny_tmpfs):
    run = tiny_tmpfs / "run"
    store = CheckpointStore(run)
    small = {"position": np.zeros((500, 3)), "step": np.asarray(1)}  # 12 kB
    store.save(small, {"step": 1})
    store.save({**small, "step": np.asarray(2)}, {"step": 2})
    big = {"position": np.random.default_rng(0).random((20000, 3)), "step": np.asarray(3)}  # 480 kB > 256 kB
    with pytest.raises(OutputError) as info:
        store.save(big, {"step": 3})
    assert info.value.errno == errno.ENOSPC and "checkpoint.npz" in str(info.value)
    ck = CheckpointStore(run).load()
    assert ck.generation == 2 and int(ck.arrays["step"]) == 2 and not ck.warnings
    assert sorted(p.name for p in run.iterdir()) == ["checkpoint.npz", "checkpoint.prev.npz"]
    with pytest.raises(OutputError, match="no space left"):
        atomic_write_bytes(run / "run.json", b"x" * 400_000)
    assert not (run / "run.json").exists()


def test_real_read_only_file_system(tiny_tmpfs):
    run = tiny_tmpfs / "run"
    CheckpointStore(run).save({"position": np.zeros((4, 3)), "step": np.asarray(5)}, {"step": 5})
    (run / "run.json").write_text("{}\n")
    _remount_read_only(tiny_tmpfs)
    with pytest.raises(OutputError, match="read-only") as info:
        check_writable(run)
    assert str(run) in str(info.value)
    with pytest.raises(OutputError, match="read-only"):
        RunLock(run).acquire()
    with pytest.raises(OutputError, match="read-only"):
        CheckpointStore(run).save({"position": np.ones((4, 3)), "step": np.asarray(6)}, {"step": 6})
    with pytest.raises(OutputError, match="read-only"):
        atomic_write_text(run / "run.json", '{"status": "finished"}\n')
    ck = CheckpointStore(run).load()  # still readable, hence resumable once writable again
    assert int(ck.arrays["step"]) == 5 and (run / "run.json").read_text() == "{}\n"
