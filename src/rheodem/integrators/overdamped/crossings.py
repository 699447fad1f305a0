"""Cutoff crossings and local error estimates of the ``heun_events`` scheme (:mod:`.events`).

- :func:`nonaffine_error`, :func:`gap_error`: the embedded (Heun - Euler) estimate of a step's
  local error on the non-affine displacements and on the lubricated gaps;
- :func:`find_crossings`: the pairs whose interaction flags changed over a step, with the
  fraction ``theta`` of the step before each crossing (linear interpolation of the gap);
- :func:`crossing_weights`: the per-particle weight ``1 - theta`` of the crossing correction;
- :func:`list_gaps`: the surface gaps of every listed pair.

Conventions (MODEL.md): ``r = r_j - r_i`` (minimum image), gaps ``h = |r| - a_i - a_j``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.model.box import minimum_image
from rheodem.model.forces.pairs import P_ATT_CUT, P_F_R, P_H_OUT, P_HAMAKER, P_REP_CUT
from rheodem.integrators.overdamped.assembly import S_ALL, S_ATT, S_FREE, S_LUB, S_REP
from rheodem.integrators.overdamped.solver import G_ACTIVE, G_H, G_NX, G_XA
from rheodem.kernels import FASTMATH


@nb.njit(cache=True, fastmath=FASTMATH)
def nonaffine_error(k1, k2, pos1, pos2, rate1, rate2, y0, h, skip):
    """Largest |h/2 (w2 - w1)| over particles, w = u - gamma_dot y e_x (non-affine velocity),
    leaving out the particles with ``skip[i]`` (those of pairs that follow their gap at each
    stage: their velocity jumps at the cutoff, which no step size resolves)."""
    e2 = 0.0
    for i in range(k1.shape[0]):
        if skip[i]:
            continue
        dx = (k2[i, 0] - rate2 * (pos2[i, 1] - y0)) - (k1[i, 0] - rate1 * (pos1[i, 1] - y0))
        dy = k2[i, 1] - k1[i, 1]
        dz = k2[i, 2] - k1[i, 2]
        s = dx * dx + dy * dy + dz * dz
        if s > e2:
            e2 = s
    return 0.5 * h * np.sqrt(e2)


@nb.njit(cache=True, fastmath=FASTMATH)
def gap_error(k1, k2, pos1, pos2, rate1, rate2, y0, h, geo, pair_i, pair_j, h_in, gap_tol, status):
    """Largest estimated error of a lubricated gap relative to ``gap_tol max(h, h_in)``:
    ``|n . (e_j - e_i)|`` with ``e = h/2 (w2 - w1)`` the particles' error estimates (the
    pairs of ``geo`` with lubrication, at the stage-2 geometry)."""
    worst = 0.0
    for p in range(pair_i.shape[0]):
        if geo[p, G_ACTIVE] == 0.0 or geo[p, G_XA] == 0.0 or (status[p] & S_FREE) != 0:
            continue
        i = pair_i[p]
        j = pair_j[p]
        e = 0.0
        for c in range(3):
            wi = (k2[i, c] - k1[i, c]) - ((rate2 * (pos2[i, 1] - y0) - rate1 * (pos1[i, 1] - y0)) if c == 0 else 0.0)
            wj = (k2[j, c] - k1[j, c]) - ((rate2 * (pos2[j, 1] - y0) - rate1 * (pos1[j, 1] - y0)) if c == 0 else 0.0)
            e += (wj - wi) * geo[p, G_NX + c]
        hs = geo[p, G_H]
        if hs < h_in:
            hs = h_in
        r = 0.5 * h * abs(e) / (gap_tol * hs)
        if r > worst:
            worst = r
    return worst


@nb.njit(cache=True, fastmath=FASTMATH)
def find_crossings(pos, radius, pair_i, pair_j, lx, ly, lz, delta, prm, status, h0, weight_sum, weight_cnt, toggled):
    """Pairs whose interaction flags differ at ``pos`` from ``status``: accumulate, per
    particle of each such pair, the part ``1 - theta`` of the step after its crossing
    (theta from the gap ``h0`` at the step start and the gap now, linearly interpolated to
    the cutoff that was crossed); ``toggled[p]`` = 1 for every pair that crossed. A pair
    flagged ``S_FREE`` (it crossed in the step before: possibly sliding along the cutoff,
    where it toggles every step) followed its gap in both stages, as in plain Heun, and gets
    no correction. Returns (number of corrected crossings, sum of 1 - theta)."""
    h_out = prm[P_H_OUT]
    rep_on = prm[P_F_R] != 0.0
    att_on = prm[P_HAMAKER] != 0.0
    rep_cut = prm[P_REP_CUT]
    att_cut = prm[P_ATT_CUT]
    n_cross = 0
    total = 0.0
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        dx, dy, dz, k = minimum_image(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2],
                                      lx, ly, lz, delta)
        h1 = np.sqrt(dx * dx + dy * dy + dz * dz) - radius[i] - radius[j]
        s = 0
        if h1 < h_out:
            s |= S_LUB
        if rep_on and h1 <= rep_cut:
            s |= S_REP
        if att_on and h1 <= att_cut:
            s |= S_ATT
        changed = s ^ (status[p] & S_ALL)
        toggled[p] = 1 if changed != 0 else 0
        if changed == 0 or (status[p] & S_FREE) != 0:
            continue
        if (changed & S_LUB) != 0:
            cut = h_out
        elif (changed & S_REP) != 0:
            cut = rep_cut
        else:
            cut = att_cut
        dh = h1 - h0[p]
        theta = (cut - h0[p]) / dh if dh != 0.0 else 0.5
        if theta < 0.0:
            theta = 0.0
        elif theta > 1.0:
            theta = 1.0
        w = 1.0 - theta
        weight_sum[i] += w
        weight_cnt[i] += 1.0
        weight_sum[j] += w
        weight_cnt[j] += 1.0
        n_cross += 1
        total += w
    return n_cross, total


@nb.njit(cache=True, fastmath=FASTMATH)
def list_gaps(pos, radius, pair_i, pair_j, lx, ly, lz, delta, gaps):
    """Surface gaps of every pair of the list [a] (minimum image)."""
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        dx, dy, dz, k = minimum_image(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2],
                                      lx, ly, lz, delta)
        gaps[p] = np.sqrt(dx * dx + dy * dy + dz * dz) - radius[i] - radius[j]


@nb.njit(cache=True)
def crossing_weights(pair_i, pair_j, weight_sum, weight_cnt, mean_w, weight):
    """Per-particle weight of the crossing correction: the mean ``1 - theta`` of the crossings
    a particle takes part in; for the particles next to one (sharing a listed pair with a
    crossing particle), the mean weight of those neighbours, since the velocity change of a
    crossing is felt mostly there; elsewhere the mean over all crossings."""
    n = weight.shape[0]
    near_sum = np.zeros(n)
    near_cnt = np.zeros(n)
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        if weight_cnt[j] > 0.0 and weight_cnt[i] == 0.0:
            near_sum[i] += weight_sum[j] / weight_cnt[j]
            near_cnt[i] += 1.0
        if weight_cnt[i] > 0.0 and weight_cnt[j] == 0.0:
            near_sum[j] += weight_sum[i] / weight_cnt[i]
            near_cnt[j] += 1.0
    for i in range(n):
        if weight_cnt[i] > 0.0:
            weight[i] = weight_sum[i] / weight_cnt[i]
        elif near_cnt[i] > 0.0:
            weight[i] = near_sum[i] / near_cnt[i]
        else:
            weight[i] = mean_w
