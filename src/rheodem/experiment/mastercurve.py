"""Master curve of plateau |η*|_R against the maximal shear rate, regimes and Cox–Merz.

* :func:`classify_regimes` -- splits the tests into the ω-dependent regime
  (γ0 < γ0_c) and the ω-independent one (γ0 >= γ0_c), from the data (at each γ0,
  is the plateau a power of ω?) or from a user-given γ0_c.
* :func:`fit_master_curve` -- power law ``|η*|_R = C (ω γ0)^s`` through the plateau
  values of the ω-dependent tests, over a chosen rate range, with
  :func:`rheodem.analysis.statistics.power_law_fit` (slope, standard error, 95 %
  confidence interval).
* :func:`summarise_flow_curve` -- the steady flow curve: mean η_R and its error,
  the log-log slope of η_R(γ̇) (0 for a flat curve) and the N1 = c γ̇ coefficient.
* :func:`cox_merz` -- η_R(γ̇) against |η*|_R at matching rate (γ̇ = ω γ0 by default,
  as in the paper's master curve; γ̇ = ω for the classical rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

from rheodem.analysis.statistics import PowerLawFit, block_average, power_law_fit
from rheodem.experiment.readers import FlowCurve
from rheodem.experiment.timesweep import SweepPlateau

__all__ = [
    "RegimeGroup",
    "Regimes",
    "MasterCurve",
    "FlowCurveSummary",
    "CoxMerz",
    "classify_regimes",
    "fit_master_curve",
    "summarise_flow_curve",
    "cox_merz",
]

OMEGA_DEPENDENT = "omega-dependent"
OMEGA_INDEPENDENT = "omega-independent"
UNDETERMINED = "undetermined"


def _arrays(plateaus: Sequence[SweepPlateau]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    g = np.array([p.gamma0 for p in plateaus], dtype=float)
    w = np.array([p.omega for p in plateaus], dtype=float)
    y = np.array([p.eta_star_r.mean for p in plateaus], dtype=float)
    e = np.array([p.eta_star_r.err for p in plateaus], dtype=float)
    return g, w, y, e


def _group_labels(values: np.ndarray, rel_tol: float) -> np.ndarray:
    """Group labels for values equal within ``rel_tol`` (in log space, sorted sweep)."""
    order = np.argsort(values)
    labels = np.empty(values.size, dtype=int)
    lab, ref = -1, None
    for i in order:
        if ref is None or abs(math.log(values[i] / ref)) > math.log1p(rel_tol):
            lab += 1
            ref = values[i]
        labels[i] = lab
    return labels


# --------------------------------------------------------------------- regimes
@dataclass(frozen=True)
class RegimeGroup:
    """Tests at one strain amplitude and the ω dependence of their plateaus.

    Attributes:
        gamma0: geometric mean strain amplitude of the group [-].
        indices: indices of the tests (into the list passed to :func:`classify_regimes`).
        omega_slope: d log|η*|_R / d log ω at this γ0 (nan with fewer than two ω).
        omega_slope_err: its standard error (plateau errors taken as absolute).
        regime: ``"omega-dependent"``, ``"omega-independent"`` or ``"undetermined"``
            (fewer than two distinct ω), from the data alone.
    """

    gamma0: float
    indices: tuple[int, ...]
    omega_slope: float
    omega_slope_err: float
    regime: str


@dataclass(frozen=True)
class Regimes:
    """Regime of every test.

    Attributes:
        labels: per test, ``"omega-dependent"`` (γ0 < γ0_c) or ``"omega-independent"``.
        gamma0_c: the critical strain amplitude used [-] (given, or estimated as the
            geometric mean of the largest ω-dependent and the next larger γ0 group;
            ``inf`` when every group is ω-dependent, 0 when none is).
        estimated: True when ``gamma0_c`` came from the data.
        groups: the per-γ0 groups and their measured ω slopes.
    """

    labels: tuple[str, ...]
    gamma0_c: float
    estimated: bool
    groups: tuple[RegimeGroup, ...]

    @property
    def dependent(self) -> np.ndarray:
        """Boolean mask of the ω-dependent tests."""
        return np.array([lab == OMEGA_DEPENDENT for lab in self.labels], dtype=bool)


def classify_regimes(plateaus: Sequence[SweepPlateau], gamma0_c: float | None = None,
                     min_slope: float = 0.05, z: float = 3.0, rel_tol: float = 0.1) -> Regimes:
    """Identify the ω-dependent (γ0 < γ0_c) and ω-independent regimes.

    Tests whose γ0 agree within ``rel_tol`` form a group. In each group with at least
    two distinct ω, ``|η*|_R ∝ ω^s`` is fitted (weighted, plateau errors taken as
    absolute); the group is ω-dependent when ``|s| > max(z * err(s), min_slope)``.
    ``min_slope`` keeps tiny but statistically significant ω effects (sample-to-sample
    scatter of real data) out of the dependent regime.

    With ``gamma0_c=None`` it is estimated as the geometric mean of the largest
    ω-dependent γ0 and the next larger decided γ0 (groups measured at a single ω are
    undetermined and then follow ``γ0 < γ0_c``); at least one group must be decided.

    Args:
        plateaus: plateau results of the tests.
        gamma0_c: critical strain amplitude [-]; None estimates it from the groups.
        min_slope: smallest |d log η / d log ω| counted as ω dependence.
        z: significance in standard errors.
        rel_tol: relative tolerance for "same γ0".

    Returns:
        :class:`Regimes`.
    """
    if not plateaus:
        raise ValueError("classify_regimes: no tests")
    g, w, y, e = _arrays(plateaus)
    labels = _group_labels(g, rel_tol)
    groups: list[RegimeGroup] = []
    for lab in range(labels.max() + 1):
        idx = np.nonzero(labels == lab)[0]
        g_mean = float(np.exp(np.log(g[idx]).mean()))
        n_omega = _group_labels(w[idx], rel_tol).max() + 1
        if n_omega < 2:
            groups.append(RegimeGroup(g_mean, tuple(int(i) for i in idx), math.nan, math.nan, UNDETERMINED))
            continue
        fit = power_law_fit(w[idx], y[idx], yerr=e[idx], absolute_sigma=True)
        dep = abs(fit.slope) > max(z * fit.slope_err, min_slope)
        groups.append(RegimeGroup(g_mean, tuple(int(i) for i in idx), fit.slope, fit.slope_err,
                                  OMEGA_DEPENDENT if dep else OMEGA_INDEPENDENT))
    estimated = gamma0_c is None
    if estimated:
        decided = [gr for gr in groups if gr.regime != UNDETERMINED]
        if not decided:
            raise ValueError(
                "cannot identify the regimes: no strain amplitude was measured at two or more "
                "frequencies; give gamma0_c (e.g. 1.0 for 100 %)"
            )
        dep_g = [gr.gamma0 for gr in decided if gr.regime == OMEGA_DEPENDENT]
        if not dep_g:
            gamma0_c = 0.0
        else:
            gmax = max(dep_g)
            above = [gr.gamma0 for gr in decided if gr.gamma0 > gmax]
            gamma0_c = math.sqrt(gmax * min(above)) if above else math.inf
    assert gamma0_c is not None
    if not (gamma0_c >= 0.0):
        raise ValueError(f"gamma0_c must be >= 0, got {gamma0_c}")
    per_test = tuple(OMEGA_DEPENDENT if gi < gamma0_c else OMEGA_INDEPENDENT for gi in g)
    return Regimes(per_test, float(gamma0_c), estimated, tuple(groups))


# ---------------------------------------------------------------- master curve
@dataclass(frozen=True)
class MasterCurve:
    """Plateau |η*|_R against the maximal shear rate and its power-law fit.

    Attributes:
        max_rate: ``(M,)`` ω γ0 of every test [1/s]; eta_star_r, eta_star_r_err:
            ``(M,)`` plateau |η*|_R and its standard error [-].
        in_fit: ``(M,)`` mask of the tests used in the fit (ω-dependent, in range).
        fit: :class:`~rheodem.analysis.statistics.PowerLawFit` (prefactor in units
            of (1/s)^-slope).
        rate_min, rate_max: fit range [1/s] (None: open).
        regimes: the :class:`Regimes` used to choose the tests.
    """

    max_rate: np.ndarray
    eta_star_r: np.ndarray
    eta_star_r_err: np.ndarray
    in_fit: np.ndarray
    fit: PowerLawFit
    rate_min: float | None
    rate_max: float | None
    regimes: Regimes = field(repr=False)


def fit_master_curve(plateaus: Sequence[SweepPlateau], rate_min: float | None = None,
                     rate_max: float | None = None, regimes: Regimes | None = None,
                     gamma0_c: float | None = None, weighted: bool = True,
                     require_steady: bool = False) -> MasterCurve:
    """Power-law fit of plateau |η*|_R against ω γ0 over the ω-dependent tests.

    Args:
        plateaus: plateau results.
        rate_min, rate_max: fit range in ω γ0 [1/s] (inclusive; None = open).
        regimes: precomputed regimes; default :func:`classify_regimes` with ``gamma0_c``.
        gamma0_c: critical strain amplitude [-] (None: estimated).
        weighted: weight by the plateau errors (the covariance is still scaled by
            the reduced chi-squared, so the slope error reflects the scatter).
        require_steady: drop tests whose plateau drifts significantly.

    Returns:
        :class:`MasterCurve`.
    """
    if regimes is None:
        regimes = classify_regimes(plateaus, gamma0_c=gamma0_c)
    g, w, y, e = _arrays(plateaus)
    rate = g * w
    mask = regimes.dependent.copy()
    if rate_min is not None:
        mask &= rate >= rate_min
    if rate_max is not None:
        mask &= rate <= rate_max
    if require_steady:
        mask &= np.array([p.steady for p in plateaus], dtype=bool)
    if mask.sum() < 3:
        raise ValueError(
            f"master curve: only {int(mask.sum())} ω-dependent tests in the fit range; need 3 "
            f"(gamma0_c = {regimes.gamma0_c:g}, rate range [{rate_min}, {rate_max}] 1/s)"
        )
    fit = power_law_fit(rate[mask], y[mask], yerr=e[mask] if weighted else None)
    return MasterCurve(rate, y, e, mask, fit, rate_min, rate_max, regimes)


# ----------------------------------------------------------------- flow curve
@dataclass(frozen=True)
class FlowCurveSummary:
    """Steady flow curve in relative units.

    Attributes:
        shear_rate: ``(N,)`` [1/s]; eta_r: ``(N,)`` η/μ_s [-]; n1: ``(N,)`` [Pa].
        eta_r_mean, eta_r_err: mean relative viscosity and its standard error [-].
        slope, slope_err: log-log slope of η_R(γ̇) (flat curve: 0).
        n1_coeff, n1_coeff_err: least-squares c in N1 = c γ̇ [Pa·s] (nan without N1).
    """

    shear_rate: np.ndarray
    eta_r: np.ndarray
    n1: np.ndarray
    eta_r_mean: float
    eta_r_err: float
    slope: float
    slope_err: float
    n1_coeff: float
    n1_coeff_err: float

    @property
    def flat(self) -> bool:
        """True when the slope is zero within two standard errors or below 0.02 in magnitude."""
        return bool(abs(self.slope) <= max(2.0 * self.slope_err, 0.02))


def summarise_flow_curve(flow: FlowCurve, solvent_viscosity: float) -> FlowCurveSummary:
    """Relative viscosity, its mean and flatness, and the N1(γ̇) coefficient."""
    mu = float(solvent_viscosity)
    if not (math.isfinite(mu) and mu > 0.0):
        raise ValueError(f"solvent viscosity must be positive [Pa·s], got {solvent_viscosity!r}")
    eta_r = flow.viscosity / mu
    ba = block_average(eta_r)
    if flow.shear_rate.size >= 3:
        pf = power_law_fit(flow.shear_rate, eta_r)
        slope, slope_err = pf.slope, pf.slope_err
    else:
        slope, slope_err = math.nan, math.nan
    ok = np.isfinite(flow.n1)
    if ok.sum() >= 2:
        x, n1 = flow.shear_rate[ok], flow.n1[ok]
        c = float((x * n1).sum() / (x * x).sum())
        r = n1 - c * x
        c_err = float(math.sqrt((r * r).sum() / (ok.sum() - 1) / (x * x).sum()))
    else:
        c, c_err = math.nan, math.nan
    return FlowCurveSummary(flow.shear_rate, eta_r, flow.n1, ba.mean, ba.err, slope, slope_err, c, c_err)


# -------------------------------------------------------------------- Cox–Merz
@dataclass(frozen=True)
class CoxMerz:
    """|η*|_R(ω) of the OS plateaus against η_R(γ̇) of the flow curve at matching rate.

    Attributes:
        rate: ``(M,)`` matching rate of each test [1/s] (ω γ0 or ω).
        eta_star_r, eta_star_r_err: ``(M,)`` plateau |η*|_R [-].
        eta_r: ``(M,)`` η_R interpolated (log-log) at ``rate``; nan outside the flow curve.
        ratio: ``(M,)`` |η*|_R / η_R (1 when the rule holds).
        rate_kind: ``"max"`` (γ̇ = ω γ0) or ``"omega"`` (γ̇ = ω).
        mean_ratio, mean_ratio_err: mean and standard error of the finite ratios.
    """

    rate: np.ndarray
    eta_star_r: np.ndarray
    eta_star_r_err: np.ndarray
    eta_r: np.ndarray
    ratio: np.ndarray
    rate_kind: str
    mean_ratio: float
    mean_ratio_err: float

    def holds(self, tol: float = 0.1) -> bool:
        """True when every finite ratio is within ``tol`` of 1."""
        r = self.ratio[np.isfinite(self.ratio)]
        return bool(r.size and np.all(np.abs(r - 1.0) <= tol))


def cox_merz(flow: FlowCurveSummary, plateaus: Sequence[SweepPlateau],
             rate: Literal["max", "omega"] = "max") -> CoxMerz:
    """Compare η_R(γ̇) with plateau |η*|_R(ω) at γ̇ = ω γ0 (``"max"``) or γ̇ = ω (``"omega"``)."""
    if rate not in ("max", "omega"):
        raise ValueError(f"cox_merz: rate must be 'max' or 'omega', got {rate!r}")
    g, w, y, e = _arrays(plateaus)
    x = g * w if rate == "max" else w
    lr = np.log(flow.shear_rate)
    le = np.log(flow.eta_r)
    lx = np.log(x)
    inside = (lx >= lr.min()) & (lx <= lr.max())
    eta = np.where(inside, np.exp(np.interp(lx, lr, le)), np.nan)
    ratio = y / eta
    fin = ratio[np.isfinite(ratio)]
    m = float(fin.mean()) if fin.size else math.nan
    s = float(fin.std(ddof=1) / math.sqrt(fin.size)) if fin.size > 1 else math.nan
    return CoxMerz(x, y, e, eta, ratio, rate, m, s)

