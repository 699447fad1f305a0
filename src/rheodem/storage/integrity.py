"""Repair of a run's appended outputs on resume: cut back to the checkpoint, refuse damage before it.

``stress.csv``, ``stress_tensors.csv`` and ``trajectory.gsd`` grow while a run goes
on; a checkpoint is written *after* the rows and frames before it were flushed and
fsynced. So on resume everything up to the checkpoint time ``t_ckpt`` must be
intact, and anything after it -- rows or frames of the lost chunk, a line cut off
by a kill, zero bytes left by a crash, garbage -- is simply dropped (and counted).

CSV files (:func:`repair_csv`): the header, then whole lines of numbers. A row is
*valid* when it ends with a newline, has the header's column count, every field
parses as a finite number, and its ``t`` (and ``step``) does not decrease. The
repaired file keeps the header and the valid rows with ``t <= t_ckpt``; it is cut
at the first row past the checkpoint or at the first damaged row when no valid row
with ``t <= t_ckpt`` follows it. It is an error (:class:`OutputDamageError`, naming
the file, the line and what to do) when

- the file is missing, empty, or its header is damaged or not the expected one;
- a damaged row is followed by valid rows up to the checkpoint (damage before it);
- a row with ``t <= t_ckpt`` has a ``step`` beyond the checkpoint's (another run's file);
- ``expected_rows`` is given (the number of rows written when the checkpoint was
  saved) and the kept rows are fewer or more: rows before the checkpoint are missing.

The file is cut back with ``truncate`` (one atomic size change; no copy of a
possibly large file) and fsynced.

Trajectory (:func:`repair_trajectory`): frames are kept while
``log/rheodem/time <= t_ckpt`` (files without that log: ``configuration.step <=
step_ckpt``). A kill or a full disk during an append leaves GSD's index intact
(the partial frame is not indexed, or its data cannot be read and it is dropped);
a cut that reaches the index block (an interrupted copy of the file) makes the file
unopenable: damage before the checkpoint. The repaired file is written atomically (temporary file, chunk-by-chunk
copy of the kept frames, fsync, rename). GSD has no checksums: damage inside frame
data goes unnoticed; what is detected is a file that does not open, an index or
frame that cannot be read, and times that decrease. Damage before the checkpoint
raises :class:`OutputDamageError`, or, with ``on_damage="restart"``, moves the file
aside to ``trajectory.damaged.gsd`` with a note so that the driver starts a fresh
trajectory at the checkpoint. A *missing* trajectory is not an error (the user may
have moved a damaged one aside): a fresh one starts at the checkpoint, with a note.

(Over 500 lines, one concern: checking and repairing a run's outputs against its checkpoint, file
format by file format.)
"""

from __future__ import annotations

import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from rheodem.storage.safeio import atomic_write_text, fsync_directory, guard_output, temporary_path

__all__ = ["OutputDamageError", "RepairReport", "repair_csv", "repair_trajectory", "repair_outputs",
           "TIME_LOG", "RESTART_HINT"]

TIME_LOG = "log/rheodem/time"
RESTART_HINT = ("the data before the checkpoint cannot be restored: remove the run directory and rerun "
                "without --resume (or put back an intact copy of the file)")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*")
_BATCH = 20000  # rows per vectorised validation batch


class OutputDamageError(RuntimeError):
    """An output file of a run is damaged before its checkpoint (or missing).

    Attributes:
        path: the file; reason: what is wrong; line: 1-based line of a CSV file
        (header = 1) or None; frame: 0-based frame of a trajectory or None; hint: what to do.
    """

    def __init__(self, path: str | Path, reason: str, *, line: int | None = None, frame: int | None = None,
                 hint: str = RESTART_HINT):
        self.path = Path(path)
        self.reason = reason
        self.line = line
        self.frame = frame
        self.hint = hint
        where = f" line {line}" if line is not None else (f" frame {frame}" if frame is not None else "")
        super().__init__(f"{self.path}{where}: {reason}; {hint}")

    def __reduce__(self):
        return (_rebuild_damage, (self.path, self.reason, self.line, self.frame, self.hint))


def _rebuild_damage(path, reason, line, frame, hint):
    return OutputDamageError(path, reason, line=line, frame=frame, hint=hint)


@dataclass
class RepairReport:
    """What :func:`repair_csv` / :func:`repair_trajectory` did to one file.

    Attributes:
        path: the file.
        kept: data rows (CSV) or frames (GSD) kept.
        dropped: lines or frames removed (all after the checkpoint).
        last_t, last_step: of the last kept row or frame (None if none).
        changed: the file was rewritten, cut back or created.
        missing: the file did not exist.
        restarted: a damaged trajectory was moved aside (``moved_to``); start a fresh one.
        notes: human-readable remarks (for warnings in run.json or on the console).
    """

    path: Path
    kept: int = 0
    dropped: int = 0
    last_t: float | None = None
    last_step: int | None = None
    changed: bool = False
    missing: bool = False
    restarted: bool = False
    moved_to: Path | None = None
    notes: list[str] = field(default_factory=list)


def _limit(t_ckpt: float) -> float:
    """``t <= t_ckpt`` up to the round-off of 16-digit CSV output."""
    return t_ckpt + 1e-12 * max(abs(t_ckpt), 1e-300)


# ---------------------------------------------------------------------- CSV
def _parse_header(raw: bytes, path: Path, columns: Sequence[str] | None) -> list[str]:
    if not raw:
        raise OutputDamageError(path, "is empty (no header)", line=1)
    if not raw.endswith(b"\n"):
        raise OutputDamageError(path, "header is cut off (no newline)", line=1)
    try:
        names = raw.decode("ascii").rstrip("\r\n").split(",")
    except UnicodeDecodeError:
        raise OutputDamageError(path, "header is damaged (not text)", line=1) from None
    if not all(_NAME.fullmatch(n) for n in names):
        raise OutputDamageError(path, "header is damaged (not a list of column names)", line=1)
    if columns is not None and names != list(columns):
        raise OutputDamageError(path, f"header has {len(names)} columns that are not the expected {len(columns)} "
                                      f"({', '.join(list(columns)[:4])}, ...): written by another version "
                                      "of rheodem, or not this run's file", line=1)
    return names


def _quick(line: bytes, ncols: int, it: int, is_: int | None) -> tuple[float, float | None] | str:
    """(t, step) of a row, or why it is not a valid row (cheap: two fields parsed)."""
    if not line.endswith(b"\n"):
        return "is cut off (no newline: the write was interrupted)"
    n = line.count(b",") + 1
    if n != ncols:
        return f"has {n} fields, the header has {ncols}"
    try:
        fields = line.decode("ascii").split(",")
        t = float(fields[it])
        step = None if is_ is None else float(fields[is_])
    except (UnicodeDecodeError, ValueError):
        return "is not a row of numbers"
    if not math.isfinite(t) or (step is not None and not math.isfinite(step)):
        return "holds a non-finite t or step"
    return t, step


def _validate(lines: list[bytes], first_line: int, ncols: int) -> tuple[int, str] | None:
    """Full check of rows already known to have the right field count: every field a
    finite number. Returns (line, reason) of the first bad one."""
    text = b"".join(lines).decode("ascii", errors="replace")
    try:
        arr = np.loadtxt(io.StringIO(text), delimiter=",", dtype=np.float64, ndmin=2)
        ok = np.isfinite(arr).all(axis=1) if arr.shape[1] == ncols else None
    except ValueError:
        ok = None
    if ok is not None and ok.all():
        return None
    for k, line in enumerate(lines):  # slow path: find the row
        try:
            vals = [float(x) for x in line.decode("ascii").split(",")]
        except (UnicodeDecodeError, ValueError):
            return first_line + k, "is not a row of numbers"
        if not all(math.isfinite(v) for v in vals):
            return first_line + k, "holds a non-finite value"
    return None


def repair_csv(path: str | Path, t_ckpt: float, *, step_ckpt: int | None = None,
               columns: Sequence[str] | None = None, expected_rows: int | None = None,
               t_column: str = "t", step_column: str | None = "step") -> RepairReport:
    """Cut a stress CSV back to the checkpoint at time ``t_ckpt``; raise for damage before it.

    Args:
        path: ``stress.csv`` or ``stress_tensors.csv``.
        t_ckpt: time of the checkpoint.
        step_ckpt: step of the checkpoint (rows with ``t <= t_ckpt`` must have
            ``step <= step_ckpt``; None: not checked).
        columns: the expected header (None: any well-formed header).
        expected_rows: data rows the file held when the checkpoint was written (None:
            unknown; then a damaged tail is assumed to lie after the checkpoint).
        t_column, step_column: column names of time and step (``step_column=None``: none).

    Returns:
        A :class:`RepairReport` (``dropped`` counts removed lines).

    Raises:
        OutputDamageError: see the module docstring.
        OutputError: the file cannot be cut back (read-only, ...).
    """
    path = Path(path)
    limit = _limit(t_ckpt)
    report = RepairReport(path)
    if not path.exists():
        if expected_rows == 0 and columns is not None:
            atomic_write_text(path, ",".join(columns) + "\n")
            report.missing = report.changed = True
            report.notes.append(f"{path.name} was missing; recreated (no rows before the checkpoint)")
            return report
        raise OutputDamageError(path, "is missing")
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.readline()
        if not header and expected_rows == 0 and columns is not None:
            atomic_write_text(path, ",".join(columns) + "\n")
            report.changed = True
            report.notes.append(f"{path.name} was empty; header rewritten")
            return report
        names = _parse_header(header, path, columns)
        ncols = len(names)
        if t_column not in names:
            raise OutputDamageError(path, f"has no {t_column!r} column", line=1)
        it = names.index(t_column)
        is_ = names.index(step_column) if step_column is not None and step_column in names else None
        offset = len(header)
        kept_end = offset
        last_t = last_step = None
        kept = 0
        line_no = 1
        first_bad: tuple[int, str] | None = None
        batch: list[bytes] = []
        batch_first = 2
        cut_at_line: int | None = None
        for line in fh:
            line_no += 1
            offset += len(line)
            q = _quick(line, ncols, it, is_)
            if isinstance(q, tuple):
                t, step = q
                if last_t is not None and t < last_t:
                    q = f"has t = {t:.16g} after t = {last_t:.16g} (time goes backwards)"
                elif last_step is not None and step is not None and step < last_step:
                    q = f"has step {step:.0f} after step {last_step:.0f} (steps go backwards)"
            if first_bad is None:
                if isinstance(q, str):
                    first_bad = (line_no, q)
                    continue
                t, step = q
                if t > limit:
                    cut_at_line = line_no
                    break
                if step_ckpt is not None and step is not None and step > step_ckpt:
                    raise OutputDamageError(path, f"has step {step:.0f} at t = {t:.16g} <= t_ckpt = {t_ckpt:.16g}, "
                                                  f"beyond the checkpoint's step {step_ckpt}: not this run's file "
                                                  "(another run or configuration?)", line=line_no)
                kept += 1
                kept_end = offset
                last_t, last_step = t, step
                batch.append(line)
                if len(batch) >= _BATCH:
                    bad = _validate(batch, batch_first, ncols)
                    if bad is not None:
                        raise OutputDamageError(path, f"row {bad[1]}, before the checkpoint (t = {t_ckpt:.6g})",
                                                line=bad[0])
                    batch, batch_first = [], line_no + 1
            else:
                if isinstance(q, tuple) and q[0] <= limit:
                    raise OutputDamageError(path, f"row {first_bad[1]}, and valid rows up to the checkpoint "
                                                  f"(t = {t_ckpt:.6g}) follow it: damage before the checkpoint",
                                            line=first_bad[0])
                if isinstance(q, tuple):
                    break  # rows after the checkpoint: everything from first_bad on goes
        if batch:
            bad = _validate(batch, batch_first, ncols)
            if bad is not None:
                raise OutputDamageError(path, f"row {bad[1]}, before the checkpoint (t = {t_ckpt:.6g})", line=bad[0])
    if expected_rows is not None and kept != expected_rows:
        what = (f"holds {kept} rows up to the checkpoint (t = {t_ckpt:.6g}), the checkpoint was written after "
                f"{expected_rows}")
        if first_bad is not None and kept < expected_rows:
            what += f"; line {first_bad[0]} {first_bad[1]}"
        raise OutputDamageError(path, what + (": rows before the checkpoint are missing" if kept < expected_rows
                                              else ": not this run's file?"))
    report.kept, report.last_t = kept, last_t
    report.last_step = None if last_step is None else int(last_step)
    if kept_end < size:
        dropped = _count_lines_after(path, kept_end)
        with guard_output(path):
            os.truncate(path, kept_end)
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        report.dropped = dropped
        report.changed = True
        why = f"from line {first_bad[0]} ({first_bad[1]})" if first_bad is not None and (
            cut_at_line is None or first_bad[0] < cut_at_line) else "after the checkpoint"
        report.notes.append(f"{path.name}: dropped {dropped} line(s) {why} (t > {t_ckpt:.6g} or damaged tail)")
    return report


def _count_lines_after(path: Path, offset: int) -> int:
    n = 0
    tail = False
    with open(path, "rb") as fh:
        fh.seek(offset)
        while True:
            buf = fh.read(1 << 20)
            if not buf:
                break
            n += buf.count(b"\n")
            tail = not buf.endswith(b"\n")
    return n + (1 if tail else 0)


# ---------------------------------------------------------------------- GSD
def _moved_aside(path: Path) -> Path:
    target = path.with_name(path.stem + ".damaged" + path.suffix)
    k = 2
    while target.exists():
        target = path.with_name(f"{path.stem}.damaged-{k}{path.suffix}")
        k += 1
    return target


def _frame_value(f, i: int, name: str, frame0: float | None) -> float | None:
    if f.chunk_exists(i, name):
        v = np.asarray(f.read_chunk(i, name)).ravel()
        if v.size == 0:
            raise ValueError(f"empty {name} chunk")
        return float(v[0])
    return frame0


def repair_trajectory(path: str | Path, t_ckpt: float, *, step_ckpt: int | None = None,
                      expected_frames: int | None = None,
                      on_damage: Literal["error", "restart"] = "error") -> RepairReport:
    """Keep the frames of ``trajectory.gsd`` up to the checkpoint; raise (or move the file
    aside) for damage before it.

    Args:
        path: the trajectory.
        t_ckpt: checkpoint time (frames with ``log/rheodem/time <= t_ckpt`` are kept).
        step_ckpt: checkpoint step: used for files without the time log
            (``configuration.step <= step_ckpt``) and as a cross-check.
        expected_frames: frames written before the checkpoint (None: unknown).
        on_damage: ``"error"`` (default) raises :class:`OutputDamageError`; ``"restart"``
            renames the file to ``trajectory.damaged.gsd`` (``-2``, ... if taken) and
            returns ``restarted=True``: the caller then starts a fresh trajectory.

    Returns:
        A :class:`RepairReport` (``dropped`` counts removed frames). After it the file,
        if it exists, holds exactly the kept frames: open it with
        ``gsd.hoomd.open(path, "r+")`` and append.
    """
    import gsd.fl

    path = Path(path)
    report = RepairReport(path)
    if not path.exists():
        report.missing = True
        report.notes.append(f"{path.name} is missing: a fresh trajectory starts at the checkpoint "
                            "(frames before it are not available)")
        return report

    def damaged(reason: str, frame: int | None = None) -> RepairReport:
        if on_damage == "restart":
            target = _moved_aside(path)
            with guard_output(path):
                os.replace(path, target)
            fsync_directory(path.parent)
            report.restarted = report.changed = True
            report.moved_to = target
            report.notes.append(f"{path.name} {reason}" + (f" (frame {frame})" if frame is not None else "")
                                + f"; moved to {target.name}, a fresh trajectory starts at the checkpoint")
            return report
        raise OutputDamageError(path, reason, frame=frame, hint=(
            "frames before the checkpoint cannot be recovered: to continue with a fresh trajectory from the "
            f"checkpoint, move it aside (mv {path.name} {path.stem}.damaged{path.suffix}) and resume again; "
            "or remove the run directory and rerun without --resume"))

    limit = _limit(t_ckpt)
    try:
        f = gsd.fl.open(str(path), "r")
    except Exception as exc:  # noqa: BLE001 -- gsd raises RuntimeError, OSError, UnicodeDecodeError, ...
        return damaged(f"does not open ({type(exc).__name__}: {exc})")
    try:
        names = list(f.find_matching_chunk_names(""))
        use_time = TIME_LOG in names
        if not use_time and step_ckpt is None:
            return damaged("has no rheodem/time log and no checkpoint step was given to compare frames with")
        n = f.nframes
        keep = 0
        last_t = last_step = None
        first_bad: tuple[int, str] | None = None
        t0 = s0 = None
        for i in range(n):
            try:
                t = _frame_value(f, i, TIME_LOG, t0) if use_time else None
                s = _frame_value(f, i, "configuration/step", s0 if i > 0 else 0.0)
                if i == 0:
                    t0, s0 = t, s
                if use_time and (t is None or not math.isfinite(t)):
                    raise ValueError("no finite time")
                key = t if use_time else s
                prev = last_t if use_time else last_step
                if prev is not None and key < prev:
                    raise ValueError(f"time goes backwards ({key:.16g} after {prev:.16g})")
            except Exception as exc:  # noqa: BLE001
                if first_bad is None:
                    first_bad = (i, f"cannot be read ({type(exc).__name__}: {exc})")
                continue
            before = (t <= limit) if use_time else (s <= step_ckpt)
            if first_bad is not None:
                if before:
                    return damaged(f"frame {first_bad[0]} {first_bad[1]}, and frames up to the checkpoint follow it",
                                   first_bad[0])
                break
            if not before:
                break
            if use_time and step_ckpt is not None and s is not None and s > step_ckpt:
                return damaged(f"frame {i} has step {s:.0f} at t = {t:.16g} <= t_ckpt, beyond the checkpoint's step "
                               f"{step_ckpt}: not this run's file", i)
            keep = i + 1
            last_t, last_step = t, s
        if expected_frames is not None and keep != expected_frames:
            return damaged(f"holds {keep} frames up to the checkpoint, the checkpoint was written after "
                           f"{expected_frames}" + (f" (frame {first_bad[0]} {first_bad[1]})" if first_bad else ""))
        report.kept = keep
        report.last_t = last_t
        report.last_step = None if last_step is None else int(last_step)
        report.dropped = n - keep
        if keep == n:
            return report
        tmp = temporary_path(path)
        try:
            with guard_output(tmp):
                with gsd.fl.open(str(tmp), "x", application=f.application, schema=f.schema,
                                 schema_version=list(f.schema_version)) as g:
                    for i in range(keep):
                        for name in names:
                            if f.chunk_exists(i, name):
                                try:
                                    data = f.read_chunk(i, name)
                                except Exception as exc:  # noqa: BLE001
                                    raise _FrameUnreadable(i, name, exc) from None
                                g.write_chunk(name, data)
                        g.end_frame()
                fd = os.open(tmp, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        except _FrameUnreadable as bad:
            tmp.unlink(missing_ok=True)
            return damaged(f"frame {bad.frame} (before the checkpoint) cannot be read: chunk {bad.name} "
                           f"({type(bad.exc).__name__}: {bad.exc})", bad.frame)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    finally:
        f.close()
    with guard_output(path):
        os.replace(tmp, path)
    fsync_directory(path.parent)
    report.changed = True
    report.notes.append(f"{path.name}: kept {keep} frame(s), dropped {n - keep} after the checkpoint"
                        + (" or unreadable" if first_bad is not None else ""))
    return report


class _FrameUnreadable(Exception):
    def __init__(self, frame: int, name: str, exc: BaseException):
        super().__init__(frame, name)
        self.frame, self.name, self.exc = frame, name, exc


# ---------------------------------------------------------------------- all of a run
def repair_outputs(run_dir: str | Path, t_ckpt: float, step_ckpt: int | None = None, *,
                   expected_rows: int | None = None, expected_frames: int | None = None,
                   summary_columns: Sequence[str] | None = None, tensor_columns: Sequence[str] | None = None,
                   trajectory_damage: Literal["error", "restart"] = "error") -> dict[str, RepairReport]:
    """Repair ``stress.csv``, ``stress_tensors.csv`` and ``trajectory.gsd`` of a run directory.

    The files are repaired one after the other; each change only drops data after the
    checkpoint, so a failure part-way leaves the directory resumable. The two CSV
    files must keep the same number of rows (they are appended together, before each
    checkpoint), which catches rows missing before the checkpoint in one of them even
    without ``expected_rows``.

    Args:
        run_dir: the run directory.
        t_ckpt, step_ckpt: time and step of the loaded checkpoint.
        expected_rows, expected_frames: counts recorded with the checkpoint, if any.
        summary_columns, tensor_columns: the expected headers (e.g.
            ``rheodem.observers.stress_log.SUMMARY_COLUMNS``), or None.
        trajectory_damage: ``on_damage`` of :func:`repair_trajectory`.

    Returns:
        ``{"stress.csv": report, "stress_tensors.csv": report, "trajectory.gsd": report}``.

    Raises:
        OutputDamageError: damage before the checkpoint (the first file found).
    """
    run_dir = Path(run_dir)
    out = {
        "stress.csv": repair_csv(run_dir / "stress.csv", t_ckpt, step_ckpt=step_ckpt, columns=summary_columns,
                                 expected_rows=expected_rows),
        "stress_tensors.csv": repair_csv(run_dir / "stress_tensors.csv", t_ckpt, step_ckpt=step_ckpt,
                                         columns=tensor_columns, expected_rows=expected_rows),
    }
    a, b = out["stress.csv"], out["stress_tensors.csv"]
    if a.kept != b.kept:
        shorter = a if a.kept < b.kept else b
        raise OutputDamageError(shorter.path, f"holds {shorter.kept} rows up to the checkpoint, "
                                              f"{(b if shorter is a else a).path.name} holds "
                                              f"{max(a.kept, b.kept)}: rows before the checkpoint are missing")
    out["trajectory.gsd"] = repair_trajectory(run_dir / "trajectory.gsd", t_ckpt, step_ckpt=step_ckpt,
                                              expected_frames=expected_frames, on_damage=trajectory_damage)
    return out
