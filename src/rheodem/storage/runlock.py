"""One process per run directory: the ``run.lock`` file.

``rheodem run`` (fresh or ``--resume``) and every sweep case take the lock of their
run directory before touching any file in it, and release it at the end. The lock
file ``RUN_DIR/run.lock`` is a small JSON document::

    {"format": "rheodem-lock", "version": 1, "host": "node17", "pid": 4242,
     "started": "2026-05-01T10:00:00+00:00", "token": "9f0c...", "owner": "rheodem run",
     "boot_id": "...", "pid_start": 123456, "pid_ns": 4026531836,
     "heartbeat_interval": 30.0, "stale_after": 300.0}

Rules:

- **Creation is atomic.** The content is written and fsynced to a unique file,
  which is then hard-linked to ``run.lock``; the link either succeeds or fails
  with "exists" (also on NFS, where a lost reply is resolved by the unique file's
  link count). Where hard links are not supported, ``O_CREAT | O_EXCL`` is used.
- **Heartbeat.** While held, the lock file's modification time is refreshed every
  ``heartbeat_interval`` seconds by a daemon thread (and by :meth:`RunLock.heartbeat`,
  which the driver calls at each checkpoint). The compiled chunks hold the GIL, so
  the beat may be late by one chunk (about a second).
- **Liveness.** A holder on *this* host is alive while its pid exists, is not a
  zombie and (Linux) has the recorded start time and boot id; a recorded pid in
  another PID namespace (a container) cannot be checked and is judged by its
  heartbeat. A holder on *another* host is judged by its heartbeat only: alive
  ("unknown", but treated as running) until the lock file is older than
  ``stale_after`` seconds by the file system's clock.
- **Stale locks are taken over** with a :class:`RunLockWarning`, under a short-lived
  ``run.lock.break`` lock so that two processes cannot both take over one stale lock.
- **Release** removes the file only if it still holds our token.
- **Re-entrant per thread.** A thread that holds the lock of a directory may take
  it again (a sweep case holds it, and the engine it calls takes it too); the file
  is removed when the outermost holder releases. Another thread of the same process
  is refused like any other live holder.

(Over 500 lines, one concern: the run lock -- taking, heartbeat, staleness on this and other hosts,
take-over and its reports; split, each part would need the others' file format.)
"""

from __future__ import annotations

import errno
import json
import os
import socket
import sys
import threading
import time
import uuid
import warnings
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from rheodem.storage.safeio import guard_output

__all__ = ["LOCK_FILE", "RunLock", "RunLockError", "RunLockWarning", "LockStatus", "lock_status",
           "describe_activity", "HEARTBEAT_INTERVAL", "STALE_AFTER"]

LOCK_FILE = "run.lock"
_BREAK_FILE = "run.lock.break"
FORMAT = "rheodem-lock"
#: Default seconds between heartbeats of a held lock.
HEARTBEAT_INTERVAL = 30.0
#: Default seconds without heartbeat after which a lock of another host is stale.
STALE_AFTER = 300.0
_WRITING_GRACE = 10.0  # an unreadable lock younger than this may be being written (O_EXCL fallback)
_BREAK_STALE = 30.0  # a run.lock.break older than this was left by a crashed taker
_NO_LINK = {errno.EPERM, errno.EXDEV, errno.EMLINK, errno.ENOSYS, errno.EOPNOTSUPP,
            getattr(errno, "ENOTSUP", errno.EOPNOTSUPP)}


class RunLockError(RuntimeError):
    """The run directory is in use by a live process.

    Attributes:
        status: the :class:`LockStatus` of the holder.
    """

    def __init__(self, status: "LockStatus", message: str | None = None):
        self.status = status
        super().__init__(message or _busy_message(status))

    def __reduce__(self):
        return (type(self), (self.status, str(self)))


class RunLockWarning(UserWarning):
    """A stale lock was taken over, or our lock was taken over by another process."""


@dataclass(frozen=True)
class LockStatus:
    """Who holds a run directory's lock, and whether that process still runs.

    Attributes:
        path: the lock file.
        held: a lock file exists.
        host, pid, started, owner, token: from the lock file (None when unreadable).
        heartbeat: the lock file's modification time (epoch seconds).
        heartbeat_age: seconds since then (file-system clock where it can be read).
        stale_after: the holder's declared timeout for its heartbeat.
        alive: True -- the holder runs on this host; False -- it is gone (or its
            heartbeat is stale); None -- cannot be checked from here (another host
            or PID namespace) and the heartbeat is fresh.
        reason: one sentence saying how ``alive`` was decided.
    """

    path: Path
    held: bool
    host: str | None = None
    pid: int | None = None
    started: str | None = None
    owner: str | None = None
    token: str | None = None
    heartbeat: float | None = None
    heartbeat_age: float | None = None
    stale_after: float | None = None
    alive: bool | None = None
    reason: str = ""
    mtime_ns: int | None = None

    @property
    def running(self) -> bool:
        """A live (or not provably dead) process holds the lock."""
        return self.held and self.alive is not False

    @property
    def stale(self) -> bool:
        """A lock file exists but its holder is gone."""
        return self.held and self.alive is False

    def describe(self) -> str:
        """``"pid 4242 on node17 (rheodem run, since ...)"``."""
        who = f"pid {self.pid} on {self.host}" if self.pid is not None else "an unknown process"
        extra = ", ".join(x for x in (self.owner, f"since {self.started}" if self.started else None) if x)
        return who + (f" ({extra})" if extra else "")


# ---------------------------------------------------------------------- host facts
def _hostname() -> str:
    return socket.gethostname()


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip() or None
    except OSError:
        return None


def _pid_ns() -> int | None:
    try:
        return os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        return None


def _proc_stat(pid: int) -> tuple[str, int] | None:
    """(state letter, start time in clock ticks since boot) of a Linux process, or None."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        rest = text[text.rindex(")") + 2:].split()
        return rest[0], int(rest[19])
    except (ValueError, IndexError):
        return None


def _now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _fs_now(directory: Path) -> float:
    """The file system's idea of "now" (its clock may differ from ours on NFS)."""
    probe = directory / f".run.lock.clock-{_hostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except OSError:
        return time.time()
    try:
        os.close(fd)
        return os.stat(probe).st_mtime
    except OSError:
        return time.time()
    finally:
        try:
            os.unlink(probe)
        except OSError:
            pass


# ---------------------------------------------------------------------- status
def _read_lock(path: Path) -> tuple[dict[str, Any] | None, os.stat_result | None]:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None, None
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            doc = {}
    except (OSError, ValueError, UnicodeDecodeError):
        doc = {}
    return doc, st


def _local_liveness(doc: dict[str, Any]) -> tuple[bool | None, str]:
    pid = doc.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False, "the lock file records no valid pid"
    boot = _boot_id()
    if doc.get("boot_id") and boot and doc["boot_id"] != boot:
        return False, f"this host has rebooted since process {pid} took the lock"
    ns = _pid_ns()
    if doc.get("pid_ns") and ns and doc["pid_ns"] != ns:
        return None, f"process {pid} runs in another PID namespace (container) of this host"
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False, f"process {pid} no longer exists on this host"
    except PermissionError:
        pass  # exists, another user's
    except OSError:
        return None, f"cannot check process {pid}"
    ps = _proc_stat(pid)
    if ps is not None:
        state, start = ps
        if state in ("Z", "X"):
            return False, f"process {pid} has exited (zombie)"
        if doc.get("pid_start") is not None and start != doc["pid_start"]:
            return False, f"process {pid} has exited (its pid now belongs to another process)"
    return True, f"process {pid} is running on this host"


def lock_status(run_dir: str | Path) -> LockStatus:
    """The lock of ``run_dir``: who holds it and whether that process is alive.

    Never raises for a missing or unreadable lock file (an unreadable one is reported
    as held by an unknown process: alive None while younger than 10 s -- it may be
    being written -- then stale).
    """
    run_dir = Path(run_dir)
    path = run_dir / LOCK_FILE
    doc, st = _read_lock(path)
    if st is None:
        return LockStatus(path, False, reason="no lock file")
    mtime = st.st_mtime
    if not doc:
        age = max(0.0, _fs_now(run_dir) - mtime)
        alive = None if age < _WRITING_GRACE else False
        why = "the lock file is being written" if alive is None else "the lock file is unreadable (damaged)"
        return LockStatus(path, True, heartbeat=mtime, heartbeat_age=age, alive=alive, reason=why,
                          mtime_ns=st.st_mtime_ns)
    stale_after = float(doc.get("stale_after") or STALE_AFTER)
    common = dict(host=doc.get("host"), pid=doc.get("pid"), started=doc.get("started"), owner=doc.get("owner"),
                  token=doc.get("token"), heartbeat=mtime, stale_after=stale_after, mtime_ns=st.st_mtime_ns)
    if doc.get("host") == _hostname():
        alive, why = _local_liveness(doc)
        if alive is not None:
            return LockStatus(path, True, heartbeat_age=max(0.0, time.time() - mtime), alive=alive, reason=why,
                              **common)
    else:
        why = f"held from another host ({doc.get('host')})"
    age = max(0.0, _fs_now(run_dir) - mtime)
    if age > stale_after:
        return LockStatus(path, True, heartbeat_age=age, alive=False,
                          reason=f"{why}; no heartbeat for {age:.0f} s (stale after {stale_after:.0f} s)", **common)
    return LockStatus(path, True, heartbeat_age=age, alive=None,
                      reason=f"{why}; last heartbeat {age:.0f} s ago", **common)


def _busy_message(st: LockStatus) -> str:
    d = st.path.parent
    if st.alive:
        what = (f"stop it first (kill -TERM {st.pid}: it checkpoints and exits) or wait for it to finish"
                if st.host == _hostname() else "wait for it to finish")
        return f"{d} is in use by {st.describe()}: {st.reason}; {what}"
    return (f"{d} is in use by {st.describe()}: {st.reason}. If that process is gone, its lock becomes "
            f"stale {st.stale_after or STALE_AFTER:.0f} s after its last heartbeat; if you are sure it is gone, "
            f"remove {st.path} by hand")


# ---------------------------------------------------------------------- the lock
@dataclass
class _Held:
    token: str
    thread: int
    pid: int
    count: int
    owner: "RunLock"


_HELD: dict[str, _Held] = {}
_HELD_GUARD = threading.Lock()


class RunLock:
    """The lock of one run directory (a context manager).

    Args:
        run_dir: the run directory (created if missing).
        owner: free text recorded in the lock (``"rheodem run"``, ``"sweep case on tcp://..."``).
        heartbeat_interval: seconds between automatic heartbeats (None: only
            :meth:`heartbeat` calls refresh it).
        stale_after: seconds without heartbeat after which other hosts may take the
            lock over (recorded in the lock file; default 300 s, and at least
            3 heartbeat intervals).

    Attributes:
        took_over: the :class:`LockStatus` of a stale lock this one replaced (else None),
            for the driver to record.
        lost: set when :meth:`heartbeat` found the lock taken over by another process.

    Example::

        with RunLock(run_dir, owner="rheodem run") as lock:
            ...                 # lock.heartbeat() at each checkpoint
    """

    def __init__(self, run_dir: str | Path, owner: str | None = None, *,
                 heartbeat_interval: float | None = HEARTBEAT_INTERVAL, stale_after: float | None = None):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self.owner = owner
        self.heartbeat_interval = heartbeat_interval
        floor = 3.0 * heartbeat_interval if heartbeat_interval else 0.0
        self.stale_after = max(STALE_AFTER if stale_after is None else float(stale_after), floor)
        self.token: str | None = None
        self.took_over: LockStatus | None = None
        self.lost = False
        self._nested = False
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # -------------------------------------------------------------- public
    @property
    def held(self) -> bool:
        """This object holds (or re-entered) the lock."""
        return self.token is not None

    def acquire(self, timeout: float = 0.0, poll: float = 0.5) -> "RunLock":
        """Take the lock; take over a stale one (with a :class:`RunLockWarning`).

        Args:
            timeout: seconds to keep trying while a live process holds it (0: once).
            poll: seconds between tries.

        Raises:
            RunLockError: a live process (or one that cannot be checked and whose
                heartbeat is fresh) holds it; the message names host, pid, start time.
            OutputError: the lock file cannot be written (read-only, disk full).
        """
        if self.token is not None:
            raise RuntimeError(f"{self.path}: this RunLock is already held")
        key = self._key()
        with _HELD_GUARD:
            held = _HELD.get(key)
            if held is not None and held.pid == os.getpid() and held.thread == threading.get_ident():
                doc, _ = _read_lock(self.path)
                if doc and doc.get("token") == held.token:
                    held.count += 1
                    self.token = held.token
                    self._nested = True
                    return self
                del _HELD[key]  # our entry is obsolete (file removed or taken over)
        deadline = time.monotonic() + max(0.0, timeout)
        with guard_output(self.run_dir):
            self.run_dir.mkdir(parents=True, exist_ok=True)
        while True:
            token = uuid.uuid4().hex
            if self._create(token):
                self.token = token
                with _HELD_GUARD:
                    _HELD[key] = _Held(token, threading.get_ident(), os.getpid(), 1, self)
                self._start_heartbeat()
                return self
            st = lock_status(self.run_dir)
            if not st.held:
                continue  # released meanwhile: try again at once
            if st.stale:
                if self._break(st):
                    self.took_over = st
                    warnings.warn(RunLockWarning(f"{self.run_dir}: took over the stale lock of {st.describe()}: "
                                                 f"{st.reason}"), stacklevel=2)
                continue
            if time.monotonic() >= deadline:
                raise RunLockError(st)
            time.sleep(poll)

    def release(self) -> None:
        """Give the lock back; the file is removed only if it still holds our token."""
        if self.token is None:
            return
        key = self._key()
        with _HELD_GUARD:
            held = _HELD.get(key)
            if self._nested:
                if held is not None and held.token == self.token:
                    held.count -= 1
                self.token = None
                self._nested = False
                return
            if held is not None and held.token == self.token:
                if held.count > 1:  # released out of order: hand the file to the nested holders
                    held.count -= 1
                    held.owner = self
                    self._stop_heartbeat()
                    self.token = None
                    return
                del _HELD[key]
        self._stop_heartbeat()
        doc, _ = _read_lock(self.path)
        if doc and doc.get("token") == self.token:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
        elif doc is not None:
            warnings.warn(RunLockWarning(f"{self.path}: our lock was taken over by another process; "
                                         "not removed"), stacklevel=2)
        self.token = None

    def heartbeat(self) -> bool:
        """Refresh the lock's time stamp; returns False (and sets :attr:`lost`) if it is
        no longer ours."""
        if self.token is None:
            return False
        doc, _ = _read_lock(self.path)
        if not doc or doc.get("token") != self.token:
            if not self.lost:
                self.lost = True
                warnings.warn(RunLockWarning(f"{self.path}: the lock is no longer ours (taken over or removed)"),
                              stacklevel=2)
            return False
        try:
            os.utime(self.path)
        except OSError:
            return True  # read-only meanwhile: still ours; the write that fails will say so
        return True

    def status(self) -> LockStatus:
        """:func:`lock_status` of this directory."""
        return lock_status(self.run_dir)

    def __enter__(self) -> "RunLock":
        return self if self.token is not None else self.acquire()  # `with lock.acquire(timeout=...)` works

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"RunLock({str(self.run_dir)!r}, owner={self.owner!r})"

    # -------------------------------------------------------------- internals
    def _key(self) -> str:
        return os.path.realpath(self.path)

    def _document(self, token: str) -> bytes:
        pid = os.getpid()
        ps = _proc_stat(pid)
        doc = {"format": FORMAT, "version": 1, "host": _hostname(), "pid": pid, "started": _now_iso(),
               "token": token, "owner": self.owner, "boot_id": _boot_id(), "pid_start": None if ps is None else ps[1],
               "pid_ns": _pid_ns(), "heartbeat_interval": self.heartbeat_interval, "stale_after": self.stale_after,
               "argv": [os.path.basename(sys.argv[0])] + sys.argv[1:4] if sys.argv and sys.argv[0] else []}
        return (json.dumps(doc, indent=1) + "\n").encode()

    def _create(self, token: str) -> bool:
        """One atomic attempt to create the lock file; False if it exists."""
        data = self._document(token)
        tmp = self.run_dir / f".run.lock.{_hostname()}.{os.getpid()}.{token[:12]}"
        with guard_output(self.path):
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            try:
                os.write(fd, data)
                os.fsync(fd)
            finally:
                os.close(fd)
            try:
                try:
                    os.link(tmp, self.path)
                except FileExistsError:
                    pass
                except OSError as exc:
                    if exc.errno in _NO_LINK:
                        return self._create_exclusive(data)
                    if os.stat(tmp).st_nlink != 2:  # NFS: the link may have worked anyway
                        raise
                # the unique file's link count decides (NFS may lose the reply of a link that worked);
                # file systems that do not count links: the token in the lock file decides
                if os.stat(tmp).st_nlink == 2:
                    return True
                doc, _ = _read_lock(self.path)
                return bool(doc) and doc.get("token") == token
            finally:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass

    def _create_exclusive(self, data: bytes) -> bool:
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        return True

    def _break(self, st: LockStatus) -> bool:
        """Remove the stale lock described by ``st`` if it is still that one; True if removed."""
        brk = self.run_dir / _BREAK_FILE
        try:
            fd = os.open(brk, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                if time.time() - os.stat(brk).st_mtime > _BREAK_STALE:
                    os.unlink(brk)  # left by a taker that crashed
            except OSError:
                pass
            time.sleep(0.05)
            return False
        try:
            os.write(fd, f"{_hostname()} {os.getpid()}\n".encode())
            os.close(fd)
            doc, now = _read_lock(self.path)
            if now is None:
                return False
            same = now.st_mtime_ns == st.mtime_ns and (doc or {}).get("token") == st.token
            if not same:
                return False  # replaced or refreshed meanwhile: judge again
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                return False
            return True
        finally:
            try:
                os.unlink(brk)
            except OSError:
                pass

    def _start_heartbeat(self) -> None:
        if not self.heartbeat_interval:
            return
        self._stop.clear()
        interval = float(self.heartbeat_interval)

        def beat() -> None:
            while not self._stop.wait(interval):
                if not self.heartbeat():
                    return

        self._thread = threading.Thread(target=beat, name=f"rheodem-lock-heartbeat {self.run_dir.name}",
                                        daemon=True)
        self._thread.start()

    def _stop_heartbeat(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._thread = None


# ---------------------------------------------------------------------- for `rheodem info`
def describe_activity(run_dir: str | Path, status: str | None = None) -> str:
    """One line for ``rheodem info``: is the run being worked on?

    Args:
        run_dir: the run directory.
        status: ``run.json``'s ``"status"`` (None: not known).

    Returns:
        ``"finished"``; ``"running (pid 4242 on node17, since ...)"`` only while a live
        process holds the lock; otherwise ``"<status> (no live process; last checkpoint
        at step N, t = ..., written ...)"`` where ``<status>`` is ``stopped`` for a run
        that ``run.json`` still calls running, else its status (``interrupted``, ``failed``).
    """
    from rheodem.storage.checkpoint import CheckpointStore

    run_dir = Path(run_dir)
    st = lock_status(run_dir)
    if st.running:
        extra = "" if st.alive else f"; {st.reason}"
        return f"running ({st.describe()}{extra})"
    if status == "finished":
        return "finished"
    info = CheckpointStore(run_dir).peek()
    if info is None:
        ck = "no readable checkpoint"
    else:
        where = []
        if info.step is not None:
            where.append(f"step {info.step}")
        if info.time is not None:
            where.append(f"t = {info.time:.6g}")
        written = info.written
        if written is None:
            try:
                written = datetime.fromtimestamp(info.path.stat().st_mtime, timezone.utc).isoformat(
                    timespec="seconds")
            except OSError:
                written = None
        ck = "last checkpoint at " + (", ".join(where) or info.path.name) + (f", written {written}" if written else "")
    label = "stopped" if status in (None, "running") else status
    return f"{label} (no live process; {ck})"
