"""Safe file output: atomic replacement, fsync, and errors that name the path.

Every file of a run directory is either *replaced* atomically (write a temporary
file in the same directory, flush, ``fsync``, ``rename`` over the target, ``fsync``
the directory) or *appended* and cut back on resume (see
:mod:`rheodem.storage.integrity`). So a crash, a kill or a full disk never leaves a
half-written file in place of a good one.

Writes that fail because the disk is full, the quota is exceeded, the file system
is read-only or permissions are missing raise :class:`OutputError`, which names
the path and says what to do; the file being replaced is left untouched, so the
run stays resumable from its last checkpoint.

See Also:
    :mod:`rheodem.storage.checkpoint` (checkpoint generations), :mod:`rheodem.storage.integrity`
    (repair of appended files on resume).
"""

from __future__ import annotations

import errno
import os
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["OUTPUT_ERRNOS", "OutputError", "output_error", "guard_output", "fsync_directory",
           "atomic_write_bytes", "atomic_write_text", "check_writable", "temporary_path"]

#: errno values that mean "this output cannot be written here" (not a bug of the program).
OUTPUT_ERRNOS: dict[int, str] = {
    errno.ENOSPC: "no space left on the device",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EFBIG: "file too large for the file system",
}
if hasattr(errno, "EDQUOT"):
    OUTPUT_ERRNOS[errno.EDQUOT] = "disk quota exceeded"

_DEFAULT_HINT = ("free space (or fix the permissions / mount the file system read-write) and resume "
                 "the run with --resume: it continues from its last checkpoint")


class OutputError(OSError):
    """A run's output could not be written: disk full, quota, read-only or no permission.

    Subclass of :class:`OSError` (``errno``, ``strerror`` and ``filename`` are set), so
    code that handles ``OSError`` keeps working.

    Args:
        path: the file or directory that could not be written.
        reason: what went wrong, in words (``"no space left on the device"``).
        err: the errno value, if known.
        hint: what to do (default: free space / fix permissions, then ``--resume``).

    Attributes:
        path: as given (a :class:`~pathlib.Path`).
        reason, hint: as given.
    """

    def __init__(self, path: str | Path, reason: str, err: int | None = None, hint: str | None = None):
        self.path = Path(path)
        self.reason = reason
        self.hint = _DEFAULT_HINT if hint is None else hint
        super().__init__(err if err is not None else 0, reason, str(self.path))

    def __str__(self) -> str:
        return f"cannot write {self.path}: {self.reason}; {self.hint}"

    def __reduce__(self):  # picklable (dask sends exceptions between processes)
        return (type(self), (self.path, self.reason, self.errno or None, self.hint))


def output_error(exc: OSError, path: str | Path | None = None) -> OutputError | None:
    """The :class:`OutputError` for ``exc`` if it is a disk-full / read-only / permission
    error, else None. ``path`` names the file when ``exc`` does not (``exc.filename``
    wins when set)."""
    if isinstance(exc, OutputError):
        return exc
    if exc.errno not in OUTPUT_ERRNOS:
        return None
    where = exc.filename if exc.filename else path
    if where is None:
        where = "?"
    return OutputError(where, f"{OUTPUT_ERRNOS[exc.errno]} ({exc.strerror or os.strerror(exc.errno)})",
                       exc.errno)


@contextmanager
def guard_output(path: str | Path) -> Iterator[None]:
    """Turn disk-full / read-only / permission errors raised inside the block into
    :class:`OutputError` naming ``path`` (other exceptions pass unchanged).

    Example::

        with guard_output(run_dir / "stress.csv"):
            log.append(rows)
    """
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        err = output_error(exc, path)
        if err is None:
            raise
        raise err from exc


def temporary_path(path: str | Path) -> Path:
    """A unique temporary name next to ``path`` (same directory, so ``rename`` is atomic)."""
    path = Path(path)
    return path.with_name(f"{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")


def fsync_directory(directory: str | Path) -> None:
    """``fsync`` a directory so that a rename in it survives a power loss.

    Silently does nothing where directories cannot be opened or synced (Windows,
    some network file systems).
    """
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(directory, flags)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _unlink_quietly(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def atomic_write_bytes(path: str | Path, data: bytes, *, fsync: bool = True) -> None:
    """Replace ``path`` by ``data`` atomically (temporary file, fsync, rename, fsync dir).

    On failure the temporary file is removed and ``path`` keeps its old content.

    Raises:
        OutputError: disk full, quota, read-only file system or no permission.
    """
    path = Path(path)
    tmp = temporary_path(path)
    with guard_output(path):
        try:
            with open(tmp, "xb") as fh:
                fh.write(data)
                fh.flush()
                if fsync:
                    os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            _unlink_quietly(tmp)
            raise
    if fsync:
        fsync_directory(path.parent)


def atomic_write_text(path: str | Path, text: str, *, fsync: bool = True) -> None:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


def check_writable(directory: str | Path) -> None:
    """Check, before any work, that files can be created in ``directory`` (created if needed).

    Writes and removes a small probe file, so a read-only mount, a missing permission
    or a full disk is reported at the start instead of at the first checkpoint.

    Raises:
        OutputError: naming ``directory`` (or the probe file) and the reason.
    """
    directory = Path(directory)
    with guard_output(directory):
        directory.mkdir(parents=True, exist_ok=True)
    probe = temporary_path(directory / ".write-probe")
    with guard_output(directory):
        try:
            with open(probe, "xb") as fh:
                fh.write(b"rheodem write probe\n")
                fh.flush()
                os.fsync(fh.fileno())
        finally:
            _unlink_quietly(probe)
