"""Stress samples -> ``stress.csv`` (summary) and ``stress_tensors.csv`` (full tensors).

Rows are appended chunk by chunk and flushed, so a killed run leaves whole rows.
See docs/OUTPUTS.md for the columns.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rheodem.forces.pairs import CONTRIBUTIONS
from rheodem.integrators.inertial import N_HEAD

COMPONENTS = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz")
STAT_COLUMNS = ("n_pairs", "n_contacts", "n_frictional", "mean_overlap", "max_overlap")
SUMMARY_COLUMNS = (
    ("step", "t", "strain", "strain_total", "rate", "sxx", "syy", "szz", "sxy", "sxz", "syz")
    + tuple(f"sxy_{c}" for c in CONTRIBUTIONS) + STAT_COLUMNS
)
TENSOR_COLUMNS = ("step", "t") + tuple(f"{c}_{m}" for c in CONTRIBUTIONS for m in COMPONENTS)


def split_samples(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn raw sample rows (kernel layout) into summary and tensor tables."""
    head = rows[:, :N_HEAD]
    tens = rows[:, N_HEAD:N_HEAD + 54].reshape(-1, 6, 3, 3)
    stats = rows[:, N_HEAD + 54:].copy()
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
    """Appends stress samples to the two CSV files of a run directory."""

    def __init__(self, run_dir: Path):
        self.summary_path = run_dir / "stress.csv"
        self.tensor_path = run_dir / "stress_tensors.csv"

    def open(self, resume_step: int | None) -> None:
        """Create the files (fresh run) or drop rows after ``resume_step`` (resume)."""
        for path, cols in ((self.summary_path, SUMMARY_COLUMNS), (self.tensor_path, TENSOR_COLUMNS)):
            if resume_step is None or not path.exists():
                path.write_text(",".join(cols) + "\n")
            else:
                _truncate_after(path, resume_step)

    def append(self, rows: np.ndarray) -> None:
        if len(rows) == 0:
            return
        summary, tensors = split_samples(rows)
        for path, table in ((self.summary_path, summary), (self.tensor_path, tensors)):
            with path.open("a") as fh:
                for r in table:
                    fh.write(f"{int(r[0])}," + ",".join(f"{v:.16g}" for v in r[1:]) + "\n")
                fh.flush()
                os.fsync(fh.fileno())


def _truncate_after(path: Path, step: int) -> None:
    """Keep the header and whole rows with ``step <= step`` (drops a torn last line)."""
    lines = path.read_text().splitlines(keepends=True)
    keep = [lines[0]]
    ncols = lines[0].count(",")
    for line in lines[1:]:
        if not line.endswith("\n") or line.count(",") != ncols:
            break
        if int(line.split(",", 1)[0]) > step:
            break
        keep.append(line)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(keep))
    tmp.replace(path)
