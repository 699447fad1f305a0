"""The reversibility threshold of oscillatory shear: is a run absorbing, active or still
relaxing, how fast does it get there, and where is the critical amplitude gamma_c?

Random organisation (Pine et al., Nature 2005; Corté et al., Nature Physics 2008): below a
critical strain amplitude gamma_c a periodically sheared non-Brownian suspension finds a
configuration in which no irreversible interaction acts any more (absorbing); above it the
particles keep moving from cycle to cycle (active, diffusive), with a steady active
fraction that vanishes at gamma_c. The time to reach either state diverges at gamma_c.

Per run (:func:`activity_relaxation`, from the per-cycle columns of ``activity.csv``), with
the gradient diffusivity D_yy(n) = <dy^2> / 2 per cycle [a^2 / cycle] as the order parameter:

- ``state``: ``"absorbing"`` when the run stopped absorbing (a whole cycle in which no force
  but lubrication acted: :mod:`rheodem.observers.strobe`); ``"quiet"`` when the last
  window's D_yy is below ``d_min`` (:data:`D_MIN`; the reversible side: no diffusion, though
  weak repulsion may keep pushing pairs by far less than a radius per cycle, so that the
  model's strict absorbing state is not reached); ``"active"`` when D_yy is at or above
  ``d_min`` and has no drift between its last quarter and the quarter ending at about n/2
  (:func:`rheodem.analysis.drift.slow_drift`, floor 0); otherwise ``"relaxing"`` (the run
  ended on the way: undecided, its time a lower bound). Absorbing and quiet runs are the
  reversible side of gamma_c;
- ``tau`` [cycles]: least-squares fit of D(n) = D_inf + (D_1 - D_inf) exp(-(n - 1) / tau),
  with D_inf = 0 on the reversible side and free (>= 0) otherwise; ``tau_censored`` when
  the run did not reach its state (relaxing) or the fit puts tau beyond the run;
- ``d_yy``: the last window's D_yy (the steady diffusivity of an active run), and ``f_last``:
  the last window's active fraction at the record's threshold (reported, not used);
- ``n_state`` [cycles]: when the run was in its state: the absorbing cycle; the first cycle
  from which D_yy stays below ``d_min`` (quiet); the cycle of the steady stop, or the last one
  (active: an upper bound, the drift test needs two windows); the cycles run (relaxing: a
  lower bound, ``n_state_bound``).

:class:`ThresholdEstimate` turns runs at several amplitudes and packings into gamma_c:

- the bracket: the largest amplitude at which every packing absorbed and the smallest at
  which every packing is active (``gamma_lo``, ``gamma_hi``; None when missing);
- ``gamma_half``: where the fraction of active packings crosses 1/2 (linear interpolation
  between amplitudes; the finite-size estimate);
- the onset fit D_inf = A (gamma0 - gamma_c)^beta over the active runs (beta = 1 with fewer
  than three active amplitudes, free otherwise), its Student-t interval from the fit's
  covariance (95 % coverage measured on synthetic ensembles: tests/test_threshold.py), and
  the spread over bootstrap draws of the packings as a check;
- whether the onset fit is pinned at the bracket's reversible end (``onset["pinned"]``): the
  fit would put gamma_c below an amplitude at which every packing is reversible, so it only
  says gamma_c is at or above that amplitude. gamma_c is then the middle of the reversible
  bracket (from that amplitude to the first at which no packing went reversible, active or
  still relaxing) and its interval that bracket.

:class:`RelaxationLaw` fits tau ~ |gamma0 - gamma_c|^-nu on each side of gamma_c from
per-amplitude relaxation times (the time to the quiet state below, the approach to the active
plateau above: :func:`rheodem.sweep.threshold_study.relaxation_times`), with nu at the ends of
gamma_c's interval, since near gamma_c the exponent depends on where gamma_c is.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.drift import slow_drift

__all__ = ["ActivityRelaxation", "activity_relaxation", "ThresholdEstimate", "RelaxationLaw", "plateau_approach",
           "STATES", "REVERSIBLE", "D_MIN"]

#: The states of a run, in the order of the phase map; the first two are the reversible side.
STATES = ("absorbing", "quiet", "relaxing", "active")
REVERSIBLE = ("absorbing", "quiet")


@dataclass(frozen=True)
class ActivityRelaxation:
    """One run's state and relaxation (see the module docstring; times in cycles)."""

    state: str
    cycles: int
    tau: float
    tau_err: float
    tau_censored: bool
    f_first: float
    f_last: float
    f_last_err: float
    d_yy: float
    d_yy_err: float
    n_absorbing: float
    drift_steady: bool
    n_state: float = math.nan
    n_state_bound: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def _fit_decay(n: np.ndarray, f: np.ndarray, free_limit: bool) -> tuple[float, float, float]:
    """(tau, tau_err, f_inf) of f(n) = f_inf + (f_1 - f_inf) exp(-(n - n_1) / tau); nan when the
    series does not decay (no excess over its limit to fit)."""
    from scipy.optimize import curve_fit

    n0 = float(n[0])
    f1 = float(f[0])
    tail = f[-max(3, f.size // 5):]
    f_end = float(np.mean(tail)) if free_limit else 0.0
    scale = float(np.max(np.abs(f))) if f.size else 0.0
    if not scale > 0 or f1 - f_end <= max(3.0 * float(np.std(tail)), 1e-3 * scale):
        return math.nan, math.nan, f_end
    # a first guess from the 1/e crossing
    target = f_end + (f1 - f_end) / math.e
    below = np.nonzero(f <= target)[0]
    tau0 = max(float(n[below[0]] - n0), 0.5) if below.size else float(n[-1] - n0 + 1.0)

    if free_limit:
        def model(x, tau, finf):
            return finf + (f1 - finf) * np.exp(-(x - n0) / tau)
        p0, lo, hi = [tau0, max(f_end, 0.0)], [1e-3, 0.0], [1e7, 2.0 * scale]
    else:
        def model(x, tau):
            return f1 * np.exp(-(x - n0) / tau)
        p0, lo, hi = [tau0], [1e-3], [1e7]
    try:
        p, cov = curve_fit(model, n.astype(float), f.astype(float), p0=p0, bounds=(lo, hi), maxfev=20000)
    except (RuntimeError, ValueError):
        return math.nan, math.nan, f_end
    err = float(math.sqrt(cov[0, 0])) if np.all(np.isfinite(cov)) else math.nan
    return float(p[0]), err, float(p[1]) if free_limit else 0.0


#: Smallest steady gradient diffusivity D_yy [a^2 / cycle] of an active (diffusive) run. The
#: model's runs fall on either side by orders of magnitude (0.2 against 4e-4 at phi = 0.40,
#: gamma0 = 1.5 and 1.0, Sr_repl 1e-2): any value in [1e-3, 1e-1] gives the same states.
D_MIN = 1e-2


def activity_relaxation(cycle: Sequence[float], msd_y: Sequence[float], stop_reason: str | None,
                        active_fraction: Sequence[float] | None = None, window: int = 10, d_min: float = D_MIN,
                        level: float = 0.95) -> ActivityRelaxation:
    """The state and relaxation of one oscillatory run from its per-cycle stroboscopic record.

    The order parameter is the gradient diffusivity D_yy(n) = <dy^2>(n) / 2 per cycle (the
    stroboscopic mean-square displacement along the gradient, Pine et al. 2005): continuous,
    and free of the threshold that the active fraction needs (with the 0.01 a threshold of
    ``activity.csv`` a weakly repulsive suspension keeps most particles "active" at
    displacements of 0.02 a per cycle, four orders of magnitude below the diffusive state).

    Args:
        cycle: cycle numbers (1..n) of the rows.
        msd_y: per-cycle stroboscopic <dy^2> [a^2].
        stop_reason: run.json's ``stop.reason`` (``"absorbing"``, ``"steady"``, ``"cap"``, ...).
        active_fraction: f(n) (displacement above the record's threshold), reported, or None.
        window: cycles of the steady window (the last ``window`` cycles).
        d_min: smallest steady D_yy [a^2 / cycle] of an active run (:data:`D_MIN`).
        level: confidence level of the drift test.

    Raises:
        ValueError: no rows, or rows that are not finite.
    """
    n = np.asarray(cycle, np.float64)
    d = 0.5 * np.asarray(msd_y, np.float64)
    if n.size == 0 or n.size != d.size or not (np.all(np.isfinite(n)) and np.all(np.isfinite(d))):
        raise ValueError("activity_relaxation: needs matching finite cycle and msd_y rows")
    order = np.argsort(n, kind="stable")
    n, d = n[order], d[order]
    f = None if active_fraction is None else np.asarray(active_fraction, np.float64)[order]
    cycles = int(round(n[-1]))
    nan = math.nan
    last = n > n[-1] - window
    f_first = float(f[0]) if f is not None else nan
    f_last = float(np.mean(f[last])) if f is not None else nan
    if stop_reason == "absorbing":
        tau, tau_err, _ = _fit_decay(n, d, free_limit=False)
        return ActivityRelaxation("absorbing", cycles, tau, tau_err, False, f_first, 0.0, 0.0, 0.0, 0.0,
                                  float(n[-1]), True, float(n[-1]), False)
    # a long window: a ten-cycle one cannot see a decay over hundreds of cycles in the noise
    drift = slow_drift(d, n, float(max(window, n.size // 4)), 0.0, level)
    d_last = float(np.mean(d[last]))
    d_err = float(np.std(d[last], ddof=1) / math.sqrt(last.sum())) if last.sum() > 1 else nan
    f_err = float(np.std(f[last], ddof=1) / math.sqrt(last.sum())) if f is not None and last.sum() > 1 else nan
    if d_last < d_min:
        tau, tau_err, _ = _fit_decay(n, d, free_limit=False)
        above = np.nonzero(d >= d_min)[0]
        n_quiet = float(n[above[-1] + 1]) if above.size and above[-1] + 1 < n.size else float(n[0])
        return ActivityRelaxation("quiet", cycles, tau, tau_err, False, f_first, f_last, f_err, d_last, d_err, nan,
                                  bool(drift.steady), n_quiet, False)
    tau, tau_err, _ = _fit_decay(n, d, free_limit=True)
    active = bool(drift.steady)
    censored = (not active) or (math.isfinite(tau) and tau > n[-1] - n[0])
    if not active and not math.isfinite(tau):
        tau = float(n[-1])  # no decay seen: the run's length bounds tau from below
    return ActivityRelaxation("active" if active else "relaxing", cycles, tau, tau_err, bool(censored), f_first,
                              f_last, f_err, d_last, d_err, nan, active, float(n[-1]), not active)


def _onset_fit(g: np.ndarray, state: np.ndarray, order: np.ndarray, lo: float | None) -> dict[str, Any] | None:
    """D_inf = A (gamma0 - gamma_c)^beta over the active runs (beta free with three or more
    active amplitudes, else 1), gamma_c above ``lo`` (the bracket's reversible end, if any);
    None when it cannot be fitted."""
    from scipy.optimize import curve_fit

    m = (state == "active") & np.isfinite(order) & (order > 0)
    amps = np.unique(g[m])
    if amps.size < 2:
        return None
    x, y = g[m], order[m]
    lo_bound = float(lo) if lo is not None else 0.0
    upper = float(amps.min()) - 1e-9
    if upper <= lo_bound:
        lo_bound = 0.0
    free_beta = amps.size >= 3
    try:
        if free_beta:
            def model(xx, a_, gc, beta):
                return a_ * np.clip(xx - gc, 1e-12, None) ** beta
            p0 = [float(y.max() / max(x.max() - lo_bound, 1e-6)), 0.5 * (lo_bound + upper), 1.0]
            p, cov = curve_fit(model, x, y, p0=p0, bounds=([0, lo_bound, 0.05], [np.inf, upper, 5.0]),
                               maxfev=20000)
            gc, err, dof = float(p[1]), float(math.sqrt(cov[1, 1])), int(m.sum()) - 3
            beta, amp = float(p[2]), float(p[0])
        else:
            # two amplitudes: the straight line through the runs, extrapolated to D = 0
            (slope, icpt), cov = np.polyfit(x, y, 1, cov=True) if m.sum() > 3 else (np.polyfit(x, y, 1), None)
            if not slope > 0:
                return None
            gc, beta, amp, dof = float(-icpt / slope), 1.0, float(slope), int(m.sum()) - 2
            err = math.nan
            if cov is not None:  # delta method for -icpt / slope
                grad = np.array([icpt / slope ** 2, -1.0 / slope])
                err = float(math.sqrt(max(grad @ cov @ grad, 0.0)))
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return None
    if not (dof > 0 and math.isfinite(err)):
        err, dof = math.nan, max(dof, 0)
    # at the lower bound: the active runs alone would put gamma_c below an all-reversible amplitude
    pinned = bool(free_beta and lo_bound > 0 and gc - lo_bound <= 1e-6 * max(1.0, lo_bound))
    return {"gamma_c": gc, "gamma_c_err": err, "dof": dof, "beta": beta, "amplitude": amp,
            "beta_fixed": not free_beta, "runs": int(m.sum()), "amplitudes": int(amps.size), "pinned": pinned}


class ThresholdEstimate(Compute):
    """gamma_c from runs at several amplitudes and packings (see the module docstring).

    Args:
        n_bootstrap: bootstrap resamplings of the packings for the onset fit's interval.
        level: confidence level of the intervals.
        seed: random seed of the bootstrap.
    """

    def __init__(self, n_bootstrap: int = 1000, level: float = 0.95, seed: int = 0):
        self.n_bootstrap = int(n_bootstrap)
        self.level = float(level)
        self.seed = int(seed)

    def _settings(self) -> dict[str, Any]:
        return {"n_bootstrap": self.n_bootstrap, "level": self.level, "seed": self.seed}

    def compute(self, gamma0, packing, state, order) -> "ThresholdEstimate":
        """Args: per run, the amplitude, the packing label, the state (:data:`STATES`) and the
        steady order parameter (D_yy of the last window). (The relaxation times are
        :class:`RelaxationLaw`'s.)"""
        g = np.asarray(gamma0, np.float64)
        pk = np.asarray(packing, dtype=object)
        st = np.asarray(state, dtype=object)
        fi = np.asarray(order, np.float64)
        if not (g.size == pk.size == st.size == fi.size) or g.size == 0:
            raise ValueError("ThresholdEstimate.compute: needs one value per run in every argument")
        bad = sorted(set(st) - set(STATES))
        if bad:
            raise ValueError(f"ThresholdEstimate.compute: unknown state(s) {bad}; allowed {STATES}")
        self._g, self._pk, self._st, self._fi = g, pk, st, fi
        amps = np.unique(g)
        self._table = []
        for a in amps:
            m = g == a
            row = {"gamma0": float(a), "runs": int(m.sum())}
            row.update({s_: int(np.sum(st[m] == s_)) for s_ in STATES})
            self._table.append(row)
        all_abs = [r["gamma0"] for r in self._table if sum(r[s_] for s_ in REVERSIBLE) == r["runs"]]
        all_act = [r["gamma0"] for r in self._table if r["active"] == r["runs"]]
        self._lo = max(all_abs) if all_abs else None
        above = [a for a in all_act if self._lo is None or a > self._lo]
        self._hi = min(above) if above else None
        # the smallest amplitude above lo at which no packing went reversible (active or still relaxing)
        none_rev = [r["gamma0"] for r in self._table if sum(r[s_] for s_ in REVERSIBLE) == 0
                    and (self._lo is None or r["gamma0"] > self._lo)]
        self._hi_rev = min(none_rev) if none_rev else None
        self._half = self._crossing()
        self._onset = _onset_fit(g, st, fi, self._lo)
        self._boot = self._bootstrap()
        self._mark_computed()
        return self

    # -------------------------------------------------------------- pieces
    def _crossing(self) -> float | None:
        """Where the active share of the packings first crosses 1/2 going up in gamma0."""
        a = np.array([r["gamma0"] for r in self._table])
        p = np.array([r["active"] / r["runs"] for r in self._table])
        for k in range(1, a.size):
            if p[k - 1] < 0.5 <= p[k]:
                return float(a[k - 1] + (0.5 - p[k - 1]) / (p[k] - p[k - 1]) * (a[k] - a[k - 1]))
        return None

    def _bootstrap(self) -> np.ndarray:
        packs = np.unique(self._pk)
        if packs.size < 2 or self.n_bootstrap <= 0:
            return np.zeros(0)
        rng = np.random.default_rng(self.seed)
        out = []
        for _ in range(self.n_bootstrap):
            draw = rng.choice(packs, size=packs.size, replace=True)
            # repeated packings weigh twice: resample run indices accordingly
            idx = np.concatenate([np.nonzero(self._pk == p)[0] for p in draw])
            r = _onset_fit(self._g[idx], self._st[idx], self._fi[idx], self._lo)
            if r is not None:
                out.append(r["gamma_c"])
        return np.array(out)

    # -------------------------------------------------------------- results
    @computed_property
    def table(self) -> list[dict[str, Any]]:
        """Per amplitude: runs, and how many ended in each of :data:`STATES`."""
        return [dict(r) for r in self._table]

    @computed_property
    def bracket(self) -> tuple[float | None, float | None]:
        """(largest amplitude at which every run is reversible -- absorbing or quiet --, smallest
        all-active amplitude above it)."""
        return self._lo, self._hi

    @computed_property
    def bracket_reversible(self) -> tuple[float | None, float | None]:
        """(the bracket's reversible end, the smallest amplitude above it at which no packing is
        reversible): tighter than :attr:`bracket` when packings are still relaxing, since a run
        that has not gone quiet in its cycles counts against reversibility without counting as
        active."""
        return self._lo, self._hi_rev

    @computed_property
    def gamma_half(self) -> float | None:
        return self._half

    @computed_property
    def onset(self) -> dict[str, Any] | None:
        """The onset fit (gamma_c, beta, amplitude, beta_fixed, runs) or None."""
        return None if self._onset is None else dict(self._onset)

    @computed_property
    def onset_in_bracket(self) -> bool | None:
        """Whether the onset fit's gamma_c lies inside the bracket (None without both): a fit
        outside it (a straight line through two active amplitudes that misses a reversible run
        above its root) is reported but not used."""
        if self._onset is None or self._lo is None or self._hi is None:
            return None
        return bool(self._lo <= self._onset["gamma_c"] <= self._hi)

    @computed_property
    def gamma_c(self) -> float | None:
        """The onset fit's gamma_c when it lies in the bracket and is not pinned at its
        reversible end; when pinned, the middle of :attr:`bracket_reversible`; when outside the
        bracket, the middle of the bracket; else the onset fit's, else ``gamma_half``."""
        on = self._onset
        if on is not None and self.onset_in_bracket is not False and not on.get("pinned"):
            return on["gamma_c"]
        if on is not None and on.get("pinned") and self._lo is not None and self._hi_rev is not None:
            return 0.5 * (self._lo + self._hi_rev)
        if self._lo is not None and self._hi is not None:
            return 0.5 * (self._lo + self._hi)
        return on["gamma_c"] if on is not None else self._half

    @computed_property
    def gamma_c_ci(self) -> tuple[float, float] | None:
        """The onset fit's interval for gamma_c: Student t on its residual degrees of freedom
        with the fit's covariance (None without residual freedom). When the fit is pinned at the
        bracket's reversible end (the active runs alone would put gamma_c below an amplitude at
        which every packing is reversible) its covariance is that of a constrained optimum, not
        an interval: :attr:`bracket_reversible` is returned instead (gamma_c lies between the
        last amplitude at which every packing went reversible and the first at which none did)."""
        on = self._onset
        if on is not None and on.get("pinned") and self._lo is not None and self._hi_rev is not None:
            return float(self._lo), float(self._hi_rev)
        if on is None or self.onset_in_bracket is False or not math.isfinite(on["gamma_c_err"]) or on["dof"] < 1:
            return None
        from scipy import stats as _st
        t = float(_st.t.ppf(0.5 + 0.5 * self.level, on["dof"]))
        return on["gamma_c"] - t * on["gamma_c_err"], on["gamma_c"] + t * on["gamma_c_err"]

    @computed_property
    def gamma_c_packings(self) -> tuple[float, float] | None:
        """Spread of the onset fit's gamma_c over bootstrap draws of the packings (all runs of a
        packing together; None with one packing). With few packings it is narrower than the
        fit's interval (a handful of distinct draws), so it is a check, not the error bar."""
        if self._boot.size < 10:
            return None
        q = 0.5 * (1.0 - self.level)
        return float(np.quantile(self._boot, q)), float(np.quantile(self._boot, 1.0 - q))

    def to_dict(self) -> dict[str, Any]:
        return {"table": self.table, "bracket": list(self.bracket),
                "bracket_reversible": list(self.bracket_reversible), "gamma_half": self.gamma_half,
                "onset": self.onset, "onset_in_bracket": self.onset_in_bracket, "gamma_c": self.gamma_c,
                "gamma_c_ci": self.gamma_c_ci,
                "gamma_c_packings": self.gamma_c_packings,
                "bootstrap_draws": int(self._boot.size),
                "packings": int(np.unique(self._pk).size), "level": self.level}


def plateau_approach(cycle: Sequence[float], d_yy: Sequence[float]) -> tuple[float, float, float]:
    """How fast a run from a random packing reaches its active state: (tau, tau_err, D_inf)
    [cycles, cycles, a^2/cycle] of D(n) = D_inf + (D_1 - D_inf) exp(-(n - 1) / tau) fitted to
    the gradient diffusivity D_yy(n) (one run, or the mean over packings of one amplitude);
    tau is nan when D_1 does not exceed the plateau by more than three times the tail's
    scatter (the approach is faster than a cycle, or hidden in the noise)."""
    n = np.asarray(cycle, np.float64)
    d = np.asarray(d_yy, np.float64)
    if n.size < 4 or n.size != d.size or not (np.all(np.isfinite(n)) and np.all(np.isfinite(d))):
        raise ValueError("plateau_approach: needs at least 4 matching finite cycle and d_yy rows")
    return _fit_decay(n, d, free_limit=True)


class RelaxationLaw(Compute):
    """tau ~ A |gamma0 - gamma_c|^-nu on each side of gamma_c (Corté et al., Nature Physics
    2008: nu ~ 1.1-1.4 on both sides in experiment and simulation).

    Inputs are one time per amplitude and side (below: the packings' geometric mean time to
    the quiet state; above: the approach time of the mean D_yy(n) to its plateau), with the
    standard error of log tau over packings where there are several. A time marked as a
    bound (a packing not yet in its state, an approach faster than the record resolves) is
    reported and left out of the fit. The fit is least squares of log tau on
    log |gamma0 - gamma_c| over the amplitudes on the side (unweighted: the scatter between
    amplitudes sets the error; Student-t interval on n - 2 degrees of freedom). With two
    amplitudes it is the line through them (``dof`` 0, no interval): a slope, not a measured
    exponent. Because the amplitudes closest to gamma_c weigh most in the slope, nu is also
    given at the ends of gamma_c's interval (``nu_at_gamma_c_ends``), and fitted with gamma_c
    free (``joint``, four amplitudes or more): when its errors are large, the times do not
    determine nu and gamma_c separately.

    Args:
        level: confidence level of the intervals.
    """

    def __init__(self, level: float = 0.95):
        self.level = float(level)

    def _settings(self) -> dict[str, Any]:
        return {"level": self.level}

    def compute(self, gamma0, side, tau, log_tau_err, bound, gamma_c: float,
                gamma_c_ci: tuple[float, float] | None = None) -> "RelaxationLaw":
        """Args: per (amplitude, side), gamma0, ``"below"``/``"above"``, tau [cycles], the standard
        error of ln tau (nan when one packing), and whether tau is only a bound; then gamma_c and
        its interval."""
        g = np.asarray(gamma0, np.float64)
        sd = np.asarray(side, dtype=object)
        ta = np.asarray(tau, np.float64)
        le = np.asarray(log_tau_err, np.float64)
        bd = np.asarray(bound, bool)
        if not (g.size == sd.size == ta.size == le.size == bd.size):
            raise ValueError("RelaxationLaw.compute: needs one value per amplitude in every argument")
        bad = sorted(set(sd) - {"below", "above"})
        if bad:
            raise ValueError(f"RelaxationLaw.compute: unknown side(s) {bad}; allowed ('below', 'above')")
        if not (gamma_c is not None and math.isfinite(gamma_c) and gamma_c > 0):
            raise ValueError(f"RelaxationLaw.compute: gamma_c must be a positive number, got {gamma_c!r}")
        self._g, self._sd, self._ta, self._le, self._bd = g, sd, ta, le, bd
        self._gc = float(gamma_c)
        self._ci = None if gamma_c_ci is None else (float(gamma_c_ci[0]), float(gamma_c_ci[1]))
        self._fits = {s_: self._fit(s_, self._gc) for s_ in ("below", "above")}
        self._ends = {s_: [self._nu(self._fit(s_, e)) for e in (self._ci or ())] for s_ in ("below", "above")}
        self._joint = {s_: self._joint_fit(s_) for s_ in ("below", "above")}
        self._mark_computed()
        return self

    def _used(self, side: str, gc: float) -> np.ndarray:
        # an amplitude at gamma_c (a fit pinned at the bracket's end) has no distance to take a log of
        tol = 1e-6 * gc
        on_side = (self._g < gc - tol) if side == "below" else (self._g > gc + tol)
        return (self._sd == side) & on_side & ~self._bd & np.isfinite(self._ta) & (self._ta > 0)

    def _fit(self, side: str, gc: float) -> dict[str, Any] | None:
        m = self._used(side, gc)
        x = np.log(np.abs(self._g[m] - gc))
        y = np.log(self._ta[m])
        if x.size < 2 or np.unique(x).size < 2:
            return None
        dof = int(x.size) - 2
        if dof == 0:
            slope, icpt = np.polyfit(x, y, 1)
            err = lo = hi = math.nan
        else:
            (slope, icpt), cov = np.polyfit(x, y, 1, cov="unscaled")
            resid = y - (slope * x + icpt)
            s2 = float(resid @ resid) / dof
            err = float(math.sqrt(max(cov[0, 0] * s2, 0.0)))
            from scipy import stats as _st
            t = float(_st.t.ppf(0.5 + 0.5 * self.level, dof))
            lo, hi = float(-slope - t * err), float(-slope + t * err)
        return {"nu": float(-slope), "nu_err": err if math.isfinite(err) else None,
                "nu_ci": [lo, hi] if math.isfinite(lo) else None,
                "prefactor": float(math.exp(icpt)), "amplitudes": [float(v) for v in self._g[m]], "dof": dof}

    def _joint_fit(self, side: str) -> dict[str, Any] | None:
        """ln tau = ln A - nu ln |gamma0 - gamma_c| with gamma_c free too, over the side's
        amplitudes at the given gamma_c (at least four: one residual degree of freedom); gamma_c
        kept beyond the side's amplitudes. None when it cannot be fitted."""
        from scipy.optimize import curve_fit

        m = self._used(side, self._gc)
        x, y = self._g[m], np.log(self._ta[m])
        if np.unique(x).size < 4:
            return None
        sign = 1.0 if side == "below" else -1.0  # gamma_c - gamma0 > 0 below, < 0 above
        edge = float(x.max()) if side == "below" else float(x.min())

        def model(xx, lna, gc, nu):
            return lna - nu * np.log(np.clip(sign * (gc - xx), 1e-12, None))

        lo, hi = (edge + 1e-6, edge + 10.0) if side == "below" else (edge - 10.0, edge - 1e-6)
        p0 = [float(y.mean()), min(max(self._gc, lo), hi), 1.0]
        try:
            p, cov = curve_fit(model, x, y, p0=p0, bounds=([-50.0, lo, 0.0], [50.0, hi, 10.0]), maxfev=20000)
        except (RuntimeError, ValueError):
            return None
        err = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if np.all(np.isfinite(cov)) else np.full(3, math.nan)
        return {"gamma_c": float(p[1]), "gamma_c_err": float(err[1]), "nu": float(p[2]), "nu_err": float(err[2]),
                "dof": int(x.size) - 3}

    @staticmethod
    def _nu(fit: dict[str, Any] | None) -> float | None:
        return None if fit is None else fit["nu"]

    @computed_property
    def points(self) -> list[dict[str, Any]]:
        """Per input row: gamma0, side, |gamma0 - gamma_c|, tau, its log error, bound, and whether
        the fit at gamma_c used it."""
        # a row is on one side: the union of the two sides' masks is whether the fit used it
        used = self._used("below", self._gc) | self._used("above", self._gc)
        out = []
        for k in range(self._g.size):
            side = str(self._sd[k])
            out.append({"gamma0": float(self._g[k]), "side": side, "distance": float(abs(self._g[k] - self._gc)),
                        "tau": float(self._ta[k]) if math.isfinite(self._ta[k]) else None,
                        "log_tau_err": float(self._le[k]) if math.isfinite(self._le[k]) else None,
                        "bound": bool(self._bd[k]), "used": bool(used[k])})
        return out

    @computed_property
    def fits(self) -> dict[str, Any]:
        """{"below": fit, "above": fit}: nu, nu_err, nu_ci (None with two amplitudes), prefactor
        [cycles], the amplitudes used, dof; None on a side with fewer than two amplitudes."""
        return {k: (None if v is None else dict(v)) for k, v in self._fits.items()}

    @computed_property
    def nu_at_gamma_c_ends(self) -> dict[str, list[float | None]]:
        """nu on each side refitted with gamma_c at the low and the high end of its interval."""
        return {k: list(v) for k, v in self._ends.items()}

    @computed_property
    def joint(self) -> dict[str, Any]:
        """{"below": fit, "above": fit} with gamma_c fitted too (gamma_c, gamma_c_err, nu, nu_err,
        dof; None with fewer than four amplitudes): whether the times alone fix gamma_c and nu."""
        return {k: (None if v is None else dict(v)) for k, v in self._joint.items()}

    def to_dict(self) -> dict[str, Any]:
        return {"gamma_c": self._gc, "gamma_c_ci": None if self._ci is None else list(self._ci),
                "points": self.points, "fits": self.fits, "nu_at_gamma_c_ends": self.nu_at_gamma_c_ends,
                "joint": self.joint,
                "level": self.level}
