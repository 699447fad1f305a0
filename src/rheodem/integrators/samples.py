"""Stress-sample rows as the kernels write them (see docs/OUTPUTS.md for the CSV columns).

A row is ``(step, t, strain, strain_total, rate)``, then the six stress contributions
(stokes, lubrication, contact normal, contact tangential, repulsion, attraction) as 3x3
tensors divided by the volume, then the pair statistics of that evaluation.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.model.forces.pairs import N_STATS

#: Columns of the head of a stress sample row.
SAMPLE_HEAD = ("step", "t", "strain", "strain_total", "rate")
N_HEAD = len(SAMPLE_HEAD)
N_SAMPLE_COLS = N_HEAD + 6 * 9 + N_STATS


def empty_rows() -> np.ndarray:
    """A block of zero sample rows."""
    return np.zeros((0, N_SAMPLE_COLS))


@nb.njit(cache=True)
def sample_row(row, step, t, strain, strain_total, rate, stress, stats, volume, phi):
    """Fill one stress-sample row: head, 6 contributions x 9 components (/V), stats.

    ``stress`` holds the pair sums of each contribution (not divided by V); its Stokes
    entry is replaced by 2 mu E_inf (1 + 2.5 phi) V, mu = 1."""
    row[0] = step
    row[1] = t
    row[2] = strain
    row[3] = strain_total
    row[4] = rate
    stress[0, :, :] = 0.0
    stress[0, 0, 1] = rate * (1.0 + 2.5 * phi) * volume
    stress[0, 1, 0] = stress[0, 0, 1]
    c = 5
    for s in range(6):
        for m in range(3):
            for n in range(3):
                row[c] = stress[s, m, n] / volume
                c += 1
    for s in range(stats.shape[0]):
        row[c] = stats[s]
        c += 1
