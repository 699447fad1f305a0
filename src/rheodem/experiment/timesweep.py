"""Time-sweep analysis: relative viscosities against accumulated strain and their plateaus.

For one oscillatory time sweep at strain amplitude γ0 and angular frequency ω
(after a steady pre-shear), the relative dynamic viscosity η'_R = η'/μ_s, the
out-of-phase component η''_R = η''/μ_s and |η*|_R = sqrt(η'_R² + η''_R²) are
followed against the accumulated strain γ_tot = 4 γ0 n_cyc. Their plateau values
are found with :func:`rheodem.analysis.statistics.plateau` -- the same transient
detection (Chodera 2016), block-averaged error (Flyvbjerg–Petersen / Jonsson
M-test) and drift test as the simulation analysis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rheodem.analysis.statistics import Plateau, plateau
from rheodem.experiment.readers import TimeSweep

__all__ = ["RelativeSweep", "SweepPlateau", "relative", "analyse_time_sweep"]


@dataclass(frozen=True)
class RelativeSweep:
    """Relative viscosities of a time sweep against accumulated strain.

    Attributes:
        source: file label. gamma0: strain amplitude [-]; omega: angular frequency
        [rad/s] (nominal values, medians over the test).
        gamma_tot: ``(N,)`` accumulated strain [-].
        eta_prime_r, eta_double_prime_r, eta_star_r: ``(N,)`` η'/μ_s, η''/μ_s,
        |η*|/μ_s [-].
    """

    source: str
    gamma0: float
    omega: float
    gamma_tot: np.ndarray
    eta_prime_r: np.ndarray
    eta_double_prime_r: np.ndarray
    eta_star_r: np.ndarray

    @property
    def max_rate(self) -> float:
        """Maximal shear rate ω γ0 [1/s]."""
        return self.omega * self.gamma0


def _check_solvent(solvent_viscosity: float) -> float:
    mu = float(solvent_viscosity)
    if not (math.isfinite(mu) and mu > 0.0):
        raise ValueError(f"solvent viscosity must be a positive number of Pa·s, got {solvent_viscosity!r}")
    return mu


def relative(sweep: TimeSweep, solvent_viscosity: float) -> RelativeSweep:
    """Divide the viscosities of ``sweep`` by the solvent viscosity ``μ_s`` [Pa·s]."""
    mu = _check_solvent(solvent_viscosity)
    e1 = sweep.eta_prime / mu
    e2 = sweep.eta_double_prime / mu
    return RelativeSweep(sweep.source, sweep.gamma0_nominal, sweep.omega_nominal,
                         sweep.gamma_tot, e1, e2, np.hypot(e1, e2))


@dataclass(frozen=True)
class SweepPlateau:
    """Plateau values of one time sweep.

    Attributes:
        source, gamma0 [-], omega [rad/s].
        eta_prime_r, eta_double_prime_r, eta_star_r: :class:`~rheodem.analysis.statistics.Plateau`
            of η'_R, η''_R and |η*|_R over γ_tot (``slope`` in units of 1/strain).
        gamma_tot_start: accumulated strain where the plateau window of |η*|_R starts [-].
        gamma_tot_end: accumulated strain at the last point [-].
    """

    source: str
    gamma0: float
    omega: float
    eta_prime_r: Plateau
    eta_double_prime_r: Plateau
    eta_star_r: Plateau
    gamma_tot_start: float
    gamma_tot_end: float

    @property
    def max_rate(self) -> float:
        """Maximal shear rate ω γ0 [1/s]."""
        return self.omega * self.gamma0

    @property
    def steady(self) -> bool:
        """True when |η*|_R shows no significant drift over its plateau window."""
        return self.eta_star_r.steady

    def as_dict(self) -> dict[str, float | str | bool | int]:
        """Flat JSON-ready record (one row of the plateau table)."""
        d: dict[str, float | str | bool | int] = {
            "source": self.source,
            "gamma0": self.gamma0,
            "omega": self.omega,
            "max_rate": self.max_rate,
        }
        for name, p in (("eta_star_r", self.eta_star_r), ("eta_prime_r", self.eta_prime_r),
                        ("eta_double_prime_r", self.eta_double_prime_r)):
            d[name] = p.mean
            d[f"{name}_err"] = p.err
        d["drift"] = self.eta_star_r.slope
        d["drift_err"] = self.eta_star_r.slope_err
        d["steady"] = self.steady
        d["n_plateau"] = self.eta_star_r.n
        d["gamma_tot_start"] = self.gamma_tot_start
        d["gamma_tot_end"] = self.gamma_tot_end
        return d


def analyse_time_sweep(sweep: TimeSweep | RelativeSweep, solvent_viscosity: float | None = None,
                       window: int | None = None) -> SweepPlateau:
    """Plateaus of η'_R, η''_R and |η*|_R of one time sweep.

    Args:
        sweep: a :class:`TimeSweep` (then ``solvent_viscosity`` [Pa·s] is required) or
            an already relative :class:`RelativeSweep`.
        solvent_viscosity: μ_s [Pa·s].
        window: number of trailing points for the plateau; default: everything after
            the transient found by :func:`rheodem.analysis.statistics.detect_transient`
            on |η*|_R. The same window is used for all three quantities.

    Returns:
        :class:`SweepPlateau`.
    """
    if isinstance(sweep, TimeSweep):
        if solvent_viscosity is None:
            raise ValueError("analyse_time_sweep: solvent_viscosity is required for a TimeSweep")
        rel = relative(sweep, solvent_viscosity)
    else:
        rel = sweep
    g = rel.gamma_tot
    star = plateau(rel.eta_star_r, g, window=window)
    w = rel.eta_star_r.size - star.start
    p1 = plateau(rel.eta_prime_r, g, window=w)
    p2 = plateau(rel.eta_double_prime_r, g, window=w)
    return SweepPlateau(rel.source, rel.gamma0, rel.omega, p1, p2, star,
                        float(g[star.start]), float(g[-1]))
