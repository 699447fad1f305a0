"""Stress samples -> ``stress.csv`` (summary) and ``stress_tensors.csv`` (full tensors).

Rows are appended chunk by chunk (written through to the operating system at once, so a
killed process loses none of them) and fsynced before the checkpoint that follows them
(:meth:`StressLog.sync`), so every row before a checkpoint is on disk. A kill, a crash or a full
disk can leave a cut-off or garbage tail after the last checkpoint; on resume
:func:`rheodem.storage.integrity.repair_outputs` cuts the files back to the checkpoint (and
refuses damage before it) before :meth:`StressLog.open` appends to them again.
Write failures (disk full, read-only, permissions) raise
:class:`rheodem.storage.safeio.OutputError` naming the file. See docs/OUTPUTS.md for the columns.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rheodem.model.forces.pairs import CONTRIBUTIONS
from rheodem.integrators.samples import D_COS, D_FLAG, D_SIN, N_HEAD, N_STRESS_END
from rheodem.storage.safeio import atomic_write_text, guard_output

COMPONENTS = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz")
STAT_COLUMNS = ("n_pairs", "n_contacts", "n_frictional", "mean_overlap", "max_overlap")
SUMMARY_COLUMNS = (
    ("step", "t", "strain", "strain_total", "rate", "sxx", "syy", "szz", "sxy", "sxz", "syz")
    + tuple(f"sxy_{c}" for c in CONTRIBUTIONS) + STAT_COLUMNS
)
#: Dense output (``[output] sample_times = "interpolated"``): the flag of an interpolated row,
#: and in oscillatory shear the exact integrals over the row's interval ``(t_previous, t]``
#: of each contribution's Sxy times cos(omega t) and sin(omega t) [stress x time].
DENSE_FLAG_COLUMN = "interpolated"
DENSE_INTEGRAL_COLUMNS = tuple(f"int_cos_sxy_{c}" for c in CONTRIBUTIONS) + tuple(f"int_sin_sxy_{c}"
                                                                                   for c in CONTRIBUTIONS)
TENSOR_COLUMNS = ("step", "t") + tuple(f"{c}_{m}" for c in CONTRIBUTIONS for m in COMPONENTS)


def split_samples(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn raw sample rows (kernel layout) into summary and tensor tables."""
    head = rows[:, :N_HEAD]
    tens = rows[:, N_HEAD:N_HEAD + 54].reshape(-1, 6, 3, 3)
    stats = rows[:, N_HEAD + 54:N_STRESS_END].copy()
    total = tens.sum(axis=1)
    sym = 0.5 * (total + np.swapaxes(total, 1, 2))
    six = np.stack([sym[:, 0, 0], sym[:, 1, 1], sym[:, 2, 2], sym[:, 0, 1], sym[:, 0, 2], sym[:, 1, 2]], axis=1)
    sxy_c = 0.5 * (tens[:, :, 0, 1] + tens[:, :, 1, 0])  # symmetrised, so they add up to sxy
    n_con = stats[:, 2]
    mean_ov = np.where(n_con > 0, stats[:, 3] / np.maximum(n_con, 1), 0.0)
    stats_out = np.column_stack([stats[:, 0], stats[:, 1], stats[:, 2], mean_ov, stats[:, 4]])
    summary = np.column_stack([head, six, sxy_c, stats_out])
    tensors = np.column_stack([head[:, :2], tens.reshape(len(rows), 54)])
    return summary, tensors


class StressLog:
    """Appends stress samples to the two CSV files of a run directory.

    Args:
        run_dir: the run directory.
        extra_columns: columns appended to ``stress.csv`` after the standard ones (a protocol
            of segments: ``("segment",)``), given with each :meth:`append`.
        dense: ``None`` (exact sample times), ``"steady"`` (dense output: the column
            ``interpolated``) or ``"oscillatory"`` (and the integral columns
            :data:`DENSE_INTEGRAL_COLUMNS`), written after the standard columns.

    Attributes:
        rows: data rows in each file (the same in both), for the checkpoint's record.
        columns: the header of ``stress.csv``.
    """

    def __init__(self, run_dir: Path, extra_columns: tuple[str, ...] = (), dense: str | None = None):
        self.summary_path = run_dir / "stress.csv"
        self.tensor_path = run_dir / "stress_tensors.csv"
        self.rows = 0
        self.extra_columns = tuple(extra_columns)
        if dense not in (None, "steady", "oscillatory"):
            raise ValueError(f"dense must be None, 'steady' or 'oscillatory', got {dense!r}")
        self._dense = dense
        self.dense_columns: tuple[str, ...] = () if dense is None else (
            (DENSE_FLAG_COLUMN,) + (DENSE_INTEGRAL_COLUMNS if dense == "oscillatory" else ()))
        self.columns = SUMMARY_COLUMNS + self.dense_columns + self.extra_columns
        self._unsynced = False

    def open(self, resume: bool = False, rows: int = 0) -> None:
        """Fresh run (``resume=False``): create both files with their headers. Resume: the
        files were repaired up to the checkpoint (:func:`rheodem.storage.integrity.repair_outputs`)
        and hold ``rows`` data rows each; new rows are appended after them (nothing is cut).

        Raises:
            OutputError: a file cannot be written.
        """
        if not resume:
            for path, cols in ((self.summary_path, self.columns), (self.tensor_path, TENSOR_COLUMNS)):
                atomic_write_text(path, ",".join(cols) + "\n")
            self.rows = 0
        else:
            for path in (self.summary_path, self.tensor_path):
                if not path.exists():
                    raise FileNotFoundError(f"{path}: missing (repair the outputs before opening the log)")
            self.rows = int(rows)

    def append(self, rows: np.ndarray, extra: dict[str, np.ndarray] | None = None) -> None:
        """Append sample rows (kernel layout) to both files, flushed to the operating system
        (:meth:`sync` puts them on disk); ``extra`` holds one array per extra column
        (``extra_columns``).

        Raises:
            OutputError: disk full, read-only or no permission (names the file); the rows
                of this call may be partly written -- they lie after the last checkpoint and
                are dropped on resume.
        """
        if len(rows) == 0:
            return
        summary, tensors = split_samples(rows)
        if self._dense == "steady":
            summary = np.column_stack([summary, rows[:, D_FLAG]])
        elif self._dense == "oscillatory":
            summary = np.column_stack([summary, rows[:, D_FLAG], rows[:, D_COS:D_SIN + 6]])
        if self.extra_columns:
            summary = np.column_stack([summary] + [np.asarray(extra[c], dtype=float) for c in self.extra_columns])
        for path, table in ((self.summary_path, summary), (self.tensor_path, tensors)):
            text = format_rows(table)
            with guard_output(path):
                with path.open("a") as fh:
                    fh.write(text)
        self.rows += len(rows)
        self._unsynced = True

    def sync(self) -> None:
        """fsync both files (before a checkpoint records their row count): one pair of
        fsyncs per checkpoint rather than per chunk, which cost ~3 % of a short-step run.

        Raises:
            OutputError: the files cannot be synced (names the file).
        """
        if not self._unsynced:
            return
        for path in (self.summary_path, self.tensor_path):
            with guard_output(path):
                with path.open("a") as fh:
                    os.fsync(fh.fileno())
        self._unsynced = False


def format_rows(table: np.ndarray) -> str:
    """CSV text of a sample table: the first column as an integer (the step), the others with
    ``%.16g``; one %-format of the whole table (a per-value f-string cost ~2 us a value)."""
    n_rows, n_cols = table.shape
    if n_rows == 0:
        return ""
    line = "%d" + ",%.16g" * (n_cols - 1) + "\n"
    return (line * n_rows) % tuple(table.ravel().tolist())
