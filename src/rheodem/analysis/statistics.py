"""Statistics of correlated time series: block averages, transients, plateaus, power laws.

Shared by the run analysis (:mod:`rheodem.analysis.rheology`) and the rheometer-data
tools; everything here works on plain 1-D numpy arrays and has no notion of units
(the returned numbers carry the units of the input).

- :func:`block_average` -- mean and its standard error from the Flyvbjerg–Petersen
  blocking transformation, with the block size picked automatically by Jonsson's
  M-test (decorrelated blocks, not the raw standard deviation).
- :func:`statistical_inefficiency` -- g = 1 + 2 sum_t (1 - t/N) C(t) (Chodera 2016).
- :func:`detect_transient` -- first steady sample, by maximising the number of
  effectively uncorrelated samples of the remaining series (Chodera 2016).
- :func:`plateau` -- mean, error and linear drift of the trailing part of a series,
  with a significance test of the drift (``steady``).
- :func:`power_law_fit` -- ``y = prefactor * x**slope`` by (weighted) least squares
  on log10 y vs log10 x.

References:
    H. Flyvbjerg and H. G. Petersen, J. Chem. Phys. 91, 461 (1989).
    M. Jonsson, Phys. Rev. E 98, 043304 (2018) (automated blocking, M-test).
    J. D. Chodera, J. Chem. Theory Comput. 12, 1799 (2016).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

__all__ = [
    "BlockAverage",
    "Plateau",
    "PowerLawFit",
    "block_average",
    "blocking_levels",
    "statistical_inefficiency",
    "detect_transient",
    "plateau",
    "power_law_fit",
    "cycle_integrals",
    "interval_sums",
    "oscillatory_plateaus",
]


def _as_1d(x, name: str = "x") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


# --------------------------------------------------------------------------- blocking
@dataclass(frozen=True)
class BlockAverage:
    """Result of :func:`block_average`.

    Attributes:
        mean: sample mean of all samples.
        err: standard error of the mean, from the variance of decorrelated block means
            (``nan`` for fewer than two samples).
        n_blocks: number of blocks at the chosen blocking level.
        block_size: samples per block at the chosen level (a power of two).
        n_eff: effective number of independent samples, ``var(x) / err**2``
            (equals the number of samples for uncorrelated data).
        converged: False when the M-test found no decorrelated level and the last
            usable level (2 blocks) was taken; the error bar is then a lower bound.
    """

    mean: float
    err: float
    n_blocks: int
    block_size: int
    n_eff: float
    converged: bool = True

    def ci(self, level: float = 0.95) -> tuple[float, float]:
        """Two-sided confidence interval of the mean, Student t with ``n_blocks - 1`` dof."""
        if not np.isfinite(self.err) or self.n_blocks < 2:
            return (math.nan, math.nan)
        t = float(_st.t.ppf(0.5 + level / 2.0, self.n_blocks - 1))
        return (self.mean - t * self.err, self.mean + t * self.err)


def _levels(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Blocking table of a 1-D array: ``(n_k, s_k, g_k, sem_k)`` for levels with >= 2 blocks.

    ``s_k`` is the variance (ddof 0) of the ``n_k`` block means, ``g_k`` their lag-1
    autocovariance and ``sem_k = sqrt(s_k / (n_k - 1))``. When a level has an odd count
    its first block mean is dropped (the most recent data are kept).
    """
    ns, ss, gs = [], [], []
    while a.size >= 2:
        dev = a - a.mean()
        ns.append(a.size)
        ss.append(float((dev * dev).sum() / a.size))
        gs.append(float((dev[:-1] * dev[1:]).sum() / a.size))
        if a.size % 2:
            a = a[1:]
        a = 0.5 * (a[0::2] + a[1::2])
    n = np.array(ns, dtype=np.float64)
    s = np.array(ss)
    return n, s, np.array(gs), np.sqrt(s / (n - 1.0))


def blocking_levels(x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flyvbjerg–Petersen blocking table.

    At level k the series is reduced to ``n_k`` means of blocks of ``2**k`` samples
    (when a level has an odd count, its oldest block is dropped).

    Returns:
        ``(block_size, n_blocks, sem)``: for each level with at least two blocks, the
        block size, the number of blocks and the naive standard error of the mean of
        the block means, ``sqrt(var_k / (n_k - 1))`` (``var_k`` with ddof = 0).
    """
    n, _, _, sem = _levels(_as_1d(x))
    return 2 ** np.arange(n.size, dtype=np.int64), n.astype(np.int64), sem


def _m_test_level(n_k: np.ndarray, s_k: np.ndarray, g_k: np.ndarray) -> tuple[int, bool]:
    """Blocking level chosen by Jonsson's (2018) M-test.

    For each level k with ``n_k`` block means of variance ``s_k`` and lag-1
    autocovariance ``g_k``, ``M_j = sum_{k>=j} n_k ((n_k-1) s_k / n_k**2 + g_k)**2 / s_k**2``
    is chi-squared with (number of levels - j) degrees of freedom when the blocks at
    level j are decorrelated; the first level with ``M_j`` below its 99 % quantile is
    taken. Returns ``(level, found)``.
    """
    d = n_k.size
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = n_k * ((n_k - 1.0) * s_k / n_k**2 + g_k) ** 2 / s_k**2
    terms = np.where(np.isfinite(terms), terms, 0.0)
    m = np.cumsum(terms[::-1])[::-1]
    q = _st.chi2.ppf(0.99, np.arange(d, 0, -1))
    ok = np.nonzero(m < q)[0]
    if ok.size:
        return int(ok[0]), True
    return d - 1, False


def block_average(x) -> BlockAverage:
    """Mean and standard error of a correlated, stationary series by blocking.

    The series is repeatedly halved into means of neighbouring pairs (Flyvbjerg &
    Petersen 1989). Once blocks are longer than the correlation time their means are
    independent and ``sem_k = sqrt(var_k / (n_k - 1))`` reaches a plateau. The first
    decorrelated level j is found with Jonsson's M-test (2018). At that level the
    estimate is still biased low by a term ~ tau/B (B the block size), so the plateau
    value is extrapolated from levels j and j+1 assuming ``sem_B**2 = S (1 - c/B)``:
    ``err**2 = max(2 sem_{j+1}**2 - sem_j**2, sem_{j+1}**2)`` (for j >= 1 and when level
    j+1 has at least 8 blocks; for j = 0, uncorrelated data, ``err = sem_0``). The
    reported ``block_size`` and ``n_blocks`` are those of level j+1 when extrapolated.
    The mean is the plain mean of all samples.

    Args:
        x: ``(N,)`` samples (uniformly spaced in time; for a non-uniform series the
            blocks are of equal sample count, not of equal duration). Non-finite
            samples are dropped.

    Returns:
        :class:`BlockAverage`.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> r = block_average(rng.normal(size=4096))
        >>> abs(r.mean) < 4 * r.err and r.block_size == 1
        True
    """
    a = _as_1d(x)
    a = a[np.isfinite(a)]
    if a.size == 0:
        raise ValueError("block_average: no finite samples")
    mean = float(a.mean())
    if a.size < 2:
        return BlockAverage(mean, math.nan, int(a.size), 1, float(a.size), False)
    var = float(a.var())
    if a.size < 4 or var == 0.0:
        sem = math.sqrt(var / (a.size - 1))
        return BlockAverage(mean, sem, int(a.size), 1, float(a.size), a.size >= 4)
    n_k, s_k, g_k, sem_k = _levels(a)
    j, found = _m_test_level(n_k, s_k, g_k)
    level = j
    err2 = sem_k[j] ** 2
    if found and j >= 1 and j + 1 < n_k.size and n_k[j + 1] >= 8:
        level = j + 1
        err2 = max(2.0 * sem_k[j + 1] ** 2 - sem_k[j] ** 2, sem_k[j + 1] ** 2)
    err = math.sqrt(err2)
    n_eff = var / err2 if err2 > 0 else float(a.size)
    return BlockAverage(mean, err, int(n_k[level]), int(2**level), min(float(n_eff), float(a.size)), found)


# ------------------------------------------------------------------ correlation time
def _autocorrelation(a: np.ndarray) -> np.ndarray:
    """Normalised autocorrelation C(t), t = 0..N-1 (biased estimator, FFT)."""
    n = a.size
    dev = a - a.mean()
    nfft = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(dev, nfft)
    acf = np.fft.irfft(f * np.conj(f), nfft)[:n]
    if acf[0] <= 0:
        return np.zeros(n)
    # unbiased normalisation: divide lag t by (N - t)
    acf = acf / (n - np.arange(n))
    return acf / acf[0]


def statistical_inefficiency(x) -> float:
    """Statistical inefficiency ``g = 1 + 2 sum_{t>=1} (1 - t/N) C(t)`` (>= 1).

    The sum stops at the first lag where C(t) <= 0 (Chodera 2016); ``N / g`` is the
    number of effectively independent samples. Constant or very short series give 1.
    """
    a = _as_1d(x)
    n = a.size
    if n < 3 or np.ptp(a) == 0.0:
        return 1.0
    c = _autocorrelation(a)
    neg = np.nonzero(c[1:] <= 0.0)[0]
    stop = int(neg[0]) + 1 if neg.size else n
    t = np.arange(1, stop)
    g = 1.0 + 2.0 * float(((1.0 - t / n) * c[1:stop]).sum())
    return max(g, 1.0)


def detect_transient(x, n_candidates: int = 100, max_fraction: float = 0.75) -> int:
    """Index of the first steady sample of a series that relaxes to a steady state.

    Chodera's (2016) criterion: for candidate starts t0 the number of effectively
    uncorrelated samples of ``x[t0:]``, ``(N - t0) / g(x[t0:])``, is computed; the t0
    that maximises it is returned (ties: the earliest). Candidates are ``n_candidates``
    evenly spaced indices in ``[0, max_fraction * N]`` (deterministic).

    Args:
        x: ``(N,)`` samples, uniformly spaced.
        n_candidates: number of candidate starts.
        max_fraction: latest candidate as a fraction of N (keeps at least a quarter).

    Returns:
        The start index (0 when no transient is found or N < 8).
    """
    a = _as_1d(x)
    n = a.size
    if n < 8:
        return 0
    last = int(max_fraction * n)
    cands = np.unique(np.linspace(0, last, min(n_candidates, last + 1)).astype(np.int64))
    neff = np.array([(n - t0) / statistical_inefficiency(a[t0:]) for t0 in cands])
    return int(cands[int(np.argmax(neff))])


# --------------------------------------------------------------------------- plateau
@dataclass(frozen=True)
class Plateau:
    """Result of :func:`plateau`.

    Attributes:
        mean: mean of the window; err: its block-averaged standard error.
        slope: least-squares slope dy/dx over the window (units of y per unit of x).
        slope_err: its standard error, inflated by the statistical inefficiency of the
            window (``(err_block / err_naive)**2``) to account for correlation.
        steady: True when ``|slope| <= t_{(1+level)/2} * slope_err`` (no significant
            drift at the given level, default 95 %; Student t with ``max(n_eff - 2, 1)`` dof).
        start: index of the first sample of the window; n: samples in it.
        n_eff: effective independent samples of the window.
    """

    mean: float
    err: float
    slope: float
    slope_err: float
    steady: bool
    start: int
    n: int
    n_eff: float


def plateau(y, x=None, window: int | None = None, level: float = 0.95) -> Plateau:
    """Plateau value of a series and a test that it has no significant drift.

    Args:
        y: ``(N,)`` samples.
        x: ``(N,)`` abscissae (e.g. accumulated strain); default the sample index.
        window: number of trailing samples to use; default the part after
            :func:`detect_transient`. A window longer than the series uses all of it.
        level: confidence level of the drift test (0.95); the window is ``steady`` when
            the slope is inside its two-sided ``level`` interval around zero.

    Returns:
        :class:`Plateau` with mean, block-averaged error, linear trend and ``steady``.
    """
    ya = _as_1d(y, "y")
    n_all = ya.size
    if n_all == 0:
        raise ValueError("plateau: empty series")
    xa = np.arange(n_all, dtype=np.float64) if x is None else _as_1d(x, "x")
    if xa.shape != ya.shape:
        raise ValueError("plateau: x and y must have the same length")
    if window is None:
        start = detect_transient(ya)
    else:
        if window < 1:
            raise ValueError("plateau: window must be >= 1")
        start = max(n_all - int(window), 0)
    yw, xw = ya[start:], xa[start:]
    n = yw.size
    ba = block_average(yw)
    if n < 3 or np.ptp(xw) == 0.0:
        return Plateau(ba.mean, ba.err, math.nan, math.nan, True, start, n, ba.n_eff)
    xm = xw.mean()
    sxx = ((xw - xm) ** 2).sum()
    slope = float(((xw - xm) * (yw - yw.mean())).sum() / sxx)
    resid = yw - yw.mean() - slope * (xw - xm)
    s2 = float((resid**2).sum() / (n - 2))
    naive_sem = math.sqrt(yw.var() / (n - 1)) if n > 1 else math.nan
    g = (ba.err / naive_sem) ** 2 if naive_sem > 0 and np.isfinite(ba.err) else 1.0
    g = max(g, 1.0)
    slope_err = math.sqrt(s2 / sxx * g)
    dof = max(n / g - 2.0, 1.0)
    tcrit = float(_st.t.ppf(0.5 + 0.5 * level, dof))
    steady = bool(abs(slope) <= tcrit * slope_err) if slope_err > 0 else bool(slope == 0.0)
    return Plateau(ba.mean, ba.err, slope, slope_err, steady, int(start), int(n), float(n / g))


# ---------------------------------------------------------------------- power laws
@dataclass(frozen=True)
class PowerLawFit:
    """Result of :func:`power_law_fit`: ``y = prefactor * x**slope``.

    Attributes:
        slope: exponent; slope_err: its standard error; slope_ci95: 95 % confidence
            interval (Student t, n - 2 dof).
        prefactor: ``10**intercept`` (units of y per unit of x**slope);
        prefactor_err: its standard error (propagated from the intercept).
        n: number of points used; r2: coefficient of determination in log space
            (weighted when errors are given).
    """

    slope: float
    slope_err: float
    slope_ci95: tuple[float, float]
    prefactor: float
    n: int
    r2: float
    prefactor_err: float = math.nan

    def __call__(self, x):
        """Evaluate the fitted power law at ``x``."""
        return self.prefactor * np.asarray(x, dtype=np.float64) ** self.slope


def power_law_fit(x, y, yerr=None, xmin: float | None = None, xmax: float | None = None,
                  absolute_sigma: bool = False) -> PowerLawFit:
    """Least-squares power law ``y = C x**s`` on ``log10 y = log10 C + s log10 x``.

    Points with non-positive or non-finite x or y, or outside ``[xmin, xmax]``, are
    dropped. With ``yerr`` the fit is weighted by ``1 / sigma_log**2`` with
    ``sigma_log = yerr / (y ln 10)``. The parameter covariance is scaled by the reduced
    chi-squared (as ``scipy.optimize.curve_fit`` with ``absolute_sigma=False``) unless
    ``absolute_sigma`` is True, in which case ``yerr`` are taken as true standard
    deviations.

    Returns:
        :class:`PowerLawFit`. Needs at least two points (``slope_err`` is nan for two).
    """
    xa, ya = _as_1d(x, "x"), _as_1d(y, "y")
    if xa.shape != ya.shape:
        raise ValueError("power_law_fit: x and y must have the same length")
    ea = None if yerr is None else _as_1d(yerr, "yerr")
    if ea is not None and ea.shape != ya.shape:
        raise ValueError("power_law_fit: yerr must have the length of y")
    keep = np.isfinite(xa) & np.isfinite(ya) & (xa > 0) & (ya > 0)
    if xmin is not None:
        keep &= xa >= xmin
    if xmax is not None:
        keep &= xa <= xmax
    if ea is not None:
        keep &= np.isfinite(ea) & (ea > 0)
    lx, ly = np.log10(xa[keep]), np.log10(ya[keep])
    n = lx.size
    if n < 2 or np.ptp(lx) == 0.0:
        raise ValueError(f"power_law_fit: need at least two distinct positive x, got {n}")
    w = np.ones(n) if ea is None else (ya[keep] * math.log(10.0) / ea[keep]) ** 2
    a = np.column_stack([np.ones(n), lx])
    aw = a * w[:, None]
    cov = np.linalg.inv(a.T @ aw)
    beta = cov @ (aw.T @ ly)
    resid = ly - a @ beta
    chi2 = float((w * resid**2).sum())
    ybar = float((w * ly).sum() / w.sum())
    sst = float((w * (ly - ybar) ** 2).sum())
    r2 = 1.0 - chi2 / sst if sst > 0 else 1.0
    dof = n - 2
    if ea is None or not absolute_sigma:
        cov = cov * (chi2 / dof) if dof > 0 else cov * math.nan
    slope, inter = float(beta[1]), float(beta[0])
    serr = float(math.sqrt(cov[1, 1])) if np.isfinite(cov[1, 1]) else math.nan
    ierr = float(math.sqrt(cov[0, 0])) if np.isfinite(cov[0, 0]) else math.nan
    if dof > 0 and np.isfinite(serr):
        t = float(_st.t.ppf(0.975, dof))
        ci = (slope - t * serr, slope + t * serr)
    else:
        ci = (math.nan, math.nan)
    pref = 10.0**inter
    return PowerLawFit(slope, serr, ci, pref, int(n), float(r2), pref * math.log(10.0) * ierr)


# --------------------------------------------------------------------------- cycles
def oscillatory_plateaus(eta1: np.ndarray, eta2: np.ndarray, gamma_tot: np.ndarray,
                         window: int) -> tuple[Plateau, Plateau]:
    """Plateaus of the per-cycle eta' and eta'' over the trailing ``window`` cycles, each with
    its drift test at the 97.5 % level, so that "both steady" keeps ~95 % overall (Bonferroni).

    This is the steady-state test of ``rheodem analyze`` and of ``[flow] until_steady``.
    """
    p1 = plateau(eta1, x=gamma_tot, window=window, level=0.975)
    p2 = plateau(eta2, x=gamma_tot, window=window, level=0.975)
    return p1, p2


def interval_sums(t: np.ndarray, g: np.ndarray, edges: np.ndarray, tol: float = 1e-9) -> np.ndarray | None:
    """Sums over ``[edges[m], edges[m+1]]`` of per-row interval integrals ``g``: the row at
    ``t[k]`` holds the integral over ``(t[k-1], t[k]]`` (the dense output's ``int_*`` columns
    of ``stress.csv``), so the sum over the rows in ``(edges[m], edges[m+1]]`` is exact.

    Args:
        t: ``(n,)`` increasing row times [time].
        g: ``(n,)`` or ``(n, k)`` interval integrals.
        edges: ``(m + 1,)`` boundaries.
        tol: how far (relative to the mean row spacing) an edge may be from its row.

    Returns:
        ``(m,)`` or ``(m, k)`` sums, or None when an edge is not a row time (the integrals of
        the rows cannot be split there).
    """
    t = np.asarray(t, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    e = np.asarray(edges, dtype=np.float64)
    if t.size < 2 or e.size < 2:
        return None
    eps = tol * (t[-1] - t[0]) / (t.size - 1)
    k = np.clip(np.searchsorted(t, e - eps, side="left"), 0, t.size - 1)
    if np.any(np.abs(t[k] - e) > eps):
        return None
    csum = np.concatenate([np.zeros((1,) + g.shape[1:]), np.cumsum(g, axis=0)])
    return csum[k[1:] + 1] - csum[k[:-1] + 1]


def cycle_integrals(t: np.ndarray, f: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Trapezoid integrals of sampled ``f(t)`` over ``[edges[m], edges[m+1]]``.

    Samples need not be uniform; a boundary between samples is inserted with the
    linearly interpolated value (so the result is the trapezoid rule on the samples
    plus the boundary points). ``f`` may be ``(n,)`` or ``(n, k)``.

    Args:
        t: ``(n,)`` increasing sample times [time].
        f: samples of the integrand.
        edges: ``(m + 1,)`` increasing boundaries within ``[t[0], t[-1]]``.

    Returns:
        ``(m,)`` or ``(m, k)`` integrals [f x time].
    """
    t = np.asarray(t, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    dt = np.diff(t)
    seg = 0.5 * dt.reshape((-1,) + (1,) * (f.ndim - 1)) * (f[1:] + f[:-1])
    big_f = np.concatenate([np.zeros((1,) + f.shape[1:]), np.cumsum(seg, axis=0)])
    e = np.asarray(edges, dtype=np.float64)
    k = np.clip(np.searchsorted(t, e, side="right") - 1, 0, t.size - 2)
    w = ((e - t[k]) / (t[k + 1] - t[k])).reshape((-1,) + (1,) * (f.ndim - 1))
    fb = f[k] + w * (f[k + 1] - f[k])
    fe = big_f[k] + 0.5 * (e - t[k]).reshape(w.shape) * (f[k] + fb)
    return np.diff(fe, axis=0)
