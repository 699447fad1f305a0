"""Rheology of a run from its stress log: steady-shear viscosity and oscillatory moduli.

Conventions (MODEL.md): flow x, gradient y; code units mu_f = 1, so stresses divided
by a rate are relative viscosities. N1 = Sxx - Syy, N2 = Syy - Szz, particle pressure
Pi = -tr(Sigma)/3 (the Stokes part 2 mu E(1 + 2.5 phi) is traceless, so the trace of
the logged total stress is that of the particle stress).

- :class:`SteadyShearRheology` -- eta_r = Sxy/(mu gamma_dot), N1, N2 and Pi (each divided
  by mu gamma_dot), block-averaged after a transient found automatically; the stress
  budget (each contribution's share of the steady Sxy).
- :class:`OscillatoryShearRheology` -- per cycle eta' = (2/(T g0 w)) int Sxy cos wt dt,
  eta'' = (2/(T g0 w)) int Sxy sin wt dt, |eta*|, the odd-harmonic ratios I_n/I_1,
  against the accumulated strain 4 g0 n; plateau values over the last cycles and a
  drift test; the budget as shares of eta'; Lissajous curves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.cycles import dense_cycle_integrals
from rheodem.analysis.statistics import (BlockAverage, Plateau, block_average, cycle_integrals, detect_transient,
                                         oscillatory_plateaus, plateau)

__all__ = ["Share", "SteadyShearRheology", "OscillatoryShearRheology", "cycle_integrals", "oscillatory_plateaus"]

_CONTRIB = ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction")


def _contributions(stress: Mapping[str, np.ndarray]) -> list[str]:
    named = [c for c in _CONTRIB if f"sxy_{c}" in stress]
    return named + sorted(k[4:] for k in stress if k.startswith("sxy_") and k[4:] not in _CONTRIB)


def _col(stress: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    if name not in stress:
        raise KeyError(f"stress log has no column '{name}'")
    return np.asarray(stress[name], dtype=np.float64)


@dataclass(frozen=True)
class Share:
    """One contribution of the stress budget.

    Attributes:
        value: its steady value (SS: mean Sxy_c/gamma_dot; OS: plateau eta'_c), relative.
        err: block-averaged standard error of ``value``.
        share: ``value / total`` (fractions add up to 1 over all contributions).
    """

    value: float
    err: float
    share: float


# --------------------------------------------------------------------------- steady
class SteadyShearRheology(Compute):
    """Steady-shear rheology from a stress log.

    The relative viscosity series ``eta_r(t) = Sxy(t) / (mu gamma_dot(t))`` is cut at
    the first steady sample (:func:`~rheodem.analysis.statistics.detect_transient` on
    that series, or the first sample with ``strain_total >= discard_strain`` when
    given); means and error bars are block averages of the remaining, uniformly
    spaced samples. N1, N2 and Pi are likewise divided by ``mu gamma_dot`` (relative).

    Args:
        discard_strain: accumulated strain to discard as transient (None: automatic).
        viscosity: fluid viscosity mu_f [code units] (1).

    Example:
        >>> ss = SteadyShearRheology().compute(run.stress)  # doctest: +SKIP
        >>> ss.eta_r.mean, ss.eta_r.err                      # doctest: +SKIP
    """

    def __init__(self, discard_strain: float | None = None, viscosity: float = 1.0):
        if discard_strain is not None and discard_strain < 0:
            raise ValueError("discard_strain must be >= 0")
        if not viscosity > 0:
            raise ValueError("viscosity must be > 0")
        self.discard_strain = discard_strain
        self.viscosity = float(viscosity)

    def _settings(self):
        return {"discard_strain": self.discard_strain, "viscosity": self.viscosity}

    def compute(self, stress: Mapping[str, np.ndarray]) -> "SteadyShearRheology":
        """Analyse the columns of ``stress.csv`` (``t, strain_total, rate, sxx..syz, sxy_<c>``)."""
        rate = _col(stress, "rate")
        if rate.size < 2:
            raise ValueError("steady shear analysis needs at least two stress samples")
        if np.any(rate == 0):
            raise ValueError("steady shear analysis: zero shear rate in the stress log")
        mu_rate = self.viscosity * rate
        self._strain = _col(stress, "strain_total")
        self._eta = _col(stress, "sxy") / mu_rate
        if self.discard_strain is None:
            start = detect_transient(self._eta)
        else:
            start = int(np.searchsorted(self._strain, self.discard_strain, side="left"))
            if start >= self._eta.size - 1:
                raise ValueError(f"discard_strain {self.discard_strain} leaves fewer than two samples "
                                 f"(run reached strain {self._strain[-1]:g})")
        self._start = start
        w = slice(start, None)
        self._eta_r = block_average(self._eta[w])
        self._steady = plateau(self._eta, x=self._strain, window=self._eta.size - start)
        self._normal: dict[str, BlockAverage | None] = {"n1": None, "n2": None, "pressure": None}
        if all(c in stress for c in ("sxx", "syy", "szz")):
            sxx, syy, szz = (_col(stress, c) for c in ("sxx", "syy", "szz"))
            self._normal["n1"] = block_average(((sxx - syy) / mu_rate)[w])
            self._normal["n2"] = block_average(((syy - szz) / mu_rate)[w])
            self._normal["pressure"] = block_average((-(sxx + syy + szz) / 3.0 / mu_rate)[w])
        total = self._eta_r.mean
        self._budget = {}
        for c in _contributions(stress):
            b = block_average((_col(stress, f"sxy_{c}") / mu_rate)[w])
            self._budget[c] = Share(b.mean, b.err, b.mean / total if total != 0 else math.nan)
        self._mark_computed()
        return self

    @computed_property
    def start(self) -> int:
        """Index of the first steady sample."""
        return self._start

    @computed_property
    def discarded_strain(self) -> float:
        """Accumulated strain at the first steady sample."""
        return float(self._strain[self._start])

    @computed_property
    def strain(self) -> np.ndarray:
        """Accumulated strain of every sample."""
        return self._strain

    @computed_property
    def eta_series(self) -> np.ndarray:
        """Sxy/(mu gamma_dot) of every sample (relative viscosity)."""
        return self._eta

    @computed_property
    def eta_r(self) -> BlockAverage:
        """Relative viscosity Sxy/(mu gamma_dot), block-averaged over the steady part."""
        return self._eta_r

    @computed_property
    def n1(self) -> BlockAverage | None:
        """(Sxx - Syy)/(mu gamma_dot) (None without the normal stresses)."""
        return self._normal["n1"]

    @computed_property
    def n2(self) -> BlockAverage | None:
        """(Syy - Szz)/(mu gamma_dot)."""
        return self._normal["n2"]

    @computed_property
    def pressure(self) -> BlockAverage | None:
        """Particle pressure -tr(Sigma)/3/(mu gamma_dot)."""
        return self._normal["pressure"]

    @computed_property
    def steady_check(self) -> Plateau:
        """Drift test of eta_r vs strain over the steady part."""
        return self._steady

    @computed_property
    def steady(self) -> bool:
        """True when eta_r shows no significant linear drift after the transient."""
        return self._steady.steady

    @computed_property
    def budget(self) -> dict[str, Share]:
        """Contribution -> :class:`Share` of the steady eta_r."""
        return self._budget


# ------------------------------------------------------------------------ oscillatory
class OscillatoryShearRheology(Compute):
    """Oscillatory-shear rheology per cycle, with plateau values.

    For strain gamma(t) = g0 sin wt (rate g0 w cos wt) and each whole cycle
    ``[nT, (n+1)T]``, ``T = 2 pi / w``:

    .. math::

        \\eta' = \\frac{2}{T\\gamma_0\\omega}\\int \\Sigma_{xy}\\cos\\omega t\\,dt,\\quad
        \\eta'' = \\frac{2}{T\\gamma_0\\omega}\\int \\Sigma_{xy}\\sin\\omega t\\,dt,\\quad
        |\\eta^*| = \\sqrt{\\eta'^2 + \\eta''^2}

    (divided by mu: relative). Integrals use the actual sample times (trapezoid); with dense
    output (``int_*`` columns) the first harmonic is the sum of the rows' exact integrals over
    every step (:func:`~rheodem.analysis.cycles.dense_cycle_integrals`).
    The k-th harmonic intensity is ``I_k = (2/T) |int Sxy exp(i k w t) dt|``; the
    nonlinearity is ``I_3/I_1``. Each cycle is placed at its accumulated strain
    ``gamma_tot = 4 g0 (n + 1)`` (at its end). Plateau values average the last
    ``window`` whole cycles (block averaging; all cycles when fewer), and ``steady``
    tests those for a significant linear trend against gamma_tot.

    Args:
        strain_amplitude: g0.
        angular_frequency: w [rad/time].
        window: number of trailing cycles of the plateau (10).
        n_harmonics: highest odd harmonic computed (7: I1, I3, I5, I7).
        viscosity: mu_f (1).
    """

    def __init__(self, strain_amplitude: float, angular_frequency: float, window: int = 10,
                 n_harmonics: int = 7, viscosity: float = 1.0):
        if not strain_amplitude > 0 or not angular_frequency > 0:
            raise ValueError("strain_amplitude and angular_frequency must be > 0")
        if window < 1:
            raise ValueError("window must be >= 1 cycle")
        if n_harmonics < 1:
            raise ValueError("n_harmonics must be >= 1")
        self.strain_amplitude = float(strain_amplitude)
        self.angular_frequency = float(angular_frequency)
        self.window = int(window)
        self.n_harmonics = int(n_harmonics)
        self.viscosity = float(viscosity)

    def _settings(self):
        return {"strain_amplitude": self.strain_amplitude, "angular_frequency": self.angular_frequency,
                "window": self.window, "n_harmonics": self.n_harmonics, "viscosity": self.viscosity}

    @property
    def period(self) -> float:
        """T = 2 pi / omega [time]."""
        return 2.0 * math.pi / self.angular_frequency

    def compute(self, stress: Mapping[str, np.ndarray]) -> "OscillatoryShearRheology":
        """Analyse the columns of ``stress.csv`` (needs ``t`` and ``sxy``; ``sxy_<c>`` for the budget)."""
        t = _col(stress, "t")
        sxy = _col(stress, "sxy")
        if t.size < 3 or np.any(np.diff(t) <= 0):
            raise ValueError("oscillatory analysis needs at least three samples with increasing t")
        w, g0, T = self.angular_frequency, self.strain_amplitude, self.period
        tol = 1e-9
        n_first = int(math.ceil(t[0] / T - tol))
        n_last = int(math.floor(t[-1] / T + tol))  # last complete boundary
        if n_last - n_first < 1:
            raise ValueError(f"oscillatory analysis: no complete cycle in the stress log "
                             f"(t = {t[0]:g} .. {t[-1]:g}, T = {T:g})")
        edges = np.clip(np.arange(n_first, n_last + 1) * T, t[0], t[-1])
        self._t, self._sxy = t, sxy
        self._strain = _col(stress, "strain") if "strain" in stress else g0 * np.sin(w * t)
        self._rate = _col(stress, "rate") if "rate" in stress else g0 * w * np.cos(w * t)
        self._cycle = np.arange(n_first, n_last)
        self._edges = edges
        self._gamma_tot = 4.0 * g0 * (self._cycle + 1.0)
        ks = np.arange(1, self.n_harmonics + 1, 2)
        phase = w * t
        basis = np.column_stack([np.cos(k * phase) for k in ks] + [np.sin(k * phase) for k in ks])
        contribs = _contributions(stress)
        cols = [sxy] + [_col(stress, f"sxy_{c}") for c in contribs]
        # integrals of every column times every basis function, per cycle
        prod = (np.stack(cols, axis=1)[:, :, None] * basis[:, None, :]).reshape(t.size, -1)
        integ = cycle_integrals(t, prod, edges).reshape(edges.size - 1, len(cols), basis.shape[1])
        nk = ks.size
        dense = dense_cycle_integrals(stress, edges)
        if dense is not None:  # the first harmonic exactly over every step (dense output)
            for m, c in enumerate(["total"] + contribs):
                if c in dense:
                    integ[:, m, 0], integ[:, m, nk] = dense[c]
        scale = 2.0 / (T * g0 * w * self.viscosity)
        self._eta1 = scale * integ[:, 0, 0]
        self._eta2 = scale * integ[:, 0, nk]
        self._etas = np.hypot(self._eta1, self._eta2)
        a, b = integ[:, 0, :nk] * (2.0 / T), integ[:, 0, nk:] * (2.0 / T)
        self._harm = np.hypot(a, b)
        self._ks = ks
        n = self._cycle.size
        win = min(self.window, n)
        self._win = win
        self._p1, self._p2 = oscillatory_plateaus(self._eta1, self._eta2, self._gamma_tot, win)
        self._ps = plateau(self._etas, x=self._gamma_tot, window=win)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = self._harm[:, 1] / self._harm[:, 0] if nk > 1 else np.full(n, math.nan)
        self._i3 = ratio
        self._pi3 = block_average(ratio[n - win:]) if np.all(np.isfinite(ratio[n - win:])) else None
        total = self._p1.mean
        self._budget = {}
        self._budget2 = {}
        self._eta1_c = {c: scale * integ[:, m, 0] for m, c in enumerate(contribs, start=1)}
        for m, c in enumerate(contribs, start=1):
            e1 = block_average(scale * integ[n - win:, m, 0])
            e2 = block_average(scale * integ[n - win:, m, nk])
            self._budget[c] = Share(e1.mean, e1.err, e1.mean / total if total != 0 else math.nan)
            self._budget2[c] = Share(e2.mean, e2.err,
                                     e2.mean / self._p2.mean if self._p2.mean != 0 else math.nan)
        self._mark_computed()
        return self

    # per-cycle series
    @computed_property
    def cycles(self) -> np.ndarray:
        """0-based index n of each whole cycle [nT, (n+1)T]."""
        return self._cycle

    @computed_property
    def n_cycles(self) -> int:
        """Number of whole cycles analysed."""
        return int(self._cycle.size)

    @computed_property
    def gamma_tot(self) -> np.ndarray:
        """Accumulated strain 4 g0 (n + 1) at the end of each cycle."""
        return self._gamma_tot

    @computed_property
    def eta_prime(self) -> np.ndarray:
        """eta' of each cycle (relative)."""
        return self._eta1

    @computed_property
    def eta_double_prime(self) -> np.ndarray:
        """eta'' of each cycle (relative)."""
        return self._eta2

    @computed_property
    def eta_prime_contributions(self) -> dict[str, np.ndarray]:
        """Per-cycle eta' of each stress contribution (``sxy_<c>`` columns); they add up to
        :attr:`eta_prime`."""
        return dict(self._eta1_c)

    @computed_property
    def eta_star(self) -> np.ndarray:
        """|eta*| of each cycle (relative)."""
        return self._etas

    @computed_property
    def harmonic_orders(self) -> np.ndarray:
        """Odd orders k of :attr:`harmonics` (1, 3, 5, ...)."""
        return self._ks

    @computed_property
    def harmonics(self) -> np.ndarray:
        """``(n_cycles, n_odd)`` intensities I_k of Sxy [stress] per cycle."""
        return self._harm

    @computed_property
    def i3_i1(self) -> np.ndarray:
        """I_3/I_1 of each cycle (nonlinearity; 0 for a linear response)."""
        return self._i3

    # plateau
    @computed_property
    def window_cycles(self) -> int:
        """Number of cycles actually averaged (min(window, n_cycles))."""
        return self._win

    @computed_property
    def eta_prime_plateau(self) -> Plateau:
        return self._p1

    @computed_property
    def eta_double_prime_plateau(self) -> Plateau:
        return self._p2

    @computed_property
    def eta_star_plateau(self) -> Plateau:
        return self._ps

    @computed_property
    def i3_i1_plateau(self) -> BlockAverage | None:
        """Block average of I3/I1 over the window (None if undefined)."""
        return self._pi3

    @computed_property
    def steady(self) -> bool:
        """True when neither eta' nor eta'' drifts significantly over the window.

        Each is tested at the 97.5 % level, so a truly steady plateau is flagged
        steady about 95 % of the time.
        """
        return bool(self._p1.steady and self._p2.steady)

    @computed_property
    def window_start_time(self) -> float:
        """Start time of the plateau window [time]."""
        return float(self._edges[self._cycle.size - self._win])

    @computed_property
    def budget(self) -> dict[str, Share]:
        """Contribution -> :class:`Share` of the plateau eta' (the paper's Fig. 3)."""
        return self._budget

    @computed_property
    def budget_double_prime(self) -> dict[str, Share]:
        """Contribution -> :class:`Share` of the plateau eta''."""
        return self._budget2

    def lissajous(self, cycle: int = -1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples of one cycle (default the last whole one): ``(strain, rate, sxy)``.

        Plot Sxy against strain (elastic Lissajous) or against rate (viscous).
        """
        if not self._called_compute:
            raise AttributeError("OscillatoryShearRheology.lissajous: call compute() first")
        m = cycle if cycle >= 0 else self._cycle.size + cycle
        if not 0 <= m < self._cycle.size:
            raise IndexError(f"cycle {cycle} out of range")
        lo, hi = self._edges[m], self._edges[m + 1]
        sel = (self._t >= lo - 1e-12 * hi) & (self._t <= hi + 1e-12 * hi)
        return self._strain[sel], self._rate[sel], self._sxy[sel]
