"""The slow-drift test: does a plateau still move on a scale longer than its window?

The trailing-window trend test (:func:`rheodem.analysis.statistics.plateau`) cannot see a
relaxation much slower than the window: over 10 cycles a decay with a time constant of
10^4 cycles moves the value by ~0.1 %, inside the noise. This test compares the trailing
window with the window of the same length that ends at about half the run (n/2), so the
lever arm grows with the run:

- ``drift`` = (mean of the last window - mean of the half-run window) / (the distance
  between their ends), per cycle (OS) or per unit strain (SS), with its error from the two
  block-averaged window errors;
- ``steady`` when the two means agree at the test level (two-sided, Student t on the
  effective samples) **and** the run is at least twice the window (else there is no
  earlier window: not steady yet);
- ``drift_bound``: the largest |drift| the data allow at that level, |drift| + t err;
- ``tau_lower_bound``: the relaxation time this bound implies for what is still above the
  floor, (value - floor) / drift_bound, with the floor the Stokes value 1 + 2.5 phi (no
  pair stress: the repulsive absorbing state). A "steady" verdict thus says "if this
  plateau still relaxes to the floor, it does so no faster than on tau_lower_bound cycles",
  a statement about the measurement, not a proof of steadiness.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats as _st

from rheodem.analysis.statistics import block_average

__all__ = ["SlowDrift", "slow_drift"]


@dataclass(frozen=True)
class SlowDrift:
    """Result of :func:`slow_drift` (units: y and x of the series; x is the cycle or strain)."""

    steady: bool
    drift: float
    drift_err: float
    drift_bound: float
    tau_lower_bound: float
    last_mean: float
    last_err: float
    half_mean: float
    half_err: float
    half_window: tuple[float, float]
    last_window: tuple[float, float]
    floor: float
    level: float

    def as_dict(self) -> dict:
        """JSON-ready (non-finite numbers as None)."""

        def clean(v):
            if isinstance(v, (tuple, list)):
                return [clean(x) for x in v]
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return {k: clean(v) for k, v in asdict(self).items()}


def slow_drift(y, x, window: float, floor: float, level: float = 0.95) -> SlowDrift:
    """Compare the trailing ``window`` (in units of x) of the series with the window of the
    same length ending at about half of x's range (see the module docstring).

    Args:
        y: values (per-cycle eta' or eta_r samples), in x order.
        x: cycle numbers (1..n) or accumulated strain.
        window: window length in x units (cycles or strain).
        floor: the lowest value the quantity can relax to (1 + 2.5 phi).
        level: two-sided confidence level of the comparison.
    """
    y = np.asarray(y, np.float64)
    x = np.asarray(x, np.float64)
    nan = math.nan
    if y.size == 0 or x[-1] - x[0] < 2.0 * window * (1.0 - 1e-9):
        return SlowDrift(False, nan, nan, nan, nan, nan, nan, nan, nan, (nan, nan), (nan, nan), floor, level)
    x_end = x[-1]
    x_half = x[0] + 0.5 * (x_end - x[0])  # the earlier window ends at ~n/2 (no overlap: x_end - x0 >= 2 window)
    last = x > x_end - window * (1.0 - 1e-12)
    half = (x > x_half - window * (1.0 - 1e-12)) & (x <= x_half + 1e-12 * window)
    if last.sum() < 2 or half.sum() < 2:
        return SlowDrift(False, nan, nan, nan, nan, nan, nan, nan, nan, (nan, nan), (nan, nan), floor, level)
    b1, b2 = block_average(y[last]), block_average(y[half])
    lever = float(x_end - x[half][-1])
    diff = b1.mean - b2.mean
    err = math.hypot(b1.err, b2.err)
    dof = max(min(b1.n_eff, b2.n_eff) - 1.0, 1.0)
    tcrit = float(_st.t.ppf(0.5 + 0.5 * level, dof))
    steady = bool(abs(diff) <= tcrit * err) if err > 0 else bool(diff == 0.0)
    drift, drift_err = diff / lever, err / lever
    bound = abs(drift) + tcrit * drift_err
    excess = b1.mean - floor
    tau = excess / bound if bound > 0 and excess > 0 else (math.inf if excess > 0 else 0.0)
    return SlowDrift(steady, drift, drift_err, bound, tau, float(b1.mean), float(b1.err), float(b2.mean),
                     float(b2.err), (float(x[half][0]), float(x[half][-1])),
                     (float(x[last][0]), float(x_end)), float(floor), float(level))
