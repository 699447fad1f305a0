"""Electrostatic (screened) repulsion.

For ``h <= cutoff`` (default 0.2 a), force on i by j:

    F = -F_r exp(-kappa max(h, 0)) (abar / a_1) n,   abar = 2 a_i a_j / (a_i + a_j)

saturating at contact (h set to 0 on overlap). Debye length ``1/kappa`` = 0.05 a by
default; ``a_1`` = 1 is the small radius (the length unit). ``F_r`` follows from the
relative shear rate Sr_repl = b gamma_dot_ref / F_r with b = 6 pi mu a^2 c (c = 1e-3).
Stresslet ``F r``. Units: F_r [mu_f a^2 / time].
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from rheodem.sections import Config, as_config, reference_rate


@nb.njit(cache=True, inline="always")
def repulsion_magnitude(h, abar, f_r, kappa):
    """Signed magnitude along n of the repulsive force on i (negative: pushes i from j)."""
    he = h if h > 0.0 else 0.0
    return -f_r * np.exp(-kappa * he) * abar


def repulsion_force_scale(repulsion: Any, sr_prefactor: float, reference_rate: float) -> float:
    """F_r [force] of a resolved ``[repulsion]`` table: given (``force``), or from
    Sr_repl = b gamma_dot_ref / F_r with b = 6 pi mu a^2 c (``sr``); 0 when repulsion is off.

    Args:
        repulsion: the ``[repulsion]`` section (:class:`rheodem.sections.RepulsionSection`;
            ``None``: off).
        sr_prefactor: c of b = 6 pi mu a^2 c (``[groups] sr_prefactor``, 1e-3).
        reference_rate: gamma_dot (SS) or gamma0 omega (OS) [1/time].
    """
    if repulsion is None:
        return 0.0
    if repulsion.force is not None:
        return float(repulsion.force)
    return 6.0 * math.pi * sr_prefactor * reference_rate / repulsion.sr


def repulsion_force(cfg: Config | dict[str, Any]) -> float:
    """F_r [force] of a resolved configuration (0 without repulsion): ``[repulsion]``,
    ``[groups] sr_prefactor`` and the reference rate of ``[flow]``."""
    config = as_config(cfg)
    if config.repulsion is None:
        return 0.0
    return repulsion_force_scale(config.repulsion, config.groups.sr_prefactor, reference_rate(config))
