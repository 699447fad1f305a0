"""Stress-sample rows as the kernels write them (see docs/OUTPUTS.md for the CSV columns).

A row is ``(step, t, strain, strain_total, rate)``, then the six stress contributions
(stokes, lubrication, contact normal, contact tangential, repulsion, attraction) as 3x3
tensors divided by the volume, then the pair statistics of that evaluation, then the
dense-output part (:data:`N_DENSE` columns, zero unless the run samples between its steps,
``[output] sample_times = "interpolated"``): whether the row is interpolated between two
solves (1) or is a solve (0), and per contribution the exact integrals over the row's sample
interval ``(t_previous_row, t]`` of ``Sxy_c cos(omega t)`` and ``Sxy_c sin(omega t)``
(:func:`dense_integrals`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.model.forces.pairs import N_STATS
from rheodem.protocol.flow import F_AMP, F_CODE, F_OMEGA, F_T0, OSCILLATORY, rate_at, strain_at

#: Columns of the head of a stress sample row.
SAMPLE_HEAD = ("step", "t", "strain", "strain_total", "rate")
N_HEAD = len(SAMPLE_HEAD)
N_STRESS_END = N_HEAD + 6 * 9 + N_STATS
#: Dense-output columns: the interpolation flag, then cos integrals of the 6 contributions,
#: then their sin integrals.
N_DENSE = 1 + 12
D_FLAG = N_STRESS_END
D_COS = N_STRESS_END + 1
D_SIN = N_STRESS_END + 7
N_SAMPLE_COLS = N_STRESS_END + N_DENSE
#: The dense-output state a kernel carries between its calls (and in the checkpoint): valid
#: flag, time, strain_total and step of the last solve, its pair-sum stresses (54) and
#: statistics, and the integrals of the current sample interval so far (12).
DN_VALID, DN_T, DN_STRAIN_TOTAL, DN_STEP, DN_STRESS = 0, 1, 2, 3, 4
DN_STATS = DN_STRESS + 54
DN_ACC = DN_STATS + N_STATS
N_DENSE_STATE = DN_ACC + 12


def empty_rows() -> np.ndarray:
    """A block of zero sample rows."""
    return np.zeros((0, N_SAMPLE_COLS))


@nb.njit(cache=True)
def sample_row(row, step, t, strain, strain_total, rate, stress, stats, volume, phi):
    """Fill one stress-sample row: head, 6 contributions x 9 components (/V), stats.

    ``stress`` holds the pair sums of each contribution (not divided by V); its Stokes
    entry is replaced by 2 mu E_inf (1 + 2.5 phi) V, mu = 1."""
    row[0] = step
    row[1] = t
    row[2] = strain
    row[3] = strain_total
    row[4] = rate
    stress[0, :, :] = 0.0
    stress[0, 0, 1] = rate * (1.0 + 2.5 * phi) * volume
    stress[0, 1, 0] = stress[0, 0, 1]
    c = 5
    for s in range(6):
        for m in range(3):
            for n in range(3):
                row[c] = stress[s, m, n] / volume
                c += 1
    for s in range(stats.shape[0]):
        row[c] = stats[s]
        c += 1


# 5-point Gauss-Legendre on [-1, 1]: exact for polynomials of degree 9; for a stress linear in
# t times cos/sin over a step of omega h (at most 2 sample intervals: 0.13 at the default 100
# per cycle, pi at the coarsest 4) its relative error is below 1e-20 (4e-8 at omega h = pi)
_GL_X = (-0.906179845938664, -0.5384693101056831, 0.0, 0.5384693101056831, 0.906179845938664)
_GL_W = (0.23692688505618928, 0.4786286704993663, 0.5688888888888887, 0.4786286704993663, 0.23692688505618928)


@nb.njit(cache=True)
def _stokes_integrals(acc, t_lo, t_hi, fp, phi):
    """The Stokes part of :func:`dense_integrals` in closed form (sums over a cycle exact to
    rounding: eta'_stokes = 1 + 2.5 phi): the rate ``A w cos(w (t - t0))`` times cos / sin(w t),
    the differences written as products (no cancellation for short steps); steady shear: the
    rate times the step (omega 0: the cos weight is 1)."""
    k = 1.0 + 2.5 * phi
    h = t_hi - t_lo
    if fp[F_CODE] != OSCILLATORY:
        acc[0] += k * rate_at(fp, 0.5 * (t_lo + t_hi)) * h
        return
    amp = fp[F_AMP] * fp[F_OMEGA]
    w0 = fp[F_OMEGA] * fp[F_T0]
    ph = fp[F_OMEGA] * (t_lo + t_hi) - w0
    sh = np.sin(fp[F_OMEGA] * h) / fp[F_OMEGA]
    acc[0] += 0.5 * k * amp * (np.cos(w0) * h + np.cos(ph) * sh)
    acc[6] += 0.5 * k * amp * (np.sin(w0) * h + np.sin(ph) * sh)


@nb.njit(cache=True)
def dense_integrals(acc, ta, sa, tb, sb, t_lo, t_hi, fp, volume, phi):
    """Add to ``acc`` (12: cos then sin, per contribution) the integrals over ``[t_lo, t_hi]``
    (inside ``[ta, tb]``) of ``Sxy_c(t) cos(omega t)`` and ``sin``, with ``Sxy_c`` linear in t
    between the solves at ``ta`` (pair sums ``sa``, (6, 3, 3), not divided by V) and ``tb``
    (``sb``); the Stokes part ``2 mu E_inf (1 + 2.5 phi)`` exactly from the flow's rate
    (``fp``, :func:`_stokes_integrals`), as the kernels write it; the weights' frequency is the
    flow's, ``fp[F_OMEGA]``."""
    _stokes_integrals(acc, t_lo, t_hi, fp, phi)
    omega = fp[F_OMEGA]
    half = 0.5 * (t_hi - t_lo)
    mid = 0.5 * (t_hi + t_lo)
    span = tb - ta
    for q in range(5):
        tq = mid + half * _GL_X[q]
        wq = half * _GL_W[q]
        c = np.cos(omega * tq) * wq
        s = np.sin(omega * tq) * wq
        f = (tq - ta) / span if span > 0.0 else 1.0
        for k in range(1, 6):
            v = (1.0 - f) * 0.5 * (sa[k, 0, 1] + sa[k, 1, 0]) + f * 0.5 * (sb[k, 0, 1] + sb[k, 1, 0])
            acc[k] += v / volume * c
            acc[6 + k] += v / volume * s


@nb.njit(cache=True)
def dense_samples(samples, n_samples, dense, t, strain_total, stress, sample_dt, eps_t, fp, volume, phi, scratch):
    """Dense output at the solve at ``t`` (pair-sum ``stress`` of that solve):
    the sample rows at the sample times strictly between the previous solve (``dense``,
    layout ``DN_*``) and ``t``, interpolated linearly in t (stresses, strain_total; strain and
    rate exact from the flow ``fp``; the statistics and step of the previous solve), each with
    the exact integrals of its interval, and the integrals up to ``t`` added to ``dense``'s
    accumulator. Returns the new row count. The caller writes the row at ``t`` when ``t`` is
    itself a sample time (:func:`close_dense_row`) and then stores the solve
    (:func:`store_dense`)."""
    if dense[DN_VALID] == 0.0:
        return n_samples
    ta = dense[DN_T]
    sa = dense[DN_STRESS:DN_STATS].reshape(6, 3, 3)
    acc = dense[DN_ACC:DN_ACC + 12]
    t_lo = ta
    k = np.floor(ta / sample_dt + 1e-9) + 1.0
    while True:
        ts = k * sample_dt
        if ts >= t - eps_t:
            break
        k += 1.0
        if ts <= ta + eps_t:
            continue
        dense_integrals(acc, ta, sa, t, stress, t_lo, ts, fp, volume, phi)
        f = (ts - ta) / (t - ta)
        for a in range(6):
            for m in range(3):
                for q in range(3):
                    scratch[a, m, q] = (1.0 - f) * sa[a, m, q] + f * stress[a, m, q]
        row = samples[n_samples]
        sample_row(row, dense[DN_STEP], ts, strain_at(fp, ts),
                   (1.0 - f) * dense[DN_STRAIN_TOTAL] + f * strain_total, rate_at(fp, ts), scratch,
                   dense[DN_STATS:DN_ACC], volume, phi)
        row[D_FLAG] = 1.0
        for c in range(12):
            row[D_COS + c] = acc[c]
            acc[c] = 0.0
        n_samples += 1
        t_lo = ts
    dense_integrals(acc, ta, sa, t, stress, t_lo, t, fp, volume, phi)
    return n_samples


@nb.njit(cache=True)
def close_dense_row(row, dense):
    """The dense part of the row of a solve on a sample time: the interval's integrals
    (``dense``'s accumulator, then reset)."""
    row[D_FLAG] = 0.0
    for c in range(12):
        row[D_COS + c] = dense[DN_ACC + c]
        dense[DN_ACC + c] = 0.0


@nb.njit(cache=True)
def store_dense(dense, t, strain_total, step, stress, stats):
    """Keep the solve at ``t`` (before :func:`sample_row` replaces its Stokes entry) as the
    start of the next interpolation."""
    dense[DN_VALID] = 1.0
    dense[DN_T] = t
    dense[DN_STRAIN_TOTAL] = strain_total
    dense[DN_STEP] = step
    c = DN_STRESS
    for a in range(6):
        for m in range(3):
            for q in range(3):
                dense[c] = stress[a, m, q]
                c += 1
    for s in range(stats.shape[0]):
        dense[DN_STATS + s] = stats[s]
