"""Van der Waals attraction (regularised).

For ``h <= cutoff`` (default 0.2 a), force on i by j:

    F = A abar n / (12 (h^2 + eps^2)),   h set to 0 on overlap,  eps = epsilon * abar

with ``A`` the Hamaker constant [mu_f a^3 / time in code units] and ``epsilon`` = 0.1 by
default. An adhesive suspension has both this and the repulsion. The adhesive force
scale ``F_a = A abar / (12 <h>^2 + 12 eps^2)`` uses the measured median gap, so
Sr_attr is an output of the analysis. Stresslet ``F r``.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def attraction_magnitude(h, abar, hamaker, eps_rel):
    """Magnitude along n of the attractive force on i (positive: pulls i toward j)."""
    he = h if h > 0.0 else 0.0
    eps = eps_rel * abar
    return hamaker * abar / (12.0 * (he * he + eps * eps))
