"""The relaxation of repulsive oscillatory shear towards its absorbing state, as a law.

For a repulsive suspension in oscillatory shear the long-time value is known exactly:
the absorbing state, no pair inside any interaction range, eta' = eta_inf = 1 + 2.5 phi
(the Stokes drag and the Einstein term alone). With it, every run gives

- its excess ``e(n) = eta'(n) - eta_inf`` and the fraction still to relax
  ``f(n) = e(n) / e(1)``;
- ``n_half``: the cycle at which ``f`` first falls to 1/2 (log-linear interpolation of e
  between the two cycles around the crossing); a run that ends before (the cap) gives a
  lower bound only (``censored``);
- ``n_absorbing``: the cycle at which the run stopped absorbing (``stop.reason``), or a lower
  bound (the cycles run) when it did not;
- the same in accumulated strain, ``gamma_tot = 4 gamma0 n`` (the rheometer's variable).

:class:`RelaxationLaw` fits ``tau = C Sr^a gamma0^b`` (``tau`` = n_half or n_absorbing)
by least squares in logs over every uncensored realisation, with confidence intervals from
a bootstrap over packings (all the points of a packing are drawn together, so the scatter
between packings, not only the fit residuals, sets the error), and reports the ensemble
of each point (mean and standard error of log10 tau over its packings). Censored points are
left out of the fit and listed: the law is then conditional on tau < cap, which biases
it low where a point is censored for some packings only (those are flagged).

:func:`master_curve` gives ``(n / tau(Sr, gamma0), f(n))`` of every case for the collapse
figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from rheodem.analysis.base import Compute, computed_property

__all__ = ["CaseRelaxation", "case_relaxation", "RelaxationLaw", "master_curve"]


@dataclass(frozen=True)
class CaseRelaxation:
    """The relaxation of one run (cycles are 1-based; see the module docstring).

    Attributes:
        eta_inf: the exact limit used; excess_first: e(1).
        n_half: half-relaxation cycle (nan when censored); n_half_bound: n_half, or the
            last cycle run when censored (a lower bound).
        censored: the run ended before f fell to 1/2.
        n_absorbing: the cycle of the absorbing stop (nan when the run did not stop so);
            n_absorbing_bound: it, or the cycles run (a lower bound).
        remaining: f at the last cycle run; cycles: cycles run.
    """

    eta_inf: float
    excess_first: float
    n_half: float
    n_half_bound: float
    censored: bool
    n_absorbing: float
    n_absorbing_bound: float
    remaining: float
    cycles: int


def case_relaxation(eta_prime: Sequence[float], eta_inf: float, absorbing_cycle: float | None = None) -> CaseRelaxation:
    """The relaxation of one run from its per-cycle eta' (cycles 1..N) and the exact limit.

    Raises:
        ValueError: an empty or non-finite series, or a first cycle that is not above the limit.
    """
    e = np.asarray(eta_prime, np.float64) - float(eta_inf)
    if e.size == 0 or not np.all(np.isfinite(e)):
        raise ValueError("eta_prime: needs at least one finite cycle")
    if not e[0] > 0:
        raise ValueError(f"eta_prime: the first cycle ({e[0] + eta_inf:.6g}) is not above the limit {eta_inf:.6g}")
    f = e / e[0]
    below = np.nonzero(f <= 0.5)[0]
    n_abs = float(absorbing_cycle) if absorbing_cycle is not None else math.nan
    abs_bound = n_abs if math.isfinite(n_abs) else float(e.size)
    if below.size == 0:
        return CaseRelaxation(float(eta_inf), float(e[0]), math.nan, float(e.size), True, n_abs, abs_bound,
                              float(f[-1]), int(e.size))
    k = int(below[0])
    if k == 0:
        nh = 1.0
    else:  # log-linear between cycles k (f > 1/2) and k + 1 (f <= 1/2), 1-based
        f0, f1 = f[k - 1], f[k]
        if f1 > 0:
            nh = k + (math.log(f0) - math.log(0.5)) / (math.log(f0) - math.log(f1))
        else:
            nh = k + (f0 - 0.5) / (f0 - f1)
    return CaseRelaxation(float(eta_inf), float(e[0]), float(nh), float(nh), False, n_abs, abs_bound, float(f[-1]),
                          int(e.size))


def master_curve(eta_prime: Sequence[float], eta_inf: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``(n / tau, f(n))`` of one run (f = (eta' - eta_inf) / (eta'(1) - eta_inf))."""
    e = np.asarray(eta_prime, np.float64) - float(eta_inf)
    n = np.arange(1, e.size + 1, dtype=np.float64)
    return n / float(tau), e / e[0]


class RelaxationLaw(Compute):
    """Fit ``tau = C Sr^a gamma0^b`` over an ensemble of runs (see the module docstring).

    Args:
        n_bootstrap: bootstrap replicates over packings (1000).
        level: confidence level of the intervals (0.95).
        seed: the bootstrap's random seed.

    Example::

        law = RelaxationLaw().compute(tau, sr, gamma0, packing, censored)
        law.a, law.a_ci, law.b, law.b_ci, law.prefactor
    """

    def __init__(self, n_bootstrap: int = 1000, level: float = 0.95, seed: int = 0):
        if int(n_bootstrap) < 0:
            raise ValueError(f"n_bootstrap must be >= 0, got {n_bootstrap}")
        if not 0.0 < level < 1.0:
            raise ValueError(f"level must be in (0, 1), got {level}")
        self.n_bootstrap = int(n_bootstrap)
        self.level = float(level)
        self.seed = int(seed)

    def _settings(self) -> dict[str, Any]:
        return {"n_bootstrap": self.n_bootstrap, "level": self.level, "seed": self.seed}

    def compute(self, tau, sr, gamma0, packing, censored=None) -> "RelaxationLaw":
        """Args: ``(M,)`` arrays: tau (cycles, > 0), Sr, gamma0, a packing label per run
        (any hashable), and whether tau is only a lower bound (left out of the fit).

        Raises:
            ValueError: lengths differ, or fewer than 4 uncensored runs / 2 distinct Sr.
        """
        tau = np.asarray(tau, np.float64)
        sr = np.asarray(sr, np.float64)
        g0 = np.asarray(gamma0, np.float64)
        pk = np.asarray(packing, dtype=object)
        cen = np.zeros(tau.size, bool) if censored is None else np.asarray(censored, bool)
        m = tau.size
        for name, arr in (("sr", sr), ("gamma0", g0), ("packing", pk), ("censored", cen)):
            if arr.shape != (m,):
                raise ValueError(f"{name}: length {arr.shape} differs from that of tau ({m})")
        use = ~cen & np.isfinite(tau) & (tau > 0)
        if use.sum() < 4 or np.unique(sr[use]).size < 2:
            raise ValueError(f"tau: needs at least 4 uncensored runs over 2 or more Sr (got {int(use.sum())})")
        self._fit_b = np.unique(g0[use]).size >= 2
        self._data = (tau, sr, g0, pk, cen, use)
        coef, cov, resid = self._ols(use)
        self._coef, self._cov = coef, cov
        self._resid_sd = float(np.sqrt(np.mean(resid ** 2)))
        self._boot = self._bootstrap(use)
        self._points = self._ensemble()
        self._mark_computed()
        return self

    def _design_rows(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Design matrix (1, log10 Sr[, log10 gamma0]) and log10 tau of the runs ``idx``."""
        tau, sr, g0 = self._data[0], self._data[1], self._data[2]
        cols = [np.ones(idx.size), np.log10(sr[idx])]
        if self._fit_b:
            cols.append(np.log10(g0[idx]))
        return np.stack(cols, axis=1), np.log10(tau[idx])

    def _ols(self, rows: np.ndarray):
        X, y = self._design_rows(np.nonzero(rows)[0])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        resid = y - X @ coef
        dof = max(X.shape[0] - X.shape[1], 1)
        s2 = float(resid @ resid / dof)
        cov = s2 * np.linalg.pinv(X.T @ X)
        return coef, cov, resid

    def _bootstrap(self, use: np.ndarray) -> np.ndarray:
        pk = self._data[3]
        labels = list(dict.fromkeys(pk[use].tolist()))
        if self.n_bootstrap == 0 or len(labels) < 2:
            return np.empty((0, self._coef.size))
        rng = np.random.default_rng(self.seed)
        reps = []
        for _ in range(self.n_bootstrap):
            draw = rng.integers(0, len(labels), len(labels))
            rows = np.concatenate([np.nonzero(use & (pk == labels[d]))[0] for d in draw])
            Xb, yb = self._design_rows(rows)
            if np.unique(Xb[:, 1]).size < 2 or (self._fit_b and np.unique(Xb[:, 2]).size < 2):
                continue  # a draw that cannot determine the exponents
            c, *_ = np.linalg.lstsq(Xb, yb, rcond=None)
            reps.append(c)
        return np.array(reps)

    def _ensemble(self) -> list[dict[str, Any]]:
        tau, sr, g0, pk, cen, _ = self._data
        out = []
        for s, g in sorted({(float(a), float(b)) for a, b in zip(sr, g0)}):
            sel = (sr == s) & (g0 == g)
            ok = sel & ~cen & np.isfinite(tau) & (tau > 0)
            lt = np.log10(tau[ok])
            k = int(ok.sum())
            out.append({"sr": s, "gamma0": g, "runs": int(sel.sum()), "uncensored": k,
                        "partly_censored": bool(0 < k < sel.sum()),
                        "log10_tau_mean": float(lt.mean()) if k else math.nan,
                        "log10_tau_sd": float(lt.std(ddof=1)) if k > 1 else math.nan,
                        "log10_tau_sem": float(lt.std(ddof=1) / math.sqrt(k)) if k > 1 else math.nan,
                        "tau_lower_bound": float(np.max(tau[sel & cen])) if (sel & cen).any() else math.nan})
        return out

    # ------------------------------------------------------------------ results
    def _ci(self, k: int) -> tuple[float, float]:
        if self._boot.shape[0] < 10:
            z = 1.959963984540054
            se = math.sqrt(self._cov[k, k])
            return (float(self._coef[k] - z * se), float(self._coef[k] + z * se))
        lo, hi = np.percentile(self._boot[:, k], [50 * (1 - self.level), 50 * (1 + self.level)])
        return float(lo), float(hi)

    @computed_property
    def a(self) -> float:
        """Exponent of Sr."""
        return float(self._coef[1])

    @computed_property
    def a_ci(self) -> tuple[float, float]:
        return self._ci(1)

    @computed_property
    def b(self) -> float:
        """Exponent of gamma0 (nan with a single gamma0)."""
        return float(self._coef[2]) if self._fit_b else math.nan

    @computed_property
    def b_ci(self) -> tuple[float, float]:
        return self._ci(2) if self._fit_b else (math.nan, math.nan)

    @computed_property
    def prefactor(self) -> float:
        """C [cycles] (tau at Sr = 1, gamma0 = 1)."""
        return float(10.0 ** self._coef[0])

    @computed_property
    def log10_prefactor_ci(self) -> tuple[float, float]:
        return self._ci(0)

    @computed_property
    def scatter(self) -> float:
        """RMS residual of log10 tau about the law (packing-to-packing scatter plus misfit)."""
        return self._resid_sd

    @computed_property
    def points(self) -> list[dict[str, Any]]:
        """Per (Sr, gamma0): runs, uncensored, mean / sd / sem of log10 tau, censoring."""
        return self._points

    @computed_property
    def n_used(self) -> int:
        return int(self._data[5].sum())

    def predict(self, sr, gamma0) -> np.ndarray:
        """tau of the law at (Sr, gamma0) [cycles]."""
        if not self._called_compute:
            raise AttributeError("RelaxationLaw.predict: call compute() first")
        x = [np.ones_like(np.asarray(sr, float)), np.log10(sr)]
        if self._fit_b:
            x.append(np.log10(gamma0))
        return 10.0 ** (np.stack(np.broadcast_arrays(*x), axis=-1) @ self._coef)

    def to_dict(self) -> dict[str, Any]:
        def f(v):
            return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v

        return {"prefactor": f(self.prefactor), "log10_prefactor_ci": [f(v) for v in self.log10_prefactor_ci],
                "a": f(self.a), "a_ci": [f(v) for v in self.a_ci], "b": f(self.b), "b_ci": [f(v) for v in self.b_ci],
                "scatter_log10": f(self.scatter), "n_used": self.n_used, "n_bootstrap": int(self._boot.shape[0]),
                "level": self.level,
                "points": [{k: f(v) for k, v in p.items()} for p in self.points]}
