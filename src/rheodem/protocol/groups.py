"""Derived dimensionless groups of a run (reported in every run's metadata).

- Stokes number St = rho gamma_dot a^2 / mu (inertial runs; << 1 for the overdamped regime).
- Stiffness-scaled rate gamma_dot a / sqrt(k_n / (rho a)) (<~ 1e-4: hard spheres).
- Friction-scaled rate 6 pi mu a^2 gamma_dot / F_CL (infinite when F_CL = 0).
- Sr_repl = b gamma_dot_ref / F_r with b = 6 pi mu a^2 c, c = sr_prefactor (1e-3).
- Attraction: its force at contact A a / (12 eps^2); Sr_attr needs the measured median
  gap and is an output of the analysis.

gamma_dot_ref is the shear rate (SS) or gamma0 omega (OS, the largest rate).
"""

from __future__ import annotations

import math
from typing import Any

from rheodem.model.forces.repulsion import repulsion_force
from rheodem.sections import Config, as_config, reference_rate

__all__ = ["ST_LIMIT", "STIFFNESS_LIMIT", "derived_groups", "json_safe", "regime_warnings", "repulsion_force"]

#: Above these the run leaves the overdamped / hard-sphere regime.
ST_LIMIT = 1e-2
STIFFNESS_LIMIT = 1e-4


def derived_groups(cfg: Config | dict[str, Any]) -> dict[str, Any]:
    """Dimensionless groups of a resolved configuration (a = 1, mu = 1): reads ``[flow]`` (the
    reference rate), ``[integrator] type, density``, ``[contact] kn, critical_load``,
    ``[groups] sr_prefactor``, ``[repulsion]`` and ``[attraction]``."""
    config = as_config(cfg)
    rate = reference_rate(config)
    rho = config.integrator.density
    kn = config.contact.kn
    f_cl = config.contact.critical_load
    c = config.groups.sr_prefactor
    b = 6.0 * math.pi * c
    f_r = repulsion_force(config)
    att = config.attraction
    out: dict[str, Any] = {
        "reference_rate": rate,
        "sr_prefactor": c,
        "stokes_number": rho * rate if config.integrator.type == "inertial" else 0.0,
        "stiffness_scaled_rate": rate / math.sqrt(kn / rho),
        "friction_scaled_rate": (6.0 * math.pi * rate / f_cl) if f_cl > 0 else math.inf,
        "repulsion_force": f_r if f_r > 0 else None,
        "sr_repl": (b * rate / f_r) if f_r > 0 else None,
        "attraction_force_at_contact": (att.hamaker / (12.0 * att.epsilon ** 2)) if att else None,
        "force_scale": 6.0 * math.pi * rate,
    }
    if config.flow.type == "oscillatory":
        out["oscillatory_stokes_number"] = rho * config.flow.angular_frequency * (2.0 / 9.0)
    return out


def regime_warnings(groups: dict[str, Any]) -> list[str]:
    """Warnings when the run leaves the overdamped / hard-sphere regime."""
    out = []
    if groups["stokes_number"] > ST_LIMIT:
        out.append(f"Stokes number St = {groups['stokes_number']:.3g} > {ST_LIMIT:g}: particle inertia "
                   "may affect the rheology (lower the density or the rate)")
    if groups["stiffness_scaled_rate"] > STIFFNESS_LIMIT:
        out.append(f"stiffness-scaled rate = {groups['stiffness_scaled_rate']:.3g} > {STIFFNESS_LIMIT:g}: "
                   "contacts are soft, not hard-sphere-like (raise kn)")
    return out


def json_safe(groups: dict[str, Any]) -> dict[str, Any]:
    """Replace infinities by the string "inf" (JSON has no infinity)."""
    return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in groups.items()}
