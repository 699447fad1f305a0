"""Overdamped (inertialess, St -> 0) integrator: one sparse SPD solve per step.

At every step the force and torque on each particle vanish. Stokes drag and
lubrication are linear in the velocities U = (u_i, w_i); so are the contact
springs when they are advanced implicitly over the step (backward Euler):

    F_n = k_n (h + dh/dt dt) n,        dh/dt = -(v . n)
    F_t = -k_t (P_t xi + v_s dt)       (sticking contacts; v_s the slip velocity)

which turns their stiffness into resistances ``k_n dt n n`` and
``k_t dt G^T G`` (G: velocities -> slip) and removes the stiff explicit limit
dt < zeta / k. So each step solves

    (R_Stokes + R_lub + R_springs) U = R_Stokes U_inf + F_explicit + F_jump

where F_explicit holds the spring forces of the current overlaps and stretches,
sliding friction (Coulomb, at its bound), repulsion and attraction, and F_jump
the Lees–Edwards image-velocity terms. The solve is a conjugate gradient with a
6x6 block-Jacobi preconditioner, matrix-free (per-pair coefficients computed once
per step), warm-started from the previous velocities. Sticking contacts whose
implicit tangential force exceeds the Coulomb bound are switched to sliding and
the step is solved again (at most twice).

Positions advance with Heun's predictor–corrector (a second solve at the predicted
positions, warm-started, and the mean velocity; second order) or explicit Euler (one
solve). The default (``scheme = "auto"``) is Heun in oscillatory shear, where Euler's
first-order error accumulates cycle after cycle as spurious irreversibility (eta' off
by 8e-3 after 4 cycles of the paper's case, against 9e-5 with Heun), and Euler in steady
shear, where the flow is irreversible anyway and Heun would triple the cost. The step adapts:
``dt = min(max_displacement * a_min / max(non-affine speed, sliding speed),
gap_fraction * max(h, h_in) / approach speed, max_strain / |gamma_dot(t)|)``,
from the previous step's velocities, clipped so that samples, frames and the end
land exactly on their times. Under oscillation the non-affine velocities scale with
gamma_dot(t), so flow reversal costs nothing extra. Stresses come from the solved
velocities (lubrication stresslet of the solved relative motion, contact forces
after the implicit update).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.box import minimum_image, wrap_offset, wrap_positions
from rheodem.flow import rate_at, strain_at
from rheodem.forces.attraction import attraction_magnitude
from rheodem.forces.pairs import (ATTRACTION, CONTACT_NORMAL, CONTACT_TANGENTIAL, LUBRICATION, N_STATS,
                                  P_ATT_CUT, P_EPS, P_F_CL, P_F_R, P_FRICTIONAL, P_GAMMA_N, P_H_IN, P_H_OUT,
                                  P_HAMAKER, P_KAPPA, P_KN, P_KT, P_MU_C, P_REACH, P_REP_CUT, REPULSION,
                                  outer_add, sym_outer_add)
from rheodem.forces.contact import slip_velocity
from rheodem.forces.lubrication import lubrication_force, lubrication_resistances
from rheodem.forces.repulsion import repulsion_magnitude
from rheodem.integrators.inertial import sample_row, transfer_history
from rheodem.kernels import FASTMATH
from rheodem.neighbors import build_pairs, list_is_stale

# per-pair geometry / coefficient table columns
G_ACTIVE, G_NX, G_NY, G_NZ, G_H, G_D, G_K = range(7)
G_XA, G_YA, G_YBII, G_YBJI, G_YCII, G_YCIJ, G_YCJJ, G_KNDT, G_KTDT, G_AI, G_AJ = range(7, 18)
N_GEO = 18
# contact modes
MODE_NONE, MODE_NEW, MODE_STICK, MODE_SLIDE = 0, 1, 2, 3
# adaptive-step settings vector
A_DISP, A_GAP, A_STRAIN, A_DT_MAX, A_DT_MIN, A_RTOL, A_MAXITER, A_HEUN = range(8)
N_ADAPT = 8
# diagnostics returned per chunk
D_STEPS, D_SOLVES, D_ITERS, D_RESID, D_REBUILDS, D_VIOL = range(6)
N_DIAG = 6


@nb.njit(cache=True, inline="always")
def _pair_linear(g, vx, vy, vz, wix, wiy, wiz, wjx, wjy, wjz):
    """Linear (velocity-proportional) pair force on i and torques on i, j: lubrication from
    the stored resistances plus the implicit springs. ``v = u_i - u_j`` (+ image jump)."""
    nx = g[G_NX]
    ny = g[G_NY]
    nz = g[G_NZ]
    # the implicit normal spring acts like extra squeeze resistance k_n dt
    fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz = lubrication_force(
        g[G_XA] + g[G_KNDT], g[G_YA], g[G_YBII], g[G_YBJI], g[G_YCII], g[G_YCIJ], g[G_YCJJ],
        nx, ny, nz, vx, vy, vz, wix, wiy, wiz, wjx, wjy, wjz)
    ktdt = g[G_KTDT]
    if ktdt != 0.0:
        ai = g[G_AI]
        aj = g[G_AJ]
        sx, sy, sz = slip_velocity(ai, aj, nx, ny, nz, vx, vy, vz, wix, wiy, wiz, wjx, wjy, wjz)
        ftx = -ktdt * sx
        fty = -ktdt * sy
        ftz = -ktdt * sz
        fx += ftx
        fy += fty
        fz += ftz
        cx = ny * ftz - nz * fty
        cy = nz * ftx - nx * ftz
        cz = nx * fty - ny * ftx
        tix += ai * cx
        tiy += ai * cy
        tiz += ai * cz
        tjx += aj * cx
        tjy += aj * cy
        tjz += aj * cz
    return fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz


@nb.njit(cache=True)
def active_pairs(geo, pair_i, pair_j):
    """Compact list of the pairs in range: (index into the list, i, j)."""
    m = 0
    for p in range(geo.shape[0]):
        if geo[p, G_ACTIVE] != 0.0:
            m += 1
    act = np.empty((m, 3), np.int64)
    m = 0
    for p in range(geo.shape[0]):
        if geo[p, G_ACTIVE] != 0.0:
            act[m, 0] = p
            act[m, 1] = pair_i[p]
            act[m, 2] = pair_j[p]
            m += 1
    return act


@nb.njit(cache=True, fastmath=FASTMATH)
def resistance_matvec(U, geo, act, stokes_diag, out):
    """``out = R U`` for U (N, 6) = (u, w): Stokes drag + every linear pair term.

    ``act`` is :func:`active_pairs` of the step."""
    n = U.shape[0]
    for i in range(n):
        for c in range(6):
            out[i, c] = stokes_diag[i, c] * U[i, c]
    for m in range(act.shape[0]):
        g = geo[act[m, 0]]
        i = act[m, 1]
        j = act[m, 2]
        fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz = _pair_linear(
            g, U[i, 0] - U[j, 0], U[i, 1] - U[j, 1], U[i, 2] - U[j, 2],
            U[i, 3], U[i, 4], U[i, 5], U[j, 3], U[j, 4], U[j, 5])
        out[i, 0] -= fx
        out[i, 1] -= fy
        out[i, 2] -= fz
        out[j, 0] += fx
        out[j, 1] += fy
        out[j, 2] += fz
        out[i, 3] -= tix
        out[i, 4] -= tiy
        out[i, 5] -= tiz
        out[j, 3] -= tjx
        out[j, 4] -= tjy
        out[j, 5] -= tjz


@nb.njit(cache=True, inline="always")
def _add_self_block(blk, s, xa, ya, yb_uw, yc, kt, a, nx, ny, nz):
    """Add one particle's self block of a pair: lubrication + implicit springs.

    uu: xa nn + ya P_t + kt P_t; uw: yb_uw [n]x - s kt a [n]x; wu: transpose;
    ww: (yc + kt a^2) P_t. ``s`` = +1 for i, -1 for j (sign of the slip coupling)."""
    n = (nx, ny, nz)
    for r in range(3):
        for c in range(3):
            nn = n[r] * n[c]
            pt = (1.0 if r == c else 0.0) - nn
            blk[r, c] += xa * nn + (ya + kt) * pt
            blk[3 + r, 3 + c] += (yc + kt * a * a) * pt
    # cross-product matrix [n]x
    cr = ((0.0, -nz, ny), (nz, 0.0, -nx), (-ny, nx, 0.0))
    coef = yb_uw - s * kt * a
    for r in range(3):
        for c in range(3):
            blk[r, 3 + c] += coef * cr[r][c]
            blk[3 + c, r] += coef * cr[r][c]


@nb.njit(cache=True)
def block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks):
    """Inverse 6x6 diagonal blocks of R (block Jacobi), via Cholesky."""
    n = stokes_diag.shape[0]
    blocks = np.zeros((n, 6, 6))
    for i in range(n):
        for c in range(6):
            blocks[i, c, c] = stokes_diag[i, c]
    for p in range(pair_i.shape[0]):
        g = geo[p]
        if g[G_ACTIVE] == 0.0:
            continue
        xa = g[G_XA] + g[G_KNDT]
        kt = g[G_KTDT]
        _add_self_block(blocks[pair_i[p]], 1.0, xa, g[G_YA], g[G_YBII], g[G_YCII], kt, g[G_AI],
                        g[G_NX], g[G_NY], g[G_NZ])
        _add_self_block(blocks[pair_j[p]], -1.0, xa, g[G_YA], -g[G_YBJI], g[G_YCJJ], kt, g[G_AJ],
                        g[G_NX], g[G_NY], g[G_NZ])
    L = np.zeros((6, 6))
    y = np.zeros(6)
    for i in range(n):
        a = blocks[i]
        # Cholesky a = L L^T
        for r in range(6):
            for c in range(r + 1):
                s = a[r, c]
                for k in range(c):
                    s -= L[r, k] * L[c, k]
                if r == c:
                    L[r, r] = np.sqrt(s if s > 1e-300 else 1e-300)
                else:
                    L[r, c] = s / L[c, c]
        # inverse: solve L L^T X = I column by column
        for col in range(6):
            for r in range(6):
                s = 1.0 if r == col else 0.0
                for k in range(r):
                    s -= L[r, k] * y[k]
                y[r] = s / L[r, r]
            for r in range(5, -1, -1):
                s = y[r]
                for k in range(r + 1, 6):
                    s -= L[k, r] * inv_blocks[i, k, col]
                inv_blocks[i, r, col] = s / L[r, r]


@nb.njit(cache=True, fastmath=FASTMATH)
def _apply_prec(inv_blocks, r, z):
    for i in range(r.shape[0]):
        for a in range(6):
            s = 0.0
            for b in range(6):
                s += inv_blocks[i, a, b] * r[i, b]
            z[i, a] = s


@nb.njit(cache=True, inline="always")
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        for c in range(6):
            s += a[i, c] * b[i, c]
    return s


@nb.njit(cache=True, fastmath=FASTMATH)
def pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter):
    """Preconditioned conjugate gradient for R U = b, starting from U (updated in place).

    Returns (iterations, relative residual |b - R U| / |b|)."""
    n = U.shape[0]
    r = np.empty((n, 6))
    z = np.empty((n, 6))
    q = np.empty((n, 6))
    resistance_matvec(U, geo, act, stokes_diag, q)
    bnorm = 0.0
    for i in range(n):
        for c in range(6):
            r[i, c] = b[i, c] - q[i, c]
            bnorm += b[i, c] * b[i, c]
    bnorm = np.sqrt(bnorm)
    if bnorm == 0.0:
        bnorm = 1.0
    _apply_prec(inv_blocks, r, z)
    d = z.copy()
    rz = _dot(r, z)
    it = 0
    res = np.sqrt(_dot(r, r)) / bnorm
    while res > rtol and it < maxiter:
        resistance_matvec(d, geo, act, stokes_diag, q)
        alpha = rz / _dot(d, q)
        rr = 0.0
        for i in range(n):
            for c in range(6):
                U[i, c] += alpha * d[i, c]
                r[i, c] -= alpha * q[i, c]
                rr += r[i, c] * r[i, c]
        res = np.sqrt(rr) / bnorm
        it += 1
        if res <= rtol:
            break
        _apply_prec(inv_blocks, r, z)
        rz_new = _dot(r, z)
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            for c in range(6):
                d[i, c] = z[i, c] + beta * d[i, c]
    return it, res


@nb.njit(cache=True, fastmath=FASTMATH)
def prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                 geo, mode, ft_applied):
    """Per-pair geometry, lubrication coefficients, implicit spring terms and contact modes."""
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
    for p in range(pair_i.shape[0]):
        g = geo[p]
        g[:] = 0.0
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
        if d2 >= rc * rc:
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
        if h < h_out:
            (g[G_XA], g[G_YA], g[G_YBII], g[G_YBJI], g[G_YCII], g[G_YCIJ],
             g[G_YCJJ]) = lubrication_resistances(cf, (species[i] * ns + species[j]) * 8, h, ai, aj, h_in)
        if h < 0.0:
            g[G_KNDT] = kn * dt + gamma_n
            fn_mag = kn * (-h)
            if frictional and fn_mag > f_cl:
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


@nb.njit(cache=True)
def right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate, y0, stokes_diag, b):
    """R_Stokes U_inf + explicit pair forces (springs, friction, repulsion, attraction)
    + the Lees–Edwards image-velocity terms of the linear pair forces."""
    n = pos.shape[0]
    for i in range(n):
        b[i, 0] = stokes_diag[i, 0] * rate * (pos[i, 1] - y0)
        b[i, 1] = 0.0
        b[i, 2] = 0.0
        b[i, 3] = 0.0
        b[i, 4] = 0.0
        b[i, 5] = stokes_diag[i, 5] * (-0.5 * rate)
    kn = prm[P_KN]
    f_r = prm[P_F_R]
    kappa = prm[P_KAPPA]
    rep_cut = prm[P_REP_CUT]
    hamaker = prm[P_HAMAKER]
    eps_rel = prm[P_EPS]
    att_cut = prm[P_ATT_CUT]
    jump = rate * ly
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
        if f_r != 0.0 and h <= rep_cut:
            m = repulsion_magnitude(h, abar, f_r, kappa)
            fx += m * nx
            fy += m * ny
            fz += m * nz
        if hamaker != 0.0 and h <= att_cut:
            m = attraction_magnitude(h, abar, hamaker, eps_rel)
            fx += m * nx
            fy += m * ny
            fz += m * nz
        k = g[G_K]
        if k != 0.0:  # image jump: v gets + k gamma_dot Ly e_x with no particle motion
            lfx, lfy, lfz, a1, a2, a3, b1, b2, b3 = _pair_linear(g, k * jump, 0.0, 0.0, 0.0, 0.0, 0.0,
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


@nb.njit(cache=True)
def finish_step(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate, dt, want_stress, stress,
                stats, xi_new, fric_new, ft_trial):
    """After a solve: new contact history, Coulomb violations, stresses, step criteria.

    Returns (violations, max sliding speed, min gap/approach-speed time)."""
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
            lfx, lfy, lfz, a1, a2, a3, b1, b2, b3 = _pair_linear(g, vx, vy, vz, U[i, 3], U[i, 4], U[i, 5],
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
def _pair_scratch(P):
    """Per-pair work arrays of a step: geometry, contact modes, applied and trial tangential
    forces, new history (sized to the Verlet list, so rebuilt with it)."""
    return (np.zeros((P, N_GEO)), np.zeros(P, np.int8), np.zeros((P, 3)), np.zeros((P, 3)),
            np.zeros((P, 3)), np.zeros(P, np.int8))


@nb.njit(cache=True)
def advance_overdamped(pos, U, unwrapped, radius, species, coef, prm, adapt, stokes_diag,
                       pair_i, pair_j, xi, fric, nonaffine, max_na, travel, strain_total,
                       lx, ly, lz, y0, phi, flow_code, flow_amp, flow_omega, t, dt_next, step,
                       t_stop, max_steps, sample_dt, reach, skin, final_sample, samples, diag):
    """Advance from time ``t`` to ``t_stop`` (or ``max_steps`` steps).

    ``U`` (N, 6) holds the last solved velocities (warm start). A stress sample is
    taken at every multiple of ``sample_dt`` (steps are clipped to land on them).
    With ``final_sample``, a sample due at ``t_stop`` is taken there (a solve without
    moving or committing), which ends a run.
    Returns ``(pair_i, pair_j, xi, fric, max_na, travel, strain_total, t, dt_next, step,
    n_samples)``; ``diag`` accumulates steps, solves, CG iterations, max residual,
    rebuilds, Coulomb re-solves.
    """
    n = pos.shape[0]
    volume = lx * ly * lz
    amin = 1e300
    amax = 0.0
    for i in range(n):
        if radius[i] > amax:
            amax = radius[i]
        if radius[i] < amin:
            amin = radius[i]
    rc_max = 2.0 * amax + reach
    P = pair_i.shape[0]
    geo, mode, ft_applied, ft_trial, xi_new, fric_new = _pair_scratch(P)
    inv_blocks = np.zeros((n, 6, 6))
    b = np.zeros((n, 6))
    stress = np.zeros((6, 3, 3))
    stats = np.zeros(N_STATS)
    n_samples = 0
    rtol = adapt[A_RTOL]
    maxiter = int(adapt[A_MAXITER])
    eps_t = 1e-12 * sample_dt
    steps_here = 0
    heun = adapt[A_HEUN] != 0.0
    pos_p = np.empty((n, 3))
    U_n = np.empty((n, 6))
    U_move = np.empty((n, 3))
    while True:
        done = t >= t_stop - eps_t or steps_here >= max_steps
        strain = strain_at(flow_code, flow_amp, flow_omega, t)
        rate = rate_at(flow_code, flow_amp, flow_omega, t)
        delta = wrap_offset(strain * ly, lx)
        # the step: adaptive, clipped to the next sample and the stop time
        k_s = np.floor(t / sample_dt + 1e-9)
        on_sample = abs(t - k_s * sample_dt) <= eps_t or abs(t - (k_s + 1) * sample_dt) <= eps_t
        if done and not (final_sample and on_sample):
            break
        t_next_sample = (k_s + 1) * sample_dt
        if abs(t - t_next_sample) <= eps_t:
            t_next_sample += sample_dt
        dt = dt_next if dt_next > adapt[A_DT_MIN] else adapt[A_DT_MIN]
        t_end = t_stop
        if t_next_sample < t_end:
            t_end = t_next_sample
        if t + dt >= t_end - eps_t:
            dt = t_end - t
        if done:
            dt = adapt[A_DT_MIN]  # final sample only: nothing moves or is committed
        # list validity (positions move only between solves)
        if list_is_stale(max_na, travel, rc_max, skin):
            new_i, new_j = build_pairs(pos, radius, lx, ly, lz, delta, reach + skin)
            xi, fric = transfer_history(pair_i, pair_j, xi, fric, new_i, new_j)
            pair_i = new_i
            pair_j = new_j
            P = pair_i.shape[0]
            geo, mode, ft_applied, ft_trial, xi_new, fric_new = _pair_scratch(P)
            nonaffine[:, :] = 0.0
            max_na = 0.0
            travel = 0.0
            diag[D_REBUILDS] += 1
        prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                     geo, mode, ft_applied)
        act = active_pairs(geo, pair_i, pair_j)
        for attempt in range(3):
            right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate, y0, stokes_diag, b)
            block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks)
            it, res = pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter)
            diag[D_SOLVES] += 1
            diag[D_ITERS] += it
            if res > diag[D_RESID]:
                diag[D_RESID] = res
            stress[:, :, :] = 0.0
            viol, vslide, t_gap = finish_step(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly,
                                              rate, dt, on_sample, stress, stats, xi_new, fric_new, ft_trial)
            if viol == 0 or attempt == 2:
                break
            # switch the violating sticking contacts to sliding at the Coulomb bound; solve again
            diag[D_VIOL] += 1
            for p in range(pair_i.shape[0]):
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
        if on_sample:
            sample_row(samples[n_samples], step, t, strain, strain_total, rate, stress, stats, volume, phi)
            n_samples += 1
        if done:
            break
        for p in range(pair_i.shape[0]):
            xi[p, 0] = xi_new[p, 0]
            xi[p, 1] = xi_new[p, 1]
            xi[p, 2] = xi_new[p, 2]
            fric[p] = fric_new[p]
        # next step from these velocities: displacement, gap and strain bounds
        vmax = vslide
        for i in range(n):
            ux = U[i, 0] - rate * (pos[i, 1] - y0)
            s2 = ux * ux + U[i, 1] * U[i, 1] + U[i, 2] * U[i, 2]
            if s2 > vmax * vmax:
                vmax = np.sqrt(s2)
        dtn = adapt[A_DT_MAX]
        if vmax > 0.0 and adapt[A_DISP] * amin / vmax < dtn:
            dtn = adapt[A_DISP] * amin / vmax
        if adapt[A_GAP] * t_gap < dtn:
            dtn = adapt[A_GAP] * t_gap
        if abs(rate) > 0.0 and adapt[A_STRAIN] / abs(rate) < dtn:
            dtn = adapt[A_STRAIN] / abs(rate)
        if dtn < adapt[A_DT_MIN]:
            dtn = adapt[A_DT_MIN]
        dt_next = dtn
        t_new = t + dt
        strain_new = strain_at(flow_code, flow_amp, flow_omega, t_new)
        if heun:
            # Heun: solve again at the predicted positions x + U dt (time t + dt, the committed
            # end-of-step springs) and move with the mean velocity (second order)
            for i in range(n):
                for c in range(3):
                    pos_p[i, c] = pos[i, c] + U[i, c] * dt
                for c in range(6):
                    U_n[i, c] = U[i, c]
            rate_p = rate_at(flow_code, flow_amp, flow_omega, t_new)
            prepare_step(pos_p, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz,
                         wrap_offset(strain_new * ly, lx), dt, prm, geo, mode, ft_applied)
            act = active_pairs(geo, pair_i, pair_j)
            right_hand_side(pos_p, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate_p, y0, stokes_diag, b)
            block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks)
            it, res = pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter)
            diag[D_SOLVES] += 1
            diag[D_ITERS] += it
            if res > diag[D_RESID]:
                diag[D_RESID] = res
            for i in range(n):
                for c in range(3):
                    U_move[i, c] = 0.5 * (U_n[i, c] + U[i, c])
        else:
            for i in range(n):
                for c in range(3):
                    U_move[i, c] = U[i, c]
        # move
        dgamma = strain_new - strain
        m2 = 0.0
        for i in range(n):
            yi = pos[i, 1]
            for c in range(3):
                dd = U_move[i, c] * dt
                pos[i, c] += dd
                unwrapped[i, c] += dd
                nonaffine[i, c] += dd
            nonaffine[i, 0] -= dgamma * (yi - y0)
            s2 = nonaffine[i, 0] ** 2 + nonaffine[i, 1] ** 2 + nonaffine[i, 2] ** 2
            if s2 > m2:
                m2 = s2
        if np.sqrt(m2) > max_na:
            max_na = np.sqrt(m2)
        travel += abs(dgamma)
        strain_total += abs(dgamma)
        rate_new = rate_at(flow_code, flow_amp, flow_omega, t_new)
        # wrap with the new offset; the stored velocities (warm start) get the jump too
        wrap_positions(pos, U[:, :3], lx, ly, lz, wrap_offset(strain_new * ly, lx), rate_new * ly)
        t = t_new
        if abs(t - t_end) <= eps_t:
            t = t_end
        step += 1
        steps_here += 1
        diag[D_STEPS] += 1
    # a sample due exactly at t_stop is taken by the next call (or the final evaluation)
    return pair_i, pair_j, xi, fric, max_na, travel, strain_total, t, dt_next, step, n_samples


@nb.njit(cache=True)
def assemble_matrix(geo, act, stokes_diag):
    """The resistance matrix R as COO triplets (rows, cols, values), 6N x 6N.

    For the direct-solver comparison and tests; the time loop never forms it."""
    n = stokes_diag.shape[0]
    m = act.shape[0]
    nnz = 6 * n + 144 * m
    rows = np.empty(nnz, np.int64)
    cols = np.empty(nnz, np.int64)
    vals = np.empty(nnz)
    q = 0
    for i in range(n):
        for c in range(6):
            rows[q] = 6 * i + c
            cols[q] = 6 * i + c
            vals[q] = stokes_diag[i, c]
            q += 1
    e = np.zeros(12)
    for k in range(m):
        g = geo[act[k, 0]]
        i = act[k, 1]
        j = act[k, 2]
        base = (6 * i, 6 * i + 3, 6 * j, 6 * j + 3)  # u_i, w_i, u_j, w_j
        for col in range(12):
            e[:] = 0.0
            e[col] = 1.0
            # e = (u_i, w_i, u_j, w_j); v = u_i - u_j
            fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz = _pair_linear(
                g, e[0] - e[6], e[1] - e[7], e[2] - e[8], e[3], e[4], e[5], e[9], e[10], e[11])
            gen = (fx, fy, fz, tix, tiy, tiz, -fx, -fy, -fz, tjx, tjy, tjz)
            cidx = base[col // 3] + col % 3
            for r in range(12):
                rows[q] = base[r // 3] + r % 3
                cols[q] = cidx
                vals[q] = -gen[r]
                q += 1
    return rows, cols, vals
