"""Per-step assembly of the overdamped problem and what follows a solve.

- :func:`prepare_step`: pair geometry (Lees–Edwards minimum image), lubrication
  resistances, implicit spring terms and contact modes (new / sticking / sliding) into the
  ``geo`` table of :mod:`.solver`;
- :func:`right_hand_side`: ``R_Stokes U_inf`` + explicit pair forces (springs, sliding
  friction at the Coulomb bound, repulsion, attraction) + the Lees–Edwards image-velocity
  terms of the linear pair forces;
- :func:`finish_step`: after a solve, the new contact history (sticking springs stretched
  over the step, Coulomb cap), Coulomb violations, the stresslets of every contribution and
  the quantities the step control needs.

Conventions (MODEL.md): ``r = r_j - r_i``, forces on i by j, ``v = u_i - u_j`` with the
image velocity of j.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.model.box import minimum_image
from rheodem.model.forces.attraction import attraction_magnitude
from rheodem.model.forces.contact import slip_velocity
from rheodem.model.forces.lubrication import lubrication_resistances
from rheodem.model.forces.pairs import (ATTRACTION, CONTACT_NORMAL, CONTACT_TANGENTIAL, LUBRICATION, REPULSION,
                                  P_ATT_CUT, P_EPS, P_F_CL, P_F_R, P_FRICTIONAL, P_GAMMA_N, P_H_IN, P_H_OUT,
                                  P_HAMAKER, P_KAPPA, P_KN, P_KT, P_MU_C, P_REACH, P_REP_CUT,
                                  outer_add, sym_outer_add)
from rheodem.model.forces.repulsion import repulsion_magnitude
from rheodem.integrators.overdamped.solver import (G_ACTIVE, G_AI, G_AJ, G_D, G_H, G_K, G_KNDT, G_KTDT, G_NX,
                                                   G_NY, G_NZ, G_XA, G_YA, G_YBII, G_YBJI, G_YCII, G_YCIJ,
                                                   G_YCJJ, N_GEO, pair_linear)
from rheodem.integrators.overdamped.control import W_VIOL
from rheodem.kernels import FASTMATH, particle_slots, use_threads

# contact modes
MODE_NONE, MODE_NEW, MODE_STICK, MODE_SLIDE = 0, 1, 2, 3
# interaction flags of a pair (``status``): lubrication, repulsion, attraction; S_FREE: the
# pair's interactions follow its gap at every stage even in a frozen solve (a pair that just
# crossed a cutoff, possibly sliding along it)
S_LUB, S_REP, S_ATT, S_FREE = 1, 2, 4, 8
S_ALL = S_LUB | S_REP | S_ATT

@nb.njit(cache=True, fastmath=FASTMATH)
def prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                 geo, mode, ft_applied, status, frozen, explicit_normal, threads=1):
    """Per-pair geometry, lubrication coefficients, implicit spring terms and contact modes.

    Which pairs interact: with ``frozen`` false, those within the cutoffs at these positions
    (lubrication ``h < h_out``, repulsion / attraction ``h <= cutoff``) and the contact modes
    follow from the committed history (new / sticking / sliding); with ``frozen`` true, the
    pairs flagged in ``status`` (bits ``S_*``; the formulas continue past the cutoff; a pair
    flagged ``S_FREE`` follows its gap here instead) and the modes already in ``mode`` (a
    contact formed since then gets only its normal spring).
    ``explicit_normal``: the normal spring acts through its force only (no ``k_n dt``
    resistance); sticking tangential springs are always implicit (``k_t dt``).
    Pairs are independent: with ``threads`` > 1 (and enough pairs) they run in parallel, the
    same bits.
    """
    h_in = prm[P_H_IN]
    h_out = prm[P_H_OUT]
    kn = prm[P_KN]
    kt = prm[P_KT]
    mu_c = prm[P_MU_C]
    f_cl = prm[P_F_CL]
    gamma_n = prm[P_GAMMA_N]
    frictional = prm[P_FRICTIONAL] != 0.0
    reach = prm[P_REACH]
    ns = coef.shape[0]
    cf = coef.ravel()
    if use_threads(pair_i.shape[0], threads):
        _prepare_threaded(pos, radius, species, cf, ns, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, h_in,
                          h_out, kn, kt, mu_c, f_cl, gamma_n, frictional, reach, geo, mode, ft_applied, status,
                          frozen, explicit_normal)
        return
    for p in range(pair_i.shape[0]):
        g = geo[p]
        g[:] = 0.0
        if not frozen:
            mode[p] = MODE_NONE
        ft_applied[p, 0] = 0.0
        ft_applied[p, 1] = 0.0
        ft_applied[p, 2] = 0.0
        i = pair_i[p]
        j = pair_j[p]
        ai = radius[i]
        aj = radius[j]
        dx, dy, dz, k = minimum_image(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2],
                                      lx, ly, lz, delta)
        rc = ai + aj + reach
        d2 = dx * dx + dy * dy + dz * dz
        held = frozen and (status[p] & S_FREE) == 0  # interactions held from the step start
        if d2 >= rc * rc and not (held and (status[p] & S_ALL) != 0):
            continue
        d = np.sqrt(d2)
        h = d - ai - aj
        nx = dx / d
        ny = dy / d
        nz = dz / d
        g[G_ACTIVE] = 1.0
        g[G_NX] = nx
        g[G_NY] = ny
        g[G_NZ] = nz
        g[G_H] = h
        g[G_D] = d
        g[G_K] = k
        g[G_AI] = ai
        g[G_AJ] = aj
        if (held and (status[p] & S_LUB) != 0) or (not held and h < h_out):
            (g[G_XA], g[G_YA], g[G_YBII], g[G_YBJI], g[G_YCII], g[G_YCIJ],
             g[G_YCJJ]) = lubrication_resistances(cf, (species[i] * ns + species[j]) * 8, h, ai, aj, h_in)
        if h < 0.0:
            g[G_KNDT] = gamma_n if explicit_normal else kn * dt + gamma_n
            fn_mag = kn * (-h)
            if frozen:
                if mode[p] == MODE_STICK or mode[p] == MODE_SLIDE:
                    _frozen_friction(g, p, mode[p], xi, nx, ny, nz, kt, mu_c * (fn_mag - f_cl), dt, ft_applied)
            elif frictional and fn_mag > f_cl:
                if fric[p] == 0:
                    mode[p] = MODE_NEW
                else:
                    xn = xi[p, 0] * nx + xi[p, 1] * ny + xi[p, 2] * nz
                    tx = xi[p, 0] - xn * nx
                    ty = xi[p, 1] - xn * ny
                    tz = xi[p, 2] - xn * nz
                    tmag = kt * np.sqrt(tx * tx + ty * ty + tz * tz)
                    bound = mu_c * (fn_mag - f_cl)
                    if tmag >= bound and tmag > 0.0:
                        mode[p] = MODE_SLIDE
                        s = -bound / tmag * kt
                        ft_applied[p, 0] = s * tx
                        ft_applied[p, 1] = s * ty
                        ft_applied[p, 2] = s * tz
                    else:
                        mode[p] = MODE_STICK
                        g[G_KTDT] = kt * dt
                        ft_applied[p, 0] = -kt * tx
                        ft_applied[p, 1] = -kt * ty
                        ft_applied[p, 2] = -kt * tz


@nb.njit(cache=True, fastmath=FASTMATH, parallel=True)
def _prepare_threaded(pos, radius, species, cf, ns, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, h_in, h_out,
                      kn, kt, mu_c, f_cl, gamma_n, frictional, reach, geo, mode, ft_applied, status, frozen,
                      explicit_normal):
    for p in nb.prange(pair_i.shape[0]):
        _prepare_pair(p, pos, radius, species, cf, ns, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, h_in,
                         h_out, kn, kt, mu_c, f_cl, gamma_n, frictional, reach, geo, mode, ft_applied, status,
                         frozen, explicit_normal)


@nb.njit(cache=True, fastmath=FASTMATH, inline="always")
def _prepare_pair(p, pos, radius, species, cf, ns, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, h_in, h_out, kn,
                  kt, mu_c, f_cl, gamma_n, frictional, reach, geo, mode, ft_applied, status, frozen,
                  explicit_normal):
    """One pair of :func:`prepare_step`."""
    g = geo[p]
    for c in range(g.shape[0]):
        g[c] = 0.0
    if not frozen:
        mode[p] = MODE_NONE
    ft_applied[p, 0] = 0.0
    ft_applied[p, 1] = 0.0
    ft_applied[p, 2] = 0.0
    i = pair_i[p]
    j = pair_j[p]
    ai = radius[i]
    aj = radius[j]
    dx, dy, dz, k = minimum_image(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2],
                                  lx, ly, lz, delta)
    rc = ai + aj + reach
    d2 = dx * dx + dy * dy + dz * dz
    held = frozen and (status[p] & S_FREE) == 0  # interactions held from the step start
    if d2 >= rc * rc and not (held and (status[p] & S_ALL) != 0):
        return
    d = np.sqrt(d2)
    h = d - ai - aj
    nx = dx / d
    ny = dy / d
    nz = dz / d
    g[G_ACTIVE] = 1.0
    g[G_NX] = nx
    g[G_NY] = ny
    g[G_NZ] = nz
    g[G_H] = h
    g[G_D] = d
    g[G_K] = k
    g[G_AI] = ai
    g[G_AJ] = aj
    if (held and (status[p] & S_LUB) != 0) or (not held and h < h_out):
        (g[G_XA], g[G_YA], g[G_YBII], g[G_YBJI], g[G_YCII], g[G_YCIJ],
         g[G_YCJJ]) = lubrication_resistances(cf, (species[i] * ns + species[j]) * 8, h, ai, aj, h_in)
    if h < 0.0:
        g[G_KNDT] = gamma_n if explicit_normal else kn * dt + gamma_n
        fn_mag = kn * (-h)
        if frozen:
            if mode[p] == MODE_STICK or mode[p] == MODE_SLIDE:
                _frozen_friction(g, p, mode[p], xi, nx, ny, nz, kt, mu_c * (fn_mag - f_cl), dt, ft_applied)
        elif frictional and fn_mag > f_cl:
            if fric[p] == 0:
                mode[p] = MODE_NEW
            else:
                xn = xi[p, 0] * nx + xi[p, 1] * ny + xi[p, 2] * nz
                tx = xi[p, 0] - xn * nx
                ty = xi[p, 1] - xn * ny
                tz = xi[p, 2] - xn * nz
                tmag = kt * np.sqrt(tx * tx + ty * ty + tz * tz)
                bound = mu_c * (fn_mag - f_cl)
                if tmag >= bound and tmag > 0.0:
                    mode[p] = MODE_SLIDE
                    s = -bound / tmag * kt
                    ft_applied[p, 0] = s * tx
                    ft_applied[p, 1] = s * ty
                    ft_applied[p, 2] = s * tz
                else:
                    mode[p] = MODE_STICK
                    g[G_KTDT] = kt * dt
                    ft_applied[p, 0] = -kt * tx
                    ft_applied[p, 1] = -kt * ty
                    ft_applied[p, 2] = -kt * tz


@nb.njit(cache=True, inline="always")
def _frozen_friction(g, p, m, xi, nx, ny, nz, kt, bound, dt, ft_applied):
    """A contact's tangential spring in a frozen mode: sticking (implicit, k_t dt) or sliding
    at the Coulomb bound, with the committed stretch projected on this geometry."""
    xn = xi[p, 0] * nx + xi[p, 1] * ny + xi[p, 2] * nz
    tx = xi[p, 0] - xn * nx
    ty = xi[p, 1] - xn * ny
    tz = xi[p, 2] - xn * nz
    if m == MODE_STICK:
        g[G_KTDT] = kt * dt
        ft_applied[p, 0] = -kt * tx
        ft_applied[p, 1] = -kt * ty
        ft_applied[p, 2] = -kt * tz
    else:
        tmag = kt * np.sqrt(tx * tx + ty * ty + tz * tz)
        if tmag > 0.0 and bound > 0.0:
            sc = -bound / tmag * kt
            ft_applied[p, 0] = sc * tx
            ft_applied[p, 1] = sc * ty
            ft_applied[p, 2] = sc * tz


@nb.njit(cache=True)
def pair_status(geo, prm, status):
    """Which interactions each pair has at the geometry of ``geo`` (bits ``S_*``)."""
    h_out = prm[P_H_OUT]
    rep_on = prm[P_F_R] != 0.0
    att_on = prm[P_HAMAKER] != 0.0
    rep_cut = prm[P_REP_CUT]
    att_cut = prm[P_ATT_CUT]
    for p in range(geo.shape[0]):
        s = 0
        if geo[p, G_ACTIVE] != 0.0:
            h = geo[p, G_H]
            if h < h_out:
                s |= S_LUB
            if rep_on and h <= rep_cut:
                s |= S_REP
            if att_on and h <= att_cut:
                s |= S_ATT
        status[p] = s


@nb.njit(cache=True, inline="always")
def _rhs_pair(p, geo, ft_applied, status, frozen, kn, f_r, kappa, rep_cut, hamaker, eps_rel, att_cut, jump):
    """One active pair's explicit force on i and torques on i and j (see :func:`right_hand_side`)."""
    g = geo[p]
    nx = g[G_NX]
    ny = g[G_NY]
    nz = g[G_NZ]
    h = g[G_H]
    ai = g[G_AI]
    aj = g[G_AJ]
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tix = 0.0
    tiy = 0.0
    tiz = 0.0
    tjx = 0.0
    tjy = 0.0
    tjz = 0.0
    if h < 0.0:
        fx += kn * h * nx + ft_applied[p, 0]
        fy += kn * h * ny + ft_applied[p, 1]
        fz += kn * h * nz + ft_applied[p, 2]
        cx = ny * ft_applied[p, 2] - nz * ft_applied[p, 1]
        cy = nz * ft_applied[p, 0] - nx * ft_applied[p, 2]
        cz = nx * ft_applied[p, 1] - ny * ft_applied[p, 0]
        tix += ai * cx
        tiy += ai * cy
        tiz += ai * cz
        tjx += aj * cx
        tjy += aj * cy
        tjz += aj * cz
    abar = 2.0 * ai * aj / (ai + aj)
    held = frozen and (status[p] & S_FREE) == 0
    if f_r != 0.0 and ((held and (status[p] & S_REP) != 0) or (not held and h <= rep_cut)):
        m = repulsion_magnitude(h, abar, f_r, kappa)
        fx += m * nx
        fy += m * ny
        fz += m * nz
    if hamaker != 0.0 and ((held and (status[p] & S_ATT) != 0) or (not held and h <= att_cut)):
        m = attraction_magnitude(h, abar, hamaker, eps_rel)
        fx += m * nx
        fy += m * ny
        fz += m * nz
    k = g[G_K]
    if k != 0.0:  # image jump: v gets + k gamma_dot Ly e_x with no particle motion
        lfx, lfy, lfz, a1, a2, a3, b1, b2, b3 = pair_linear(g, k * jump, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                             0.0, 0.0, 0.0)
        fx += lfx
        fy += lfy
        fz += lfz
        tix += a1
        tiy += a2
        tiz += a3
        tjx += b1
        tjy += b2
        tjz += b3
    return fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz


@nb.njit(cache=True)
def right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate, y0, stokes_diag, b,
                    status, frozen, threads=1):
    """R_Stokes U_inf + explicit pair forces (springs, friction, repulsion, attraction)
    + the Lees–Edwards image-velocity terms of the linear pair forces. Repulsion and
    attraction act within their cutoffs, or on the pairs flagged in ``status`` when
    ``frozen`` (see :func:`prepare_step`). With ``threads`` > 1 (and enough pairs) the pairs
    run in parallel and each particle sums its own in pair order: the same bits."""
    n = pos.shape[0]
    kn = prm[P_KN]
    f_r = prm[P_F_R]
    kappa = prm[P_KAPPA]
    rep_cut = prm[P_REP_CUT]
    hamaker = prm[P_HAMAKER]
    eps_rel = prm[P_EPS]
    att_cut = prm[P_ATT_CUT]
    jump = rate * ly
    if use_threads(pair_i.shape[0], threads):
        keep = geo[:, G_ACTIVE] != 0.0
        start, slots = particle_slots(pair_i, pair_j, n, keep)
        _rhs_threaded(pos, geo, ft_applied, rate, y0, stokes_diag, b, status, frozen, kn, f_r, kappa, rep_cut,
                      hamaker, eps_rel, att_cut, jump, start, slots, np.empty((pair_i.shape[0], 9)))
        return
    for i in range(n):
        b[i, 0] = stokes_diag[i, 0] * rate * (pos[i, 1] - y0)
        b[i, 1] = 0.0
        b[i, 2] = 0.0
        b[i, 3] = 0.0
        b[i, 4] = 0.0
        b[i, 5] = stokes_diag[i, 5] * (-0.5 * rate)
    for p in range(pair_i.shape[0]):
        g = geo[p]
        if g[G_ACTIVE] == 0.0:
            continue
        i = pair_i[p]
        j = pair_j[p]
        nx = g[G_NX]
        ny = g[G_NY]
        nz = g[G_NZ]
        h = g[G_H]
        ai = g[G_AI]
        aj = g[G_AJ]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tix = 0.0
        tiy = 0.0
        tiz = 0.0
        tjx = 0.0
        tjy = 0.0
        tjz = 0.0
        if h < 0.0:
            fx += kn * h * nx + ft_applied[p, 0]
            fy += kn * h * ny + ft_applied[p, 1]
            fz += kn * h * nz + ft_applied[p, 2]
            cx = ny * ft_applied[p, 2] - nz * ft_applied[p, 1]
            cy = nz * ft_applied[p, 0] - nx * ft_applied[p, 2]
            cz = nx * ft_applied[p, 1] - ny * ft_applied[p, 0]
            tix += ai * cx
            tiy += ai * cy
            tiz += ai * cz
            tjx += aj * cx
            tjy += aj * cy
            tjz += aj * cz
        abar = 2.0 * ai * aj / (ai + aj)
        held = frozen and (status[p] & S_FREE) == 0
        if f_r != 0.0 and ((held and (status[p] & S_REP) != 0) or (not held and h <= rep_cut)):
            m = repulsion_magnitude(h, abar, f_r, kappa)
            fx += m * nx
            fy += m * ny
            fz += m * nz
        if hamaker != 0.0 and ((held and (status[p] & S_ATT) != 0) or (not held and h <= att_cut)):
            m = attraction_magnitude(h, abar, hamaker, eps_rel)
            fx += m * nx
            fy += m * ny
            fz += m * nz
        k = g[G_K]
        if k != 0.0:  # image jump: v gets + k gamma_dot Ly e_x with no particle motion
            lfx, lfy, lfz, a1, a2, a3, b1, b2, b3 = pair_linear(g, k * jump, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                                 0.0, 0.0, 0.0)
            fx += lfx
            fy += lfy
            fz += lfz
            tix += a1
            tiy += a2
            tiz += a3
            tjx += b1
            tjy += b2
            tjz += b3
        b[i, 0] += fx
        b[i, 1] += fy
        b[i, 2] += fz
        b[j, 0] -= fx
        b[j, 1] -= fy
        b[j, 2] -= fz
        b[i, 3] += tix
        b[i, 4] += tiy
        b[i, 5] += tiz
        b[j, 3] += tjx
        b[j, 4] += tjy
        b[j, 5] += tjz


@nb.njit(cache=True, parallel=True)
def _rhs_threaded(pos, geo, ft_applied, rate, y0, stokes_diag, b, status, frozen, kn, f_r, kappa, rep_cut,
                  hamaker, eps_rel, att_cut, jump, start, slots, buf):
    for p in nb.prange(geo.shape[0]):
        if geo[p, G_ACTIVE] == 0.0:
            continue
        (buf[p, 0], buf[p, 1], buf[p, 2], buf[p, 3], buf[p, 4], buf[p, 5], buf[p, 6], buf[p, 7],
         buf[p, 8]) = _rhs_pair(p, geo, ft_applied, status, frozen, kn, f_r, kappa, rep_cut, hamaker, eps_rel,
                                att_cut, jump)
    for k in nb.prange(pos.shape[0]):
        b0 = stokes_diag[k, 0] * rate * (pos[k, 1] - y0)
        b1 = 0.0
        b2 = 0.0
        b3 = 0.0
        b4 = 0.0
        b5 = stokes_diag[k, 5] * (-0.5 * rate)
        for s in range(start[k], start[k + 1]):
            e = slots[s]
            p = e >> 1
            if (e & 1) == 0:
                b0 += buf[p, 0]
                b1 += buf[p, 1]
                b2 += buf[p, 2]
                b3 += buf[p, 3]
                b4 += buf[p, 4]
                b5 += buf[p, 5]
            else:
                b0 -= buf[p, 0]
                b1 -= buf[p, 1]
                b2 -= buf[p, 2]
                b3 += buf[p, 6]
                b4 += buf[p, 7]
                b5 += buf[p, 8]
        b[k, 0] = b0
        b[k, 1] = b1
        b[k, 2] = b2
        b[k, 3] = b3
        b[k, 4] = b4
        b[k, 5] = b5


@nb.njit(cache=True)
def finish_step(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate, dt, want_stress, stress,
                stats, xi_new, fric_new, ft_trial):
    """After a solve: new contact history, Coulomb violations, stresses, step criteria.

    ``ft_trial`` receives the Coulomb-capped trial force of each violating sticking contact
    (zero elsewhere). Returns (violations, max sliding speed, min gap/approach-speed time)."""
    kn = prm[P_KN]
    kt = prm[P_KT]
    mu_c = prm[P_MU_C]
    f_cl = prm[P_F_CL]
    f_r = prm[P_F_R]
    kappa = prm[P_KAPPA]
    rep_cut = prm[P_REP_CUT]
    hamaker = prm[P_HAMAKER]
    eps_rel = prm[P_EPS]
    att_cut = prm[P_ATT_CUT]
    h_in = prm[P_H_IN]
    h_out = prm[P_H_OUT]
    jump = rate * ly
    viol = 0
    vslide = 0.0
    t_gap = 1e300
    n_in = 0
    n_con = 0
    n_fric = 0
    ov_sum = 0.0
    ov_max = 0.0
    for p in range(pair_i.shape[0]):
        xi_new[p, 0] = 0.0
        xi_new[p, 1] = 0.0
        xi_new[p, 2] = 0.0
        fric_new[p] = 0
        # only this solve's violations: a trial force left from an earlier solve (a last attempt,
        # a Heun stage) switched its contact at the next violation anywhere, and the scratch
        # arrays are new at every kernel call, so results depended on where calls ended
        ft_trial[p, 0] = 0.0
        ft_trial[p, 1] = 0.0
        ft_trial[p, 2] = 0.0
        g = geo[p]
        if g[G_ACTIVE] == 0.0:
            continue
        n_in += 1
        i = pair_i[p]
        j = pair_j[p]
        nx = g[G_NX]
        ny = g[G_NY]
        nz = g[G_NZ]
        h = g[G_H]
        d = g[G_D]
        ai = g[G_AI]
        aj = g[G_AJ]
        dx = d * nx
        dy = d * ny
        dz = d * nz
        vx = U[i, 0] - U[j, 0] + g[G_K] * jump
        vy = U[i, 1] - U[j, 1]
        vz = U[i, 2] - U[j, 2]
        vn = vx * nx + vy * ny + vz * nz
        if vn > 0.0:  # approaching: gap closes at speed vn
            hs = h if h > h_in else h_in
            tg = hs / vn
            if tg < t_gap:
                t_gap = tg
        if want_stress and h < h_out:
            # lubrication alone (the implicit springs are in the contact terms below)
            ktdt = g[G_KTDT]
            kndt = g[G_KNDT]
            g[G_KTDT] = 0.0
            g[G_KNDT] = 0.0
            lfx, lfy, lfz, a1, a2, a3, b1, b2, b3 = pair_linear(g, vx, vy, vz, U[i, 3], U[i, 4], U[i, 5],
                                                                 U[j, 3], U[j, 4], U[j, 5])
            g[G_KTDT] = ktdt
            g[G_KNDT] = kndt
            sym_outer_add(stress[LUBRICATION], lfx, lfy, lfz, dx, dy, dz)
        if h < 0.0:
            n_con += 1
            ov_sum -= h
            if -h > ov_max:
                ov_max = -h
            fn = kn * h - g[G_KNDT] * vn  # implicit normal spring (+ damping)
            fnx = fn * nx
            fny = fn * ny
            fnz = fn * nz
            fn_mag = abs(fn)
            ftx = 0.0
            fty = 0.0
            ftz = 0.0
            m = mode[p]
            if m != MODE_NONE:
                fric_new[p] = 1
                n_fric += 1
            if m == MODE_STICK or m == MODE_SLIDE:
                # slip velocity and the stretch advanced over the step
                sx, sy, sz = slip_velocity(ai, aj, nx, ny, nz, vx, vy, vz, U[i, 3], U[i, 4], U[i, 5],
                                           U[j, 3], U[j, 4], U[j, 5])
                sp = np.sqrt(sx * sx + sy * sy + sz * sz)
                if sp > vslide:
                    vslide = sp
                xn = xi[p, 0] * nx + xi[p, 1] * ny + xi[p, 2] * nz
                ex = xi[p, 0] - xn * nx + sx * dt
                ey = xi[p, 1] - xn * ny + sy * dt
                ez = xi[p, 2] - xn * nz + sz * dt
                bound = mu_c * (fn_mag - f_cl)
                if bound < 0.0:
                    bound = 0.0
                emag = kt * np.sqrt(ex * ex + ey * ey + ez * ez)
                if m == MODE_STICK:
                    ftx = -kt * ex
                    fty = -kt * ey
                    ftz = -kt * ez
                    if emag > bound * (1.0 + 1e-9):
                        viol += 1
                        sc = bound / emag
                        ft_trial[p, 0] = ftx * sc
                        ft_trial[p, 1] = fty * sc
                        ft_trial[p, 2] = ftz * sc
                else:
                    ftx = ft_applied[p, 0]
                    fty = ft_applied[p, 1]
                    ftz = ft_applied[p, 2]
                if emag > bound and emag > 0.0:
                    sc = bound / emag
                    ex *= sc
                    ey *= sc
                    ez *= sc
                xi_new[p, 0] = ex
                xi_new[p, 1] = ey
                xi_new[p, 2] = ez
            if want_stress:
                outer_add(stress[CONTACT_NORMAL], fnx, fny, fnz, dx, dy, dz)
                outer_add(stress[CONTACT_TANGENTIAL], ftx, fty, ftz, dx, dy, dz)
        if want_stress:
            abar = 2.0 * ai * aj / (ai + aj)
            if f_r != 0.0 and h <= rep_cut:
                m2 = repulsion_magnitude(h, abar, f_r, kappa)
                outer_add(stress[REPULSION], m2 * nx, m2 * ny, m2 * nz, dx, dy, dz)
            if hamaker != 0.0 and h <= att_cut:
                m2 = attraction_magnitude(h, abar, hamaker, eps_rel)
                outer_add(stress[ATTRACTION], m2 * nx, m2 * ny, m2 * nz, dx, dy, dz)
    stats[0] = n_in
    stats[1] = n_con
    stats[2] = n_fric
    stats[3] = ov_sum
    stats[4] = ov_max
    return viol, vslide, t_gap


@nb.njit(cache=True)
def pair_scratch(P):
    """Per-pair work arrays of a step: geometry, contact modes, applied and trial tangential
    forces, new history (sized to the Verlet list, so rebuilt with it)."""
    return (np.zeros((P, N_GEO)), np.zeros(P, np.int8), np.zeros((P, 3)), np.zeros((P, 3)),
            np.zeros((P, 3)), np.zeros(P, np.int8))


@nb.njit(cache=True, inline="always")
def finish_or_switch(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate, dt, want_stress, stress,
                     stats, xi_new, fric_new, ft_trial, attempt, work):
    """The end of one attempt of a start-of-step solve (every overdamped scheme): the stress
    (when ``want_stress``) and history of :func:`finish_step` at the solved velocities, then
    either the solve stands (no sticking contact beyond the Coulomb bound, or the last of three
    attempts) or the violating contacts slide at the bound (:func:`coulomb_switch`, counted in
    ``work[W_VIOL]``) and the caller solves again. Returns (stands, max sliding speed, closing
    time of the nearest gap)."""
    stress[:, :, :] = 0.0
    viol, vslide, t_gap = finish_step(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate, dt,
                                      want_stress, stress, stats, xi_new, fric_new, ft_trial)
    if viol == 0 or attempt == 2:
        return True, vslide, t_gap
    work[W_VIOL] += 1
    coulomb_switch(mode, geo, ft_applied, ft_trial)
    return False, vslide, t_gap


@nb.njit(cache=True)
def coulomb_switch(mode, geo, ft_applied, ft_trial):
    """Sticking contacts whose implicit force exceeded the Coulomb bound slide at it."""
    for p in range(mode.shape[0]):
        if mode[p] == MODE_STICK:
            fx = ft_trial[p, 0]
            fy = ft_trial[p, 1]
            fz = ft_trial[p, 2]
            if fx != 0.0 or fy != 0.0 or fz != 0.0:
                mode[p] = MODE_SLIDE
                geo[p, G_KTDT] = 0.0
                ft_applied[p, 0] = fx
                ft_applied[p, 1] = fy
                ft_applied[p, 2] = fz
                ft_trial[p, 0] = 0.0
                ft_trial[p, 1] = 0.0
                ft_trial[p, 2] = 0.0
