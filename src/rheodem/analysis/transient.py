"""Transients of oscillatory shear: relaxation of eta*(n) and its collapse onto a master curve.

Under oscillatory shear the complex viscosity of a dense suspension relaxes over many
cycles n towards its absorbing-state value. Two questions are asked of a set of
per-cycle series ``eta*(n)`` (relative, from
:class:`~rheodem.analysis.rheology.OscillatoryShearRheology` or ``cycles.csv``):

1. Per series (:func:`relaxation`, :class:`Relaxation`): the long-time limit eta_inf and
   whether it was reached (drift test of the last ``window`` cycles,
   :func:`~rheodem.analysis.statistics.plateau`), the number of cycles to relax half
   way ``n_half``, and a stretched-exponential fit
   ``eta(n) = eta_inf + Delta exp(-(n/tau)^b)`` with parameter errors.
2. Across series (:class:`TransientCollapse`): do the normalised curves
   ``y = (eta*(n) - eta_inf)/(eta*(1) - eta_inf)`` (or the raw ``eta*``) fall onto one
   master curve when plotted against ``x = n Sr^alpha gamma0^beta``? alpha and beta are
   fitted (beta optionally fixed at 0), with a quantitative collapse quality.

Collapse quality. Every curve is averaged in bins of log10 n (``bins_per_decade``) and
resampled on the uniform grid ``log10 n = g Delta``; shifted by
``alpha log10 Sr + beta log10 gamma0`` it is interpolated linearly in ``log10 x`` on a
common grid of the same spacing. At each grid point covered by ``k >= 2`` curves the
deviations from their mean (the master curve) are summed:

.. math::

    Q(\\alpha, \\beta) = \\frac{\\sum_u \\sum_{i \\in u} (y_i(u) - \\bar y(u))^2}
                              {\\mathrm{var}(y) \\sum_u (k_u - 1)}

(``var(y)`` over all resampled points of all curves, independent of alpha and beta).
Q = 0 is a perfect collapse; for curves that do not collapse Q is of order 1. Q is only
evaluated when the overlap is substantial: on average at least ``min_coverage`` of each
curve's points must lie where another curve is present (else Q = inf). The noise floor
``noise_floor`` is the Q that cycle-to-cycle noise alone gives at the best (alpha, beta)
(per-cycle noise from first differences of the second half of each series, divided by
the number of cycles in each bin); ``collapsed`` is ``quality - noise_floor <= tolerance``.

Uncertainties of alpha and beta: **bootstrap over series** (cases drawn with
replacement, ``n_bootstrap`` replicates, each re-optimised from a coarse grid), standard
deviation and percentile interval at ``level``.

(Over 500 lines: one concern, the transient of eta*(n) -- one series' relaxation and the
collapse of many, which shares its resampling and noise model -- with the bootstrap.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import optimize as _opt

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.statistics import Plateau, plateau, statistical_inefficiency

__all__ = ["StretchedExponential", "Relaxation", "relaxation", "TransientCollapse", "REFERENCE_VARIABLES"]

#: Reference combined variables of :attr:`TransientCollapse.quality_reference`: name -> (alpha, beta).
REFERENCE_VARIABLES = {"n": (0.0, 0.0), "n/Sr": (-1.0, 0.0), "n*Sr": (1.0, 0.0)}


# ------------------------------------------------------------------ one series
@dataclass(frozen=True)
class StretchedExponential:
    """Fit ``eta(n) = eta_inf + delta exp(-(n/tau)^stretch)`` of one series (n in cycles).

    Errors are the least-squares standard errors scaled by the residual variance and
    inflated by the statistical inefficiency of the residuals (cycle-to-cycle
    correlation); tau and stretch are fitted in logs (their errors are propagated).

    Attributes:
        eta_inf, delta: limit and amplitude [units of eta]; tau: relaxation scale
        [cycles]; stretch: exponent b (1: simple exponential); ``*_err`` their errors;
        converged: the optimiser succeeded, all errors are finite and no parameter is
        at its bound; rms: residual rms [units of eta].
    """

    eta_inf: float
    eta_inf_err: float
    delta: float
    delta_err: float
    tau: float
    tau_err: float
    stretch: float
    stretch_err: float
    converged: bool
    rms: float

    @property
    def n_half(self) -> float:
        """Cycles to relax half way according to the fit, ``tau (ln 2)^(1/stretch)``."""
        return self.tau * math.log(2.0) ** (1.0 / self.stretch)

    def __call__(self, n) -> np.ndarray:
        n = np.asarray(n, dtype=np.float64)
        return self.eta_inf + self.delta * np.exp(-((n / self.tau) ** self.stretch))


@dataclass(frozen=True)
class Relaxation:
    """Relaxation of one per-cycle series eta*(n).

    Attributes:
        n_cycles: number of cycles in the series; n_last: the last cycle number.
        eta_first: eta at the first cycle.
        eta_inf, eta_inf_err: long-time limit and its error, from ``eta_inf_source``:
            ``"plateau"`` (block average of the last ``window`` cycles) or ``"fit"`` (the
            stretched exponential's limit, used by ``eta_inf="auto"`` when the plateau
            still drifts and the fit converged).
        reached: no significant drift over the last ``window`` cycles (``plateau.steady``).
        plateau: the drift test (:class:`~rheodem.analysis.statistics.Plateau`, against n).
        noise: per-cycle noise [units of eta] (rms of first differences / sqrt 2 over the
            second half of the series).
        amplitude_z: ``|eta_first - eta_inf| / sqrt(noise^2 + eta_inf_err^2)``.
        has_transient: ``amplitude_z >= min_amplitude`` (the normalisation is meaningful).
        n_half: cycles until the log-binned normalised series first reaches 1/2
            (interpolated in log n; nan when it never does or there is no transient).
        fit: the :class:`StretchedExponential` (None without a transient or when it failed).
    """

    n_cycles: int
    n_last: int
    eta_first: float
    eta_inf: float
    eta_inf_err: float
    eta_inf_source: str
    reached: bool
    plateau: Plateau
    noise: float
    amplitude_z: float
    has_transient: bool
    n_half: float
    fit: StretchedExponential | None = None

    @property
    def amplitude(self) -> float:
        """``eta_first - eta_inf`` [units of eta]."""
        return self.eta_first - self.eta_inf

    def normalised(self, eta, by: str = "first") -> np.ndarray:
        """``(eta - eta_inf)/(eta_first - eta_inf)`` (``by="first"``) or ``(eta - eta_inf)/delta``
        with the fitted amplitude at n -> 0 (``by="amplitude"``; needs a converged fit)."""
        if by == "amplitude":
            if self.fit is None or not self.fit.converged:
                raise ValueError("normalised(by='amplitude') needs a converged stretched-exponential fit")
            den = self.fit.delta
        else:
            den = self.eta_first - self.eta_inf
        return (np.asarray(eta, dtype=np.float64) - self.eta_inf) / den


def _check_series(eta, n, name: str, min_cycles: int, n_name: str = "n") -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(eta, dtype=np.float64)
    if y.ndim != 1:
        raise ValueError(f"{name}: must be 1-D, got shape {y.shape}")
    if y.size < min_cycles:
        raise ValueError(f"{name}: needs at least {min_cycles} cycles, got {y.size}")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"{name}: non-finite values")
    if n is None:
        nn = np.arange(1, y.size + 1, dtype=np.float64)
    else:
        nn = np.asarray(n, dtype=np.float64)
        if nn.shape != y.shape:
            raise ValueError(f"{n_name}: length {nn.size} differs from that of {name} ({y.size})")
        if not np.all(np.isfinite(nn)) or nn[0] < 1 or np.any(np.diff(nn) <= 0):
            raise ValueError(f"{n_name}: cycle numbers must be increasing and >= 1")
    return y, nn


def _log_bins(logn: np.ndarray, y: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Means of y in bins of log10 n of width ``step`` centred on multiples of it.

    Returns ``(centre, mean, count, first_bin)`` for the non-empty bins (centre = mean
    log10 n in the bin) and the index of the first bin.
    """
    b = np.rint(logn / step).astype(np.int64)
    b0 = int(b[0])
    b = b - b0
    cnt = np.bincount(b)
    nz = cnt > 0
    centre = np.bincount(b, weights=logn)[nz] / cnt[nz]
    mean = np.bincount(b, weights=y)[nz] / cnt[nz]
    return centre, mean, cnt, b0


def _stretched_fit(n: np.ndarray, y: np.ndarray, eta_inf0: float, n_half0: float) -> StretchedExponential | None:
    """Least-squares stretched exponential (see :class:`StretchedExponential`)."""
    d1 = y[0] - eta_inf0
    nmax = float(n[-1])
    lt_lo, lt_hi = math.log(1e-2), math.log(1e3 * nmax)
    lb_lo, lb_hi = math.log(0.05), math.log(5.0)

    def resid(p):
        return p[0] + p[1] * np.exp(-((n / math.exp(p[2])) ** math.exp(p[3]))) - y

    best = None
    nh = n_half0 if math.isfinite(n_half0) and n_half0 > 0 else max(nmax / 10.0, 1.0)
    for b in (0.5, 1.0, 2.0):
        tau0 = nh / math.log(2.0) ** (1.0 / b)
        amp0 = d1 / math.exp(-((1.0 / tau0) ** b))
        p0 = np.array([eta_inf0, amp0, min(max(math.log(tau0), lt_lo + 1e-6), lt_hi - 1e-6), math.log(b)])
        try:
            r = _opt.least_squares(resid, p0, bounds=([-np.inf, -np.inf, lt_lo, lb_lo], [np.inf, np.inf, lt_hi, lb_hi]),
                                   x_scale="jac", method="trf", max_nfev=2000)
        except (ValueError, FloatingPointError):
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        return None
    p, jac = best.x, best.jac
    m = y.size
    res = best.fun
    dof = max(m - 4, 1)
    s2 = float(2.0 * best.cost / dof)
    g = statistical_inefficiency(res) if m >= 3 else 1.0
    errs = np.full(4, math.nan)
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2 * g
        d = np.diag(cov)
        errs = np.where(d >= 0, np.sqrt(np.abs(d)), math.nan)
    except np.linalg.LinAlgError:
        pass
    tau, b = math.exp(p[2]), math.exp(p[3])
    at_bound = any(abs(p[k] - v) < 1e-6 for k, v in ((2, lt_lo), (2, lt_hi), (3, lb_lo), (3, lb_hi)))
    ok = bool(best.success and np.all(np.isfinite(errs)) and not at_bound)
    return StretchedExponential(float(p[0]), float(errs[0]), float(p[1]), float(errs[1]), tau, tau * float(errs[2]),
                                b, b * float(errs[3]), ok, float(math.sqrt(np.mean(res**2))))


def relaxation(eta, n=None, *, window: int = 10, eta_inf: str | float = "auto", min_amplitude: float = 4.0,
               bins_per_decade: int = 20, fit: bool = True, name: str = "eta") -> Relaxation:
    """Long-time limit, half-relaxation cycle and stretched-exponential fit of eta*(n).

    Args:
        eta: ``(N,)`` per-cycle values (relative viscosity) of cycles ``n``.
        n: ``(N,)`` increasing cycle numbers (1-based); default ``1..N``.
        window: cycles of the trailing plateau window (10, the paper's "last ten cycles").
        eta_inf: ``"plateau"``, ``"fit"`` or ``"auto"`` (plateau when it is reached, else
            the fit's limit when the fit converged, else the plateau), or a number: the
            known exact limit (the repulsive absorbing state's 1 + 2.5 phi; ``source``
            ``"exact"``, error 0).
        min_amplitude: ``amplitude_z`` needed for ``has_transient`` (4).
        bins_per_decade: log-n bins used for ``n_half`` (20).
        fit: do the stretched-exponential fit.
        name: argument name used in error messages.

    Raises:
        ValueError: fewer than ``max(window, 3)`` cycles, non-finite values, bad ``n``.
    """
    exact = not isinstance(eta_inf, str)
    if exact and not math.isfinite(float(eta_inf)):
        raise ValueError(f"eta_inf: a known limit must be finite, got {eta_inf!r}")
    if not exact and eta_inf not in ("auto", "plateau", "fit"):
        raise ValueError(f"eta_inf must be 'auto', 'plateau', 'fit' or a number, got {eta_inf!r}")
    if int(window) < 2:
        raise ValueError(f"window must be >= 2 cycles, got {window}")
    y, nn = _check_series(eta, n, name, max(int(window), 3))
    pl = plateau(y, x=nn, window=int(window))
    half = y[y.size // 2:]
    noise = float(np.sqrt(0.5 * np.mean(np.diff(half) ** 2))) if half.size >= 2 else 0.0
    inf_val, inf_err, source = pl.mean, pl.err if math.isfinite(pl.err) else 0.0, "plateau"
    if exact:
        inf_val, inf_err, source = float(eta_inf), 0.0, "exact"
    step = 1.0 / bins_per_decade

    def amplitude(v: float, e: float) -> float:
        den = math.sqrt(noise**2 + e**2)
        return abs(y[0] - v) / den if den > 0 else (math.inf if y[0] != v else 0.0)

    def crossing(v: float) -> float:
        if y[0] == v:
            return math.nan
        centre, mean, _, _ = _log_bins(np.log10(nn), (y - v) / (y[0] - v), step)
        below = np.nonzero(mean <= 0.5)[0]
        if below.size == 0:
            return math.nan
        k = int(below[0])
        if k == 0:
            return float(10.0 ** centre[0])
        l0, l1, m0, m1 = centre[k - 1], centre[k], mean[k - 1], mean[k]
        return float(10.0 ** (l0 + (m0 - 0.5) / (m0 - m1) * (l1 - l0)))

    z = amplitude(inf_val, inf_err)
    sfit = None
    if fit and z >= min_amplitude and y.size >= 6:
        sfit = _stretched_fit(nn, y, inf_val, crossing(inf_val))
    use_fit = not exact and (eta_inf == "fit" or (eta_inf == "auto" and not pl.steady))
    if use_fit and sfit is not None and sfit.converged:
        inf_val, inf_err, source = sfit.eta_inf, sfit.eta_inf_err, "fit"
        z = amplitude(inf_val, inf_err)
    elif eta_inf == "fit":
        raise ValueError(f"{name}: eta_inf='fit' but the stretched-exponential fit did not converge")
    has = bool(z >= min_amplitude)
    return Relaxation(int(y.size), int(nn[-1]), float(y[0]), float(inf_val), float(inf_err), source,
                      bool(pl.steady), pl, noise, float(z), has, crossing(inf_val) if has else math.nan, sfit)


# ------------------------------------------------------------------ collapse
@dataclass
class _Curves:
    """Resampled curves on the uniform log10 n grid (rows: included series)."""

    values: np.ndarray          # (M, G) values, nan outside [first, last]
    noise_var: np.ndarray       # (M, G) noise variance of each resampled value
    first: np.ndarray           # (M,) first grid index with data
    last: np.ndarray            # (M,) last grid index
    log_sr: np.ndarray          # (M,)
    log_g0: np.ndarray          # (M,)
    var_total: float = 1.0
    extra: dict = field(default_factory=dict)


class TransientCollapse(Compute):
    """Collapse of per-cycle series eta*(n) onto a master curve of ``x = n Sr^alpha gamma0^beta``.

    See the module docstring for the quality measure Q, the noise floor and the bootstrap.

    Args:
        normalise: what is collapsed: ``"first"`` (default; True means the same)
            ``y = (eta - eta_inf)/(eta(1) - eta_inf)``; ``"amplitude"``
            ``y = (eta - eta_inf)/delta`` with the stretched-exponential amplitude at
            n -> 0 (series without a converged fit are left out); ``"none"`` (False)
            the raw eta. Dividing by the first cycle's excess assumes the first cycle is
            still unrelaxed: when the fastest series has relaxed by a fraction r during
            cycle 1, its normalised curve is off by a factor ~1/(1 - r), which biases the
            exponents; ``"amplitude"`` (extrapolated to n = 0, the common initial state)
            avoids that when the stretched exponential describes the data.
        fit_beta: fit beta (True) or fix it at 0. With a single distinct gamma0 beta is
            fixed at 0 whatever this says (noted in :attr:`notes`).
        window: plateau window of each series [cycles] (10).
        eta_inf: how each eta_inf is taken (see :func:`relaxation`), or the known limits: one number or
            one per series (the repulsive absorbing state: 1 + 2.5 phi).
        alpha_range, beta_range: search ranges of the exponents ((-2, 2) each).
        grid_step: spacing of the global search grid (0.05), refined by Nelder-Mead.
        bins_per_decade: log-n bins (and resampling grid) per decade of n (20).
        min_coverage: mean fraction of each curve's points that must overlap another
            curve for Q to be evaluated (0.25).
        n_bootstrap: bootstrap replicates over series (200; 0: no errors).
        seed: seed of the bootstrap's random generator.
        tolerance: largest ``quality - noise_floor`` called a collapse (0.02).
        min_amplitude: when normalising, series whose transient amplitude is below this
            many noise units are left out (they cannot be normalised); see :attr:`excluded`.
        level: level of the bootstrap percentile intervals (0.95).

    Example:
        >>> n = np.arange(1, 2001)
        >>> sr = np.array([0.01, 0.1, 1.0, 10.0])
        >>> series = [5 + np.exp(-n * s**0.5 / 20) for s in sr]
        >>> c = TransientCollapse(normalise="none", fit_beta=False, n_bootstrap=0).compute(series, sr)
        >>> round(c.alpha, 2), c.collapsed
        (0.5, True)
        >>> c = TransientCollapse(fit_beta=False, n_bootstrap=0).compute(series, sr)  # by eta(1)
        >>> round(c.alpha, 2)  # biased: at Sr = 10 the first cycle has already relaxed by 15 %
        0.47
    """

    def __init__(self, normalise: bool | str = "first", fit_beta: bool = True, window: int = 10, eta_inf: str = "auto",
                 alpha_range: tuple[float, float] = (-2.0, 2.0), beta_range: tuple[float, float] = (-2.0, 2.0),
                 grid_step: float = 0.05, bins_per_decade: int = 20, min_coverage: float = 0.25,
                 n_bootstrap: int = 200, seed: int = 0, tolerance: float = 0.02, min_amplitude: float = 4.0,
                 level: float = 0.95):
        for name, r in (("alpha_range", alpha_range), ("beta_range", beta_range)):
            if len(r) != 2 or not r[0] < r[1]:
                raise ValueError(f"{name} must be (low, high) with low < high, got {r}")
        if not grid_step > 0:
            raise ValueError(f"grid_step must be > 0, got {grid_step}")
        if int(bins_per_decade) < 2:
            raise ValueError(f"bins_per_decade must be >= 2, got {bins_per_decade}")
        if not 0.0 <= min_coverage <= 1.0:
            raise ValueError(f"min_coverage must be in [0, 1], got {min_coverage}")
        if int(n_bootstrap) < 0:
            raise ValueError(f"n_bootstrap must be >= 0, got {n_bootstrap}")
        if not tolerance >= 0:
            raise ValueError(f"tolerance must be >= 0, got {tolerance}")
        if not 0.0 < level < 1.0:
            raise ValueError(f"level must be in (0, 1), got {level}")
        if isinstance(eta_inf, str) and eta_inf not in ("auto", "plateau", "fit"):
            raise ValueError(f"eta_inf must be 'auto', 'plateau', 'fit' or known limits, got {eta_inf!r}")
        if int(window) < 2:
            raise ValueError(f"window must be >= 2 cycles, got {window}")
        norm = {True: "first", False: "none"}.get(normalise, normalise) if isinstance(normalise, bool) else normalise
        if norm not in ("first", "amplitude", "none"):
            raise ValueError(f"normalise must be 'first', 'amplitude' or 'none' (or a bool), got {normalise!r}")
        self.normalise = norm
        self.fit_beta = bool(fit_beta)
        self.window = int(window)
        self.eta_inf = eta_inf
        self.alpha_range = (float(alpha_range[0]), float(alpha_range[1]))
        self.beta_range = (float(beta_range[0]), float(beta_range[1]))
        self.grid_step = float(grid_step)
        self.bins_per_decade = int(bins_per_decade)
        self.min_coverage = float(min_coverage)
        self.n_bootstrap = int(n_bootstrap)
        self.seed = int(seed)
        self.tolerance = float(tolerance)
        self.min_amplitude = float(min_amplitude)
        self.level = float(level)

    def _settings(self):
        return {k: getattr(self, k) for k in ("normalise", "fit_beta", "window", "eta_inf", "alpha_range",
                                              "beta_range", "grid_step", "bins_per_decade", "min_coverage",
                                              "n_bootstrap", "seed", "tolerance", "min_amplitude", "level")}

    # ------------------------------------------------------------------ input
    def compute(self, series: Sequence, sr, gamma0=None, n: Sequence | None = None) -> "TransientCollapse":
        """Analyse the series and fit the collapse.

        Args:
            series: sequence of M >= 2 one-dimensional arrays, eta*(n) of each case
                (relative; at least ``window`` cycles each).
            sr: ``(M,)`` relative shear rates (> 0; Sr_repl or Sr_attr).
            gamma0: ``(M,)`` strain amplitudes (> 0); needed to fit beta.
            n: optional sequence of M arrays of cycle numbers (1-based, increasing) of the
                series; default ``1..len(series[i])``.

        Raises:
            ValueError: naming the argument: fewer than two series, lengths that differ,
                non-positive sr or gamma0, short or non-finite series, fewer than two
                usable series or a single distinct Sr among them.
        """
        if isinstance(series, np.ndarray) and series.ndim == 2:
            series = list(series)
        if isinstance(series, (str, bytes)) or not hasattr(series, "__len__"):
            raise ValueError("series: must be a sequence of 1-D arrays")
        m = len(series)
        if m < 2:
            raise ValueError(f"series: need at least 2 series, got {m}")
        sr_a = np.asarray(sr, dtype=np.float64)
        if sr_a.ndim != 1 or sr_a.size != m:
            raise ValueError(f"sr: length {sr_a.size} differs from the number of series ({m})")
        if not np.all(np.isfinite(sr_a) & (sr_a > 0)):
            raise ValueError("sr: every relative shear rate must be finite and > 0")
        if gamma0 is None:
            g0 = np.ones(m)
        else:
            g0 = np.asarray(gamma0, dtype=np.float64)
            if g0.ndim != 1 or g0.size != m:
                raise ValueError(f"gamma0: length {g0.size} differs from the number of series ({m})")
            if not np.all(np.isfinite(g0) & (g0 > 0)):
                raise ValueError("gamma0: every strain amplitude must be finite and > 0")
        if n is not None and len(n) != m:
            raise ValueError(f"n: {len(n)} arrays of cycle numbers for {m} series")
        self._notes: list[str] = []
        rel, ys, ns = [], [], []
        for i, s in enumerate(series):
            y, nn = _check_series(s, None if n is None else n[i], f"series[{i}]", max(self.window, 3), f"n[{i}]")
            known = self.eta_inf if isinstance(self.eta_inf, str) else float(np.broadcast_to(self.eta_inf, (m,))[i])
            rel.append(relaxation(y, nn, window=self.window, eta_inf=known, min_amplitude=self.min_amplitude,
                                  bins_per_decade=self.bins_per_decade, name=f"series[{i}]"))
            ys.append(y)
            ns.append(nn)
        self._relax = rel
        self._sr, self._g0 = sr_a, g0
        self._excluded: dict[int, str] = {}
        if self.normalise != "none":
            for i, r in enumerate(rel):
                if not r.has_transient:
                    self._excluded[i] = (f"no transient above the noise (|eta(1) - eta_inf| = {r.amplitude_z:.2g} "
                                         f"noise units < {self.min_amplitude:g})")
                elif self.normalise == "amplitude" and (r.fit is None or not r.fit.converged):
                    self._excluded[i] = "the stretched-exponential fit did not converge (normalise='amplitude')"
        inc = np.array([i for i in range(m) if i not in self._excluded], dtype=np.int64)
        if inc.size < 2:
            raise ValueError(f"series: fewer than 2 series with a transient to normalise ({inc.size} of {m}); "
                             "use normalise='none' to collapse raw values")
        if np.unique(sr_a[inc]).size < 2:
            raise ValueError("sr: the usable series have a single distinct Sr; alpha cannot be fitted")
        self._inc = inc
        self._beta_free = self.fit_beta and gamma0 is not None and np.unique(g0[inc]).size >= 2
        if self.fit_beta and not self._beta_free:
            self._notes.append("beta fixed at 0: " + ("no gamma0 given" if gamma0 is None
                                                      else "a single distinct gamma0"))
        self._y = [ys[i] if self.normalise == "none" or i in self._excluded else
                   rel[i].normalised(ys[i], by=self.normalise) for i in range(m)]
        self._n = ns
        self._curves = self._resample(inc)
        self._fit()
        self._mark_computed()
        return self

    def _resample(self, inc: np.ndarray) -> _Curves:
        step = 1.0 / self.bins_per_decade
        vals, nvar, first, last = [], [], [], []
        for i in inc:
            logn = np.log10(self._n[i])
            centre, mean, cnt, b0 = _log_bins(logn, self._y[i], step)
            g_first = int(math.ceil(logn[0] / step - 1e-9))
            g_last = int(math.floor(logn[-1] / step + 1e-9))
            if g_last - g_first < 1:
                raise ValueError(f"series[{i}]: spans less than {step:g} decade of n")
            grid = np.arange(g_first, g_last + 1) * step
            vals.append((g_first, np.interp(grid, centre, mean)))
            r = self._relax[i]
            if self.normalise == "none":
                sig = r.noise
            else:
                sig = r.noise / abs(r.fit.delta if self.normalise == "amplitude" else r.amplitude)
            cg = np.zeros(grid.size)
            idx = np.arange(g_first, g_last + 1) - b0
            okb = (idx >= 0) & (idx < cnt.size)
            cg[okb] = cnt[idx[okb]]
            nvar.append(sig**2 / np.maximum(cg, 1.0))
            first.append(g_first)
            last.append(g_last)
        gmax = max(last) + 2
        m = len(inc)
        values = np.full((m, gmax), np.nan)
        noise = np.full((m, gmax), np.nan)
        for k, ((gf, v), nv) in enumerate(zip(vals, nvar)):
            values[k, gf:gf + v.size] = v
            noise[k, gf:gf + v.size] = nv
        allv = np.concatenate([v for _, v in vals])
        var_total = float(allv.var())
        if not var_total > 0:
            raise ValueError("series: all values are equal; nothing to collapse")
        return _Curves(values, noise, np.array(first), np.array(last), np.log10(self._sr[inc]),
                       np.log10(self._g0[inc]), var_total)

    # ------------------------------------------------------------------ quality
    def _batch(self, alphas: np.ndarray, betas: np.ndarray, details: bool = False):
        """Dense numpy evaluation of Q (all curves, unit weights) at ``(alphas[p], betas[p])``.

        The reference of the numba kernel :func:`~rheodem.analysis._transient_kernels.collapse_quality`;
        with ``details`` also the master curve, coverage and noise floor of the first pair.
        """
        c = self._curves
        rows = np.arange(c.values.shape[0])
        alphas = np.atleast_1d(np.asarray(alphas, dtype=np.float64))
        betas = np.atleast_1d(np.asarray(betas, dtype=np.float64))
        step = 1.0 / self.bins_per_decade
        vals = c.values[rows]
        m, g = vals.shape
        flat = vals.ravel()
        gf = c.first[rows][None, :, None]
        gl = c.last[rows][None, :, None]
        base = (np.arange(m) * g)[None, :, None]
        out = np.empty(alphas.size)
        shift_all = (alphas[:, None] * c.log_sr[rows][None, :] + betas[:, None] * c.log_g0[rows][None, :]) / step
        lo = math.floor(float((shift_all + c.first[rows][None, :]).min()) + 1e-9)
        hi = math.ceil(float((shift_all + c.last[rows][None, :]).max()) - 1e-9)
        u = np.arange(lo, hi + 1, dtype=np.float64)
        chunk = max(1, int(4e5 // (m * u.size)))
        det = None
        for s0 in range(0, alphas.size, chunk):
            shift = shift_all[s0:s0 + chunk]
            p = u[None, None, :] - shift[:, :, None]                      # (P, M, U) curve grid coordinate
            valid = (p >= gf - 1e-9) & (p <= gl + 1e-9)
            i0 = np.minimum(np.maximum(np.floor(p + 1e-9), gf), gl - 1).astype(np.int64)
            f = np.clip(p - i0, 0.0, 1.0)
            v0 = flat[base + i0]
            y = v0 + f * (flat[base + i0 + 1] - v0)
            k = valid.sum(axis=1)                                          # (P, U) curves per grid point
            use = valid & (k >= 2)[:, None, :]
            ku = use.sum(axis=1)
            dof = np.maximum(ku - 1, 0).sum(axis=1).astype(np.float64)
            mean = (y * use).sum(axis=1) / np.maximum(ku, 1)
            dev2 = ((y - mean[:, None, :]) ** 2 * use).sum(axis=(1, 2))
            coverage = (use.sum(axis=2) / np.maximum(valid.sum(axis=2), 1)).mean(axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                q = dev2 / dof / c.var_total
            q[(dof <= 0) | (coverage < self.min_coverage)] = math.inf
            for j in range(q.size):  # one chain of overlapping curves (as the kernel)
                st = shift[j] + c.first
                en = shift[j] + c.last
                o = np.argsort(st, kind="stable")
                reach = np.maximum.accumulate(en[o])
                if np.any(np.minimum(reach[:-1], en[o][1:]) - st[o][1:]
                          < self.min_coverage * (en[o][1:] - st[o][1:]) - 1e-9):
                    q[j] = math.inf
            out[s0:s0 + chunk] = q
            if details:
                nvf = c.noise_var[rows].ravel()
                nv = (1 - f) ** 2 * nvf[base + i0] + f**2 * nvf[base + i0 + 1]
                kk = np.maximum(ku, 1)[:, None, :]
                floor = float((nv * (1.0 - 1.0 / kk) * use).sum()) / max(float(dof[0]), 1.0) / c.var_total
                allmean = (y * valid).sum(axis=1)[0] / np.maximum(k[0], 1)
                det = {"u": u * step, "mean": allmean, "count": k[0], "coverage": float(coverage[0]),
                       "noise_floor": floor}
        return (out, det) if details else out

    def _qualities(self, alphas: np.ndarray, betas: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Q at the pairs ``(alphas[p], betas[p])`` (numba kernel) with curve multiplicities ``weights``."""
        from rheodem.analysis._transient_kernels import collapse_quality

        c = self._curves
        w = np.ones(c.values.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
        step = 1.0 / self.bins_per_decade
        alphas = np.atleast_1d(np.asarray(alphas, dtype=np.float64))
        betas = np.atleast_1d(np.asarray(betas, dtype=np.float64))
        shifts = (alphas[:, None] * c.log_sr[None, :] + betas[:, None] * c.log_g0[None, :]) / step
        return collapse_quality(c.values, c.first, c.last, np.ascontiguousarray(shifts), w, c.var_total,
                                self.min_coverage)

    def _evaluate(self, alpha: float, beta: float, weights: np.ndarray | None = None) -> float:
        """Q at one (alpha, beta)."""
        return float(self._qualities(np.array([alpha]), np.array([beta]), weights)[0])

    def _grid(self, a_lo: float, a_hi: float, b_lo: float, b_hi: float, step: float,
              weights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(alphas, betas, Q[alpha, beta]) on a grid clipped to the search ranges."""
        a_lo, a_hi = max(a_lo, self.alpha_range[0]), min(a_hi, self.alpha_range[1])
        alphas = np.arange(a_lo, a_hi + 0.5 * step, step)
        if self._beta_free:
            b_lo, b_hi = max(b_lo, self.beta_range[0]), min(b_hi, self.beta_range[1])
            betas = np.arange(b_lo, b_hi + 0.5 * step, step)
        else:
            betas = np.array([0.0])
        aa, bb = np.meshgrid(alphas, betas, indexing="ij")
        q = self._qualities(aa.ravel(), bb.ravel(), weights).reshape(aa.shape)
        return alphas, betas, q

    def _optimise(self, weights: np.ndarray | None, step: float) -> tuple[float, float, float, np.ndarray, np.ndarray]:
        """Grid search (spacing ``step``) over the ranges, a finer local grid, then Nelder-Mead.

        Returns ``(alpha, beta, Q, alphas, profile)`` with the coarse grid's profile
        (min over beta of Q at each alpha).
        """
        (a_lo, a_hi), (b_lo, b_hi) = self.alpha_range, self.beta_range
        alphas, betas, q = self._grid(a_lo, a_hi, b_lo, b_hi, step, weights)
        profile = q.min(axis=1)
        if not np.any(np.isfinite(q)):
            return math.nan, math.nan, math.inf, alphas, profile
        ia, ib = np.unravel_index(int(np.argmin(q)), q.shape)
        a0, b0, q0 = float(alphas[ia]), float(betas[ib]), float(q[ia, ib])
        fine = step / 4.0
        la, lb, lq = self._grid(a0 - step, a0 + step, b0 - step, b0 + step, fine, weights)
        ja, jb = np.unravel_index(int(np.argmin(lq)), lq.shape)
        if lq[ja, jb] <= q0:
            a0, b0, q0 = float(la[ja]), float(lb[jb]), float(lq[ja, jb])

        def obj(v):
            a = v[0]
            b = v[1] if self._beta_free else 0.0
            if not (a_lo <= a <= a_hi and b_lo <= b <= b_hi):
                return math.inf
            return self._evaluate(a, b, weights)

        x0 = np.array([a0, b0]) if self._beta_free else np.array([a0])
        simplex = np.vstack([x0] + [x0 + 0.5 * fine * e for e in np.eye(x0.size)])
        # alpha, beta to 1e-3 (far below any bootstrap error), Q to 1e-4 of itself
        res = _opt.minimize(obj, x0, method="Nelder-Mead",
                            options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4 * max(q0, 1e-300),
                                     "maxiter": 200})
        if np.isfinite(res.fun) and res.fun <= q0:
            a0 = float(res.x[0])
            b0 = float(res.x[1]) if self._beta_free else 0.0
            q0 = float(res.fun)
        return a0, b0, q0, alphas, profile

    def _fit(self) -> None:
        a, b, q, alphas, profile = self._optimise(None, self.grid_step)
        if not math.isfinite(q):
            raise ValueError("series: the curves do not overlap enough in log n for any alpha, beta in range "
                             f"(min_coverage = {self.min_coverage:g})")
        self._alpha, self._beta, self._q = a, b, q
        self._profile = (alphas, profile)
        _, det = self._batch(np.array([a]), np.array([b]), details=True)
        self._details = det
        self._qref = {name: self._evaluate(ra, rb) for name, (ra, rb) in REFERENCE_VARIABLES.items()}
        # bootstrap over series: each replicate re-optimised from a coarse global grid
        rng = np.random.default_rng(self.seed)
        m = self._curves.values.shape[0]
        boot = []
        skipped = 0
        coarse = max(self.grid_step, 0.2)
        for _ in range(self.n_bootstrap):
            rows = rng.integers(0, m, size=m)
            if np.unique(self._curves.log_sr[rows]).size < 2 or (
                    self._beta_free and np.unique(self._curves.log_g0[rows]).size < 2):
                skipped += 1
                continue
            ba, bb, bq, _, _ = self._optimise(np.bincount(rows, minlength=m).astype(np.float64), coarse)
            if math.isfinite(bq):
                boot.append((ba, bb))
            else:
                skipped += 1
        self._boot = np.array(boot).reshape(-1, 2)
        self._boot_skipped = skipped
        if self.n_bootstrap and self._boot.shape[0] < 10:
            self._notes.append(f"only {self._boot.shape[0]} usable bootstrap replicates: no errors")

    # ------------------------------------------------------------------ results
    @computed_property
    def relaxations(self) -> list[Relaxation]:
        """Per-series :class:`Relaxation` (all series, in input order)."""
        return self._relax

    @computed_property
    def included(self) -> np.ndarray:
        """Indices of the series that enter the collapse."""
        return self._inc

    @computed_property
    def excluded(self) -> dict[int, str]:
        """Series index -> why it was left out of the collapse."""
        return dict(self._excluded)

    @computed_property
    def notes(self) -> list[str]:
        """Remarks on the fit (beta fixed, too few bootstrap replicates, ...)."""
        return list(self._notes)

    @computed_property
    def alpha(self) -> float:
        """Best exponent of Sr in x = n Sr^alpha gamma0^beta."""
        return self._alpha

    @computed_property
    def beta(self) -> float:
        """Best exponent of gamma0 (0 when fixed)."""
        return self._beta

    @computed_property
    def beta_fitted(self) -> bool:
        """True when beta was a free parameter."""
        return self._beta_free

    def _boot_stat(self, col: int) -> tuple[float, tuple[float, float]]:
        b = self._boot[:, col]
        if b.size < 10:
            return math.nan, (math.nan, math.nan)
        q = (0.5 - 0.5 * self.level, 0.5 + 0.5 * self.level)
        return float(b.std(ddof=1)), (float(np.quantile(b, q[0])), float(np.quantile(b, q[1])))

    @computed_property
    def alpha_err(self) -> float:
        """Bootstrap (over series) standard deviation of alpha (nan without enough replicates)."""
        return self._boot_stat(0)[0]

    @computed_property
    def alpha_ci(self) -> tuple[float, float]:
        """Bootstrap percentile interval of alpha at ``level``."""
        return self._boot_stat(0)[1]

    @computed_property
    def beta_err(self) -> float:
        """Bootstrap standard deviation of beta (nan when beta is fixed)."""
        return self._boot_stat(1)[0] if self._beta_free else math.nan

    @computed_property
    def beta_ci(self) -> tuple[float, float]:
        """Bootstrap percentile interval of beta at ``level``."""
        return self._boot_stat(1)[1] if self._beta_free else (math.nan, math.nan)

    @computed_property
    def bootstrap(self) -> np.ndarray:
        """``(B, 2)`` bootstrap replicates of (alpha, beta)."""
        return self._boot

    @computed_property
    def quality(self) -> float:
        """Collapse quality Q at the best (alpha, beta) (0: perfect; ~1: no collapse)."""
        return self._q

    @computed_property
    def quality_reference(self) -> dict[str, float]:
        """Q of the plain variables (beta = 0): ``"n"`` (alpha = 0, no collapse), ``"n/Sr"``
        (alpha = -1) and ``"n*Sr"`` (alpha = +1); inf where the curves do not overlap enough."""
        return dict(self._qref)

    @computed_property
    def quality_profile(self) -> tuple[np.ndarray, np.ndarray]:
        """(alpha grid, min over beta of Q) of the global search."""
        return self._profile

    @computed_property
    def noise_floor(self) -> float:
        """Q expected from cycle-to-cycle noise alone at the best (alpha, beta)."""
        return self._details["noise_floor"]

    @computed_property
    def coverage(self) -> float:
        """Mean fraction of each curve's points overlapping another curve at the best fit."""
        return self._details["coverage"]

    @computed_property
    def collapsed(self) -> bool:
        """``quality - noise_floor <= tolerance``: the curves collapse within noise + tolerance."""
        return bool(self._q - self._details["noise_floor"] <= self.tolerance)

    @computed_property
    def master_curve(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, count)`` of the master curve at the best fit: mean of the curves present at
        each x = 10^u of the common grid, and how many curves are there."""
        d = self._details
        ok = d["count"] > 0
        return 10.0 ** d["u"][ok], d["mean"][ok], d["count"][ok]

    @computed_property
    def y(self) -> list[np.ndarray]:
        """Per series, the collapsed quantity per cycle (normalised or raw eta)."""
        return self._y

    @computed_property
    def n(self) -> list[np.ndarray]:
        """Per series, the cycle numbers."""
        return self._n

    def x(self, i: int, alpha: float | None = None, beta: float | None = None) -> np.ndarray:
        """Combined variable ``n Sr^alpha gamma0^beta`` of series ``i`` (default: the best exponents)."""
        if not self._called_compute:
            raise AttributeError("TransientCollapse.x: call compute() first")
        a = self._alpha if alpha is None else float(alpha)
        b = self._beta if beta is None else float(beta)
        return self._n[i] * self._sr[i] ** a * self._g0[i] ** b

    def quality_at(self, alpha: float, beta: float = 0.0) -> float:
        """Q at any (alpha, beta) for the included series."""
        if not self._called_compute:
            raise AttributeError("TransientCollapse.quality_at: call compute() first")
        return self._evaluate(float(alpha), float(beta))

    def label(self, multiline: bool = False) -> str:
        """Summary for figure titles (one line, or two with ``multiline``)."""
        if not self._called_compute:
            raise AttributeError("TransientCollapse.label: call compute() first")

        def pm(v, e):
            return f"{v:+.2f}" + (f" ± {e:.2f}" if math.isfinite(e) else "")

        txt = f"α = {pm(self._alpha, self.alpha_err)}"
        if self._beta_free:
            txt += f", β = {pm(self._beta, self.beta_err)}"
        ref = ", ".join(f"Q({k}) = {v:.2g}" for k, v in self._qref.items())
        verdict = "collapses" if self.collapsed else "no collapse"
        sep = "\n" if multiline else "; "
        return f"{txt}; Q = {self._q:.2g} (noise {self.noise_floor:.1g}) -> {verdict}{sep}{ref}"
