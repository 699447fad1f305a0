"""Numba kernel of the collapse quality of :mod:`rheodem.analysis.transient`.

The numpy reference is :meth:`rheodem.analysis.transient.TransientCollapse._batch` (used
for the details of the best fit and in the tests); this kernel evaluates the same Q for
many (alpha, beta) pairs and bootstrap weights without visiting grid points a curve
does not cover (~50x faster than the dense numpy evaluation).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _chained(shift: np.ndarray, first: np.ndarray, last: np.ndarray, weights: np.ndarray,
             min_fraction: float) -> bool:
    """True when every curve, taken in order of its start, overlaps the union of the
    curves before it by at least ``min_fraction`` of its own length (one connected chain)."""
    m = shift.size
    starts = np.empty(m)
    for i in range(m):
        starts[i] = shift[i] + first[i] if weights[i] > 0 else np.inf
    order = np.argsort(starts)
    reach = -np.inf
    for j in range(m):
        i = order[j]
        if weights[i] <= 0:
            break
        a = shift[i] + first[i]
        b = shift[i] + last[i]
        if j > 0 and min(reach, b) - a < min_fraction * (b - a) - 1e-9:
            return False
        if b > reach:
            reach = b
    return True


@nb.njit(cache=True)
def collapse_quality(values: np.ndarray, first: np.ndarray, last: np.ndarray, shifts: np.ndarray,
                     weights: np.ndarray, var_total: float, min_coverage: float) -> np.ndarray:
    """Collapse quality Q of each row of ``shifts``.

    Args:
        values: ``(M, G)`` curves resampled on the grid log10 n = g Delta (valid on
            ``first[i] .. last[i]``).
        first, last: ``(M,)`` int64 first and last grid index of each curve (last > first).
        shifts: ``(P, M)`` shift of each curve in grid units, ``(alpha log10 Sr + beta
            log10 gamma0)/Delta``, for P parameter pairs.
        weights: ``(M,)`` multiplicities (bootstrap counts; 0 leaves a curve out).
        var_total: normaliser var(y).
        min_coverage: smallest weighted mean overlap fraction, and smallest overlap of
            each curve (in order of position) with the union of the curves before it, as a
            fraction of its length (else Q = inf: the curves do not form one chain).

    Returns:
        ``(P,)`` Q = sum_u sum_i w_i (y_i - ybar_w)^2 / (var_total sum_u W_u (1 - 1/k_u)),
        over grid points u covered by k_u >= 2 distinct curves (W_u their total weight).
    """
    n_pairs, m = shifts.shape
    out = np.empty(n_pairs)
    eps = 1e-9
    for p in range(n_pairs):
        lo = 1 << 62
        hi = -(1 << 62)
        for i in range(m):
            if weights[i] <= 0:
                continue
            a = int(math.ceil(shifts[p, i] + first[i] - eps))
            b = int(math.floor(shifts[p, i] + last[i] + eps))
            if a < lo:
                lo = a
            if b > hi:
                hi = b
        if hi < lo or not _chained(shifts[p], first, last, weights, min_coverage):
            out[p] = np.inf
            continue
        nu = hi - lo + 1
        sw = np.zeros(nu)
        swy = np.zeros(nu)
        swy2 = np.zeros(nu)
        k = np.zeros(nu, dtype=np.int64)
        for i in range(m):
            w = weights[i]
            if w <= 0:
                continue
            s = shifts[p, i]
            a = int(math.ceil(s + first[i] - eps))
            b = int(math.floor(s + last[i] + eps))
            for u in range(a, b + 1):
                x = u - s
                i0 = int(math.floor(x + eps))
                if i0 < first[i]:
                    i0 = first[i]
                if i0 > last[i] - 1:
                    i0 = last[i] - 1
                f = x - i0
                if f < 0.0:
                    f = 0.0
                elif f > 1.0:
                    f = 1.0
                y = values[i, i0] + f * (values[i, i0 + 1] - values[i, i0])
                j = u - lo
                sw[j] += w
                swy[j] += w * y
                swy2[j] += w * y * y
                k[j] += 1
        dev = 0.0
        den = 0.0
        for j in range(nu):
            if k[j] >= 2:
                d = swy2[j] - swy[j] * swy[j] / sw[j]
                dev += d if d > 0.0 else 0.0
                den += sw[j] * (1.0 - 1.0 / k[j])
        if den <= 0.0:
            out[p] = np.inf
            continue
        cov_num = 0.0
        cov_den = 0.0
        for i in range(m):
            w = weights[i]
            if w <= 0:
                continue
            s = shifts[p, i]
            a = int(math.ceil(s + first[i] - eps))
            b = int(math.floor(s + last[i] + eps))
            inside = 0
            for u in range(a, b + 1):
                if k[u - lo] >= 2:
                    inside += 1
            cov_num += w * inside / max(b - a + 1, 1)
            cov_den += w
        q = dev / den / var_total
        if cov_num / cov_den < min_coverage:
            q = np.inf
        out[p] = q
    return out
