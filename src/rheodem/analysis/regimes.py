"""Two-regime fit of a flow curve: a power law below a critical rate, a plateau above it.

The paper's viscosity curves (Fig. 2) are rate dependent at low relative shear rate and
Newtonian above Sr_crit (MODEL.md: "Sr_crit ~ 1 with c = 1e-3"). :class:`TwoRegimeFit`
fits, in log-log space,

.. math::

    \\eta(\\mathrm{Sr}) = \\eta_p\\,(\\mathrm{Sr}/\\mathrm{Sr}_{crit})^{s}\\ (\\mathrm{Sr} < \\mathrm{Sr}_{crit}),
    \\qquad \\eta_p\\ (\\mathrm{Sr} \\ge \\mathrm{Sr}_{crit}),

i.e. ``log10 eta = log10 eta_p + s min(log10 Sr - log10 Sr_crit, 0)`` (continuous at
Sr_crit), and compares it with a pure power law ``eta = C Sr^s`` and a pure plateau
``eta = eta_p``, so that a series without a rate-dependent range is reported as such
instead of being given a spurious slope.

Method:

- For a fixed ``lc = log10 Sr_crit`` the model is linear in ``(log10 eta_p, s)``; the
  residual sum of squares is profiled over ``lc`` on a grid (vectorised) and refined
  with a bounded Brent search. ``lc`` is restricted so that at least
  ``min_points_per_regime`` points lie on each side (points at exactly ``lc`` count as
  plateau).
- Weights: with point errors ``err`` the fit is weighted by ``1/sigma_log**2``,
  ``sigma_log = err/(eta ln 10)`` (as :func:`rheodem.analysis.statistics.power_law_fit`).
  The covariance is scaled by the reduced chi-squared unless ``absolute_sigma``.
- Standard errors of ``s`` and ``eta_p``: asymptotic covariance of all three parameters from the
  Jacobian at the optimum (so the uncertainty of Sr_crit is propagated into that of
  ``s``; Hudson 1966). When Sr_crit is not determined (the slope is ~0, so the Jacobian is singular) the
  conditional errors at the fitted Sr_crit are given and ``sr_crit_determined`` is False.
- Confidence interval of ``s``: **profile likelihood**, ``{s' : min over (eta_p, Sr_crit)
  of SSR(s') <= SSR_min (1 + F_{1,n-3}(level)/(n-3))}`` (better coverage than the
  symmetric Wald interval, also given as ``slope_ci_wald``).
- Uncertainty of Sr_crit: **profile likelihood** -- the interval of ``lc`` with
  ``SSR(lc) <= SSR_min (1 + F_{1,n-3}(level)/(n-3))`` (``chi2_1(level)`` with
  ``absolute_sigma``); an end of the interval that reaches the allowed range is open
  (the data do not bound Sr_crit on that side).
- Model comparison: AICc (default; least-squares form ``n ln(SSR/n) + 2K + 2K(K+1)/(n-K-1)``,
  K = parameters + 1 for the variance; with ``absolute_sigma`` ``chi2 + 2k + ...``, K = k),
  or AIC, or sequential F-tests (``criterion="f"``). Under AICc the two-regime model
  (K = 4) needs at least 6 points to be eligible, the power law at least 5. F-tests
  against the plateau of models with a break are only indicative: Sr_crit is not
  identified under the null (Davies 1987), so their nominal p-values are too small.

References:
    D. J. Hudson, J. Am. Stat. Assoc. 61, 1097 (1966) (segmented regression).
    K. P. Burnham and D. R. Anderson, Model Selection and Multimodel Inference (2002).

(Over 500 lines, one concern: the two-regime fit, its three models, their comparison and the
profile-likelihood interval of the slope.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize as _opt
from scipy import stats as _st

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.statistics import PowerLawFit, power_law_fit

__all__ = ["TwoRegimeFit", "SlopeEstimate", "MODELS"]

#: Model names, simplest first.
MODELS = ("plateau", "power_law", "two_regime")
_N_PARAMS = {"plateau": 1, "power_law": 2, "two_regime": 3}


@dataclass(frozen=True)
class SlopeEstimate:
    """The rate exponent according to one model.

    Attributes:
        model: ``"plateau"``, ``"power_law"`` or ``"two_regime"``.
        slope: d log eta / d log Sr in the rate-dependent range (0 for the plateau).
        err: its standard error (nan for the plateau: the slope is 0 by assumption).
        ci: its confidence interval at the fit's level ((nan, nan) for the plateau).
    """

    model: str
    slope: float
    err: float
    ci: tuple[float, float]

    def label(self, digits: int = 3) -> str:
        """``"s = -0.198 ± 0.012"``, or ``"flat"`` for the plateau."""
        if self.model == "plateau":
            return "flat (no rate dependence)"
        err = f" ± {self.err:.{digits}f}" if math.isfinite(self.err) else ""
        tag = "" if self.model == "two_regime" else " (power law)"
        return f"s = {self.slope:+.{digits}f}{err}{tag}"


def _vec(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def _wls_line(lx: np.ndarray, ly: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """Weighted least squares ly = a + b lx: (a, b, SSR)."""
    s0, s1, s2 = w.sum(), (w * lx).sum(), (w * lx * lx).sum()
    t0, t1 = (w * ly).sum(), (w * lx * ly).sum()
    det = s0 * s2 - s1 * s1
    b = (s0 * t1 - s1 * t0) / det
    a = (t0 - b * s1) / s0
    r = ly - a - b * lx
    return float(a), float(b), float((w * r * r).sum())


class TwoRegimeFit(Compute):
    """Power law below Sr_crit, plateau above, fitted in log-log space; model comparison.

    Args:
        level: confidence level of the intervals (0.95) and significance ``1 - level``
            of the F-tests.
        min_points_per_regime: points required on each side of Sr_crit (2).
        absolute_sigma: take the point errors as true standard deviations (default
            False: the covariance is scaled by the reduced chi-squared).
        criterion: model choice, ``"aicc"`` (default), ``"aic"`` or ``"f"``.
        n_grid: grid points of the profile over log10 Sr_crit before refinement (400).

    Example:
        >>> sr = np.logspace(-2, 2, 9)
        >>> eta = 4.0 * np.minimum(sr / 1.0, 1.0) ** -0.2
        >>> f = TwoRegimeFit().compute(sr, eta * (1 + 1e-3 * np.sin(7 * sr)))
        >>> f.preferred, round(f.slope, 2), round(f.sr_crit, 1)
        ('two_regime', -0.2, 1.0)
    """

    def __init__(self, level: float = 0.95, min_points_per_regime: int = 2, absolute_sigma: bool = False,
                 criterion: str = "aicc", n_grid: int = 400):
        if not 0.0 < level < 1.0:
            raise ValueError(f"level must be in (0, 1), got {level}")
        if int(min_points_per_regime) < 1:
            raise ValueError(f"min_points_per_regime must be >= 1, got {min_points_per_regime}")
        if criterion not in ("aicc", "aic", "f"):
            raise ValueError(f"criterion must be 'aicc', 'aic' or 'f', got {criterion!r}")
        if int(n_grid) < 10:
            raise ValueError(f"n_grid must be >= 10, got {n_grid}")
        self.level = float(level)
        self.min_points_per_regime = int(min_points_per_regime)
        self.absolute_sigma = bool(absolute_sigma)
        self.criterion = criterion
        self.n_grid = int(n_grid)

    def _settings(self):
        return {"level": self.level, "min_points_per_regime": self.min_points_per_regime,
                "absolute_sigma": self.absolute_sigma, "criterion": self.criterion, "n_grid": self.n_grid}

    # ------------------------------------------------------------------ profile
    def _profile(self, lc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(log10 eta_p, s, SSR) at each candidate log10 Sr_crit (vectorised over ``lc``)."""
        lx, ly, w = self._lx, self._ly, self._w
        z = np.minimum(lx[None, :] - lc[:, None], 0.0)
        s0 = w.sum()
        s1 = (w * z).sum(axis=1)
        s2 = (w * z * z).sum(axis=1)
        t0 = (w * ly).sum()
        t1 = (w * z * ly).sum(axis=1)
        det = s0 * s2 - s1 * s1
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(det > 0, (s0 * t1 - s1 * t0) / det, 0.0)
        b0 = (t0 - s * s1) / s0
        r = ly[None, :] - b0[:, None] - s[:, None] * z
        return b0, s, (w * r * r).sum(axis=1)

    def compute(self, sr, eta, eta_err=None) -> "TwoRegimeFit":
        """Fit the points ``(sr, eta)``.

        Args:
            sr: ``(N,)`` relative shear rates (> 0; repeated values, e.g. seeds, allowed).
            eta: ``(N,)`` viscosities (> 0, relative).
            eta_err: ``(N,)`` standard errors of ``eta`` or None (unweighted). Points
                with a zero or non-finite error are dropped (as in ``power_law_fit``).

        Raises:
            ValueError: lengths differ (naming the argument), or fewer than three usable
                points at two distinct Sr.
        """
        x, y = _vec(sr, "sr"), _vec(eta, "eta")
        if x.shape != y.shape:
            raise ValueError(f"eta: length {y.size} differs from that of sr ({x.size})")
        e = None if eta_err is None else _vec(eta_err, "eta_err")
        if e is not None and e.shape != y.shape:
            raise ValueError(f"eta_err: length {e.size} differs from that of eta ({y.size})")
        keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
        if e is not None:
            keep &= np.isfinite(e) & (e > 0)
        x, y = x[keep], y[keep]
        e = None if e is None else e[keep]
        order = np.argsort(x, kind="stable")
        x, y = x[order], y[order]
        e = None if e is None else e[order]
        n = x.size
        if n < 3 or np.unique(x).size < 2:
            raise ValueError(f"sr: need at least 3 usable points at 2 or more distinct Sr, got {n} "
                             f"at {np.unique(x).size} distinct Sr")
        self._sr, self._eta, self._err = x, y, e
        self._lx, self._ly = np.log10(x), np.log10(y)
        self._w = np.ones(n) if e is None else (y * math.log(10.0) / e) ** 2
        self._n = n
        lx, ly, w = self._lx, self._ly, self._w
        # pure plateau and pure power law
        c = float((w * ly).sum() / w.sum())
        self._ssr = {"plateau": float((w * (ly - c) ** 2).sum())}
        self._plateau_log = c
        self._power = power_law_fit(x, y, yerr=e, absolute_sigma=self.absolute_sigma)
        self._ssr["power_law"] = _wls_line(lx, ly, w)[2]
        self._fit_two_regime()
        self._compare()
        self._mark_computed()
        return self

    def _fit_two_regime(self) -> None:
        lx, w, n, m = self._lx, self._w, self._n, self.min_points_per_regime
        nan = math.nan
        self._tr = {"b0": nan, "s": nan, "lc": nan, "cov": np.full((3, 3), nan), "determined": False,
                    "lc_range": (nan, nan), "ci_lc": (nan, nan), "ci_open": (True, True)}
        self._ssr["two_regime"] = nan
        lo, hi = lx[m - 1], lx[n - m]  # lc in (lo, hi]: >= m points below, >= m at or above
        if n < 2 * m or not hi > lo:
            return
        grid = np.linspace(lo, hi, self.n_grid + 1)[1:]
        self._grid = grid
        ssrg = self._profile(grid)[2]
        k = int(np.argmin(ssrg))
        step = grid[1] - grid[0]
        a, b = max(grid[k] - step, lo + 1e-12 * max(1.0, abs(lo))), min(grid[k] + step, hi)
        res = _opt.minimize_scalar(lambda v: float(self._profile(np.array([v]))[2][0]), bounds=(a, b),
                                   method="bounded", options={"xatol": 1e-10})
        lc = float(res.x) if res.fun <= ssrg[k] else float(grid[k])
        b0, s, ssr = (float(v[0]) for v in self._profile(np.array([lc])))
        self._ssr["two_regime"] = ssr
        dof = n - 3
        scale = 1.0 if self.absolute_sigma else (ssr / dof if dof > 0 else nan)
        z = np.minimum(lx - lc, 0.0)
        jac = np.column_stack([np.ones(n), z, -s * (lx < lc)])
        info = jac.T @ (jac * w[:, None])
        determined = False
        cov = np.full((3, 3), nan)
        try:
            if np.linalg.cond(info) < 1e12:
                cov = np.linalg.inv(info) * scale
                determined = bool(np.all(np.diag(cov) >= 0))
        except np.linalg.LinAlgError:
            pass
        if not determined:  # conditional on lc: the 2 x 2 linear problem
            cond = np.full((3, 3), nan)
            try:
                cond[:2, :2] = np.linalg.inv(info[:2, :2]) * scale
            except np.linalg.LinAlgError:
                pass
            cov = cond
        # profile-likelihood interval of lc
        if self.absolute_sigma:
            thr = ssr + float(_st.chi2.ppf(self.level, 1))
        elif dof > 0:
            thr = ssr * (1.0 + float(_st.f.ppf(self.level, 1, dof)) / dof)
        else:
            thr = nan
        ci = (nan, nan)
        ci_open = (True, True)
        if math.isfinite(thr):
            f = lambda v: float(self._profile(np.array([v]))[2][0]) - thr  # noqa: E731
            pts = np.append(grid, lc)
            vals = np.append(ssrg, ssr) - thr
            order = np.argsort(pts, kind="stable")
            pts, vals = pts[order], vals[order]
            idx = np.nonzero(vals <= 0)[0]  # never empty: lc itself is inside
            i0, i1 = int(idx[0]), int(idx[-1])
            left = float(lo) if i0 == 0 else float(_opt.brentq(f, pts[i0 - 1], pts[i0], xtol=1e-12))
            right = float(hi) if i1 == pts.size - 1 else float(_opt.brentq(f, pts[i1], pts[i1 + 1], xtol=1e-12))
            ci = (left, right)
            ci_open = (i0 == 0, i1 == pts.size - 1)
        self._tr = {"b0": b0, "s": s, "lc": lc, "cov": cov, "determined": determined,
                    "lc_range": (float(lo), float(hi)), "ci_lc": ci, "ci_open": ci_open,
                    "ci_s": self._slope_interval(s, cov[1, 1], thr)}

    def _ssr_at_slope(self, s: float) -> float:
        """min over (eta_p, Sr_crit) of the SSR with the slope fixed at ``s`` (profile in s)."""
        lx, ly, w, grid = self._lx, self._ly, self._w, self._grid

        def ssr_lc(lc: np.ndarray) -> np.ndarray:
            r = ly[None, :] - s * np.minimum(lx[None, :] - lc[:, None], 0.0)
            b0 = (r * w).sum(axis=1) / w.sum()
            return (w * (r - b0[:, None]) ** 2).sum(axis=1)

        vals = ssr_lc(grid)
        k = int(np.argmin(vals))
        step = grid[1] - grid[0]
        a, b = max(grid[k] - step, grid[0] - step + 1e-12), min(grid[k] + step, grid[-1])
        res = _opt.minimize_scalar(lambda v: float(ssr_lc(np.array([v]))[0]), bounds=(a, b), method="bounded",
                                   options={"xatol": 1e-9})
        return float(min(res.fun, vals[k]))

    def _slope_interval(self, s: float, var: float, thr: float) -> tuple[float, float]:
        """Profile-likelihood interval of s: {s' : SSR_profile(s') <= thr}; an unbounded end is +-inf."""
        if not math.isfinite(thr) or not math.isfinite(s):
            return (math.nan, math.nan)
        span = 4.0 * math.sqrt(var) if math.isfinite(var) and var > 0 else 0.5
        span = max(span, 1e-6)
        f = lambda v: self._ssr_at_slope(v) - thr  # noqa: E731
        ends = []
        for sign in (-1.0, 1.0):
            inner, outer = s, s + sign * span
            while f(outer) <= 0.0:
                inner, outer = outer, s + 2.0 * (outer - s)
                if abs(outer - s) > 20.0:
                    outer = math.nan
                    break
            if not math.isfinite(outer):
                ends.append(sign * math.inf)
                continue
            ends.append(float(_opt.brentq(f, min(inner, outer), max(inner, outer), xtol=1e-10)))
        return (ends[0], ends[1])

    def _information(self, model: str) -> float:
        n, k, ssr = self._n, _N_PARAMS[model], self._ssr[model]
        if not math.isfinite(ssr):
            return math.inf
        if self.absolute_sigma:
            big_k = k
            aic = ssr + 2 * k
        else:
            big_k = k + 1
            aic = n * math.log(max(ssr, 1e-300) / n) + 2 * big_k
        if self.criterion == "aic":
            return aic
        if n - big_k - 1 <= 0:
            return math.inf
        return aic + 2.0 * big_k * (big_k + 1) / (n - big_k - 1)

    def _f_test(self, small: str, big: str) -> float:
        """p-value of the F-test of ``big`` against the nested ``small``."""
        n = self._n
        r0, r1 = self._ssr[small], self._ssr[big]
        dk = _N_PARAMS[big] - _N_PARAMS[small]
        dof = n - _N_PARAMS[big]
        if not (math.isfinite(r0) and math.isfinite(r1)) or dof <= 0:
            return math.nan
        if r1 <= 0:
            return 0.0 if r0 > 0 else 1.0
        fstat = max((r0 - r1) / dk, 0.0) / (r1 / dof)
        return float(_st.f.sf(fstat, dk, dof))

    def _compare(self) -> None:
        self._ic = {m: self._information(m) for m in MODELS}
        self._p = {"power_law_vs_plateau": self._f_test("plateau", "power_law"),
                   "two_regime_vs_plateau": self._f_test("plateau", "two_regime"),
                   "two_regime_vs_power_law": self._f_test("power_law", "two_regime")}
        if self.criterion == "f":
            a = 1.0 - self.level
            sig = {k: (math.isfinite(v) and v < a) for k, v in self._p.items()}
            if sig["two_regime_vs_plateau"] and sig["two_regime_vs_power_law"]:
                best = "two_regime"
            elif sig["power_law_vs_plateau"]:
                best = "power_law"
            elif sig["two_regime_vs_plateau"]:
                best = "two_regime"
            else:
                best = "plateau"
        else:
            finite = {m: v for m, v in self._ic.items() if math.isfinite(v)}
            best = min(finite, key=lambda m: (finite[m], _N_PARAMS[m])) if finite else "plateau"
        self._best = best

    # ------------------------------------------------------------------ results
    @computed_property
    def n(self) -> int:
        """Number of points used."""
        return self._n

    @computed_property
    def sr(self) -> np.ndarray:
        """The points' Sr, sorted (after dropping unusable points)."""
        return self._sr

    @computed_property
    def eta(self) -> np.ndarray:
        """The points' eta, in the order of :attr:`sr`."""
        return self._eta

    @computed_property
    def slope(self) -> float:
        """s of the two-regime model (nan when it could not be fitted)."""
        return self._tr["s"]

    @computed_property
    def slope_err(self) -> float:
        """Standard error of s (three-parameter covariance; conditional on Sr_crit when undetermined)."""
        v = self._tr["cov"][1, 1]
        return float(math.sqrt(v)) if math.isfinite(v) and v >= 0 else math.nan

    @computed_property
    def slope_ci(self) -> tuple[float, float]:
        """Profile-likelihood confidence interval of s at ``level``.

        ``{s' : min over (eta_p, Sr_crit) of SSR(s') <= SSR_min (1 + F_{1,n-3}(level)/(n-3))}``
        (``Delta chi2 <= chi2_1(level)`` with ``absolute_sigma``). It accounts for the
        nonlinearity in Sr_crit, which the symmetric Wald interval (:attr:`slope_ci_wald`)
        does not: with 9 points over four decades and 2 % noise the Wald interval covers
        the true slope ~93 % of the time, this one ~95 %. An unbounded end is +-inf.
        """
        return self._tr.get("ci_s", (math.nan, math.nan))

    @computed_property
    def slope_ci_wald(self) -> tuple[float, float]:
        """Symmetric interval s -+ t_{n-3} SE (Student t with n - 3 dof)."""
        return self._t_interval(self._tr["s"], self.slope_err, self._n - 3)

    def _t_interval(self, value: float, err: float, dof: int) -> tuple[float, float]:
        if dof <= 0 or not math.isfinite(err):
            return (math.nan, math.nan)
        t = float(_st.t.ppf(0.5 + 0.5 * self.level, dof))
        return (value - t * err, value + t * err)

    @computed_property
    def sr_crit(self) -> float:
        """Sr_crit of the two-regime model."""
        return 10.0 ** self._tr["lc"] if math.isfinite(self._tr["lc"]) else math.nan

    @computed_property
    def log10_sr_crit_err(self) -> float:
        """Asymptotic standard error of log10 Sr_crit (Jacobian; nan when undetermined)."""
        v = self._tr["cov"][2, 2]
        return float(math.sqrt(v)) if self._tr["determined"] and math.isfinite(v) and v >= 0 else math.nan

    @computed_property
    def sr_crit_ci(self) -> tuple[float, float]:
        """Profile-likelihood interval of Sr_crit at ``level``; see :attr:`sr_crit_ci_open`."""
        lo, hi = self._tr["ci_lc"]
        return (10.0**lo if math.isfinite(lo) else math.nan, 10.0**hi if math.isfinite(hi) else math.nan)

    @computed_property
    def sr_crit_ci_open(self) -> tuple[bool, bool]:
        """True for an end of :attr:`sr_crit_ci` that reaches the allowed range (not bounded by the data)."""
        return self._tr["ci_open"]

    @computed_property
    def sr_crit_range(self) -> tuple[float, float]:
        """Range allowed for Sr_crit (``min_points_per_regime`` points on each side)."""
        lo, hi = self._tr["lc_range"]
        return (10.0**lo if math.isfinite(lo) else math.nan, 10.0**hi if math.isfinite(hi) else math.nan)

    @computed_property
    def sr_crit_determined(self) -> bool:
        """False when the three-parameter covariance is singular (slope ~ 0)."""
        return self._tr["determined"]

    @computed_property
    def eta_plateau(self) -> float:
        """eta_p of the two-regime model (the Newtonian plateau above Sr_crit)."""
        return 10.0 ** self._tr["b0"] if math.isfinite(self._tr["b0"]) else math.nan

    @computed_property
    def eta_plateau_err(self) -> float:
        """Standard error of eta_p (propagated from log10 eta_p)."""
        v = self._tr["cov"][0, 0]
        if not math.isfinite(v) or v < 0:
            return math.nan
        return self.eta_plateau * math.log(10.0) * math.sqrt(v)

    @computed_property
    def power_law(self) -> PowerLawFit:
        """The pure power law ``eta = C Sr^s`` (:func:`~rheodem.analysis.statistics.power_law_fit`)."""
        return self._power

    @computed_property
    def plateau_value(self) -> float:
        """The pure plateau: weighted geometric mean of eta."""
        return 10.0**self._plateau_log

    @computed_property
    def ssr(self) -> dict[str, float]:
        """Model -> weighted residual sum of squares in log10 eta."""
        return dict(self._ssr)

    @computed_property
    def information(self) -> dict[str, float]:
        """Model -> AICc (or AIC, per ``criterion``; AICc also for ``"f"``); inf when not eligible."""
        return dict(self._ic)

    @computed_property
    def akaike_weights(self) -> dict[str, float]:
        """Model -> exp(-Delta/2) normalised over the eligible models."""
        finite = {m: v for m, v in self._ic.items() if math.isfinite(v)}
        if not finite:
            return {m: math.nan for m in MODELS}
        best = min(finite.values())
        raw = {m: (math.exp(-0.5 * (finite[m] - best)) if m in finite else 0.0) for m in MODELS}
        tot = sum(raw.values())
        return {m: v / tot for m, v in raw.items()}

    @computed_property
    def p_values(self) -> dict[str, float]:
        """F-test p-values: ``power_law_vs_plateau``, ``two_regime_vs_plateau``,
        ``two_regime_vs_power_law`` (the two with a break are only indicative, see module doc)."""
        return dict(self._p)

    @computed_property
    def preferred(self) -> str:
        """The model chosen by ``criterion``: ``"plateau"``, ``"power_law"`` or ``"two_regime"``."""
        return self._best

    @computed_property
    def rate_dependent(self) -> bool:
        """False when the pure plateau is preferred (no rate-dependent range in the data)."""
        return self._best != "plateau"

    def estimate(self, model: str | None = None) -> SlopeEstimate:
        """The slope according to ``model`` (default: the preferred one)."""
        if not self._called_compute:
            raise AttributeError("TwoRegimeFit.estimate: call compute() first")
        model = model or self._best
        if model == "plateau":
            return SlopeEstimate("plateau", 0.0, math.nan, (math.nan, math.nan))
        if model == "power_law":
            p = self._power
            return SlopeEstimate("power_law", p.slope, p.slope_err, p.slope_ci95 if self.level == 0.95 else
                                 self._t_interval(p.slope, p.slope_err, self._n - 2))
        if model == "two_regime":
            return SlopeEstimate("two_regime", self.slope, self.slope_err, self.slope_ci)
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")

    def __call__(self, sr, model: str = "two_regime") -> np.ndarray:
        """Evaluate a fitted model at ``sr``."""
        if not self._called_compute:
            raise AttributeError("TwoRegimeFit: call compute() first")
        lx = np.log10(np.asarray(sr, dtype=np.float64))
        if model == "plateau":
            return np.full(lx.shape, self.plateau_value)
        if model == "power_law":
            return self._power(10.0**lx)
        tr = self._tr
        return 10.0 ** (tr["b0"] + tr["s"] * np.minimum(lx - tr["lc"], 0.0))

    def label(self) -> str:
        """One-line summary of the preferred model (used in figure legends)."""
        if not self._called_compute:
            raise AttributeError("TwoRegimeFit.label: call compute() first")
        est = self.estimate()
        if est.model == "two_regime":
            lo, hi = self.sr_crit_ci
            op = self.sr_crit_ci_open
            ci = f"[{'≤' if op[0] else ''}{lo:.2g}, {'≥' if op[1] else ''}{hi:.2g}]"
            return f"{est.label()}, Sr$_c$ = {self.sr_crit:.2g} {ci}"
        return est.label()
