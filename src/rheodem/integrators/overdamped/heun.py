"""The displacement-bounded overdamped schemes: explicit Euler and Heun's predictor–corrector.

One step from t to t + dt (the velocities U at t are already solved, with the implicit
springs over dt, and the contact history of that solve committed):

    Euler:  x(t + dt) = x + U dt
    Heun:   U* = U(x + U dt, t + dt)  (a second solve, warm-started from U, with the
            committed springs);  x(t + dt) = x + (U + U*) dt / 2

then, at the new time: the next step dt' is chosen from the velocities of the last solve
at t (``dt' = min(max_displacement a_min / max(non-affine speed, sliding speed),
gap_fraction max(h, h_in) / approach speed, max_strain_step / |gamma_dot(t)|)``) and clipped
so that samples, frames and the end land exactly on their times; the velocities at the
new time are solved with the springs implicit over dt' (:func:`..assembly.prepare_step`);
sticking contacts whose implicit force exceeds the Coulomb bound switch to sliding and the
solve is repeated (at most twice); the stress of that solve is the sample when the time is
a sample time; the contact history is committed.

This is the scheme of rheodem 0.1 (``scheme = "heun"`` or ``"euler"``), unchanged: the same
step control, warm starts and order of operations, with the loop entered at the solve, so
that the state between calls holds the solved velocities at its own time.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.box import wrap_offset, wrap_positions
from rheodem.flow import rate_at, strain_at
from rheodem.forces.pairs import N_STATS
from rheodem.integrators.overdamped.assembly import (MODE_SLIDE, MODE_STICK, finish_step, pair_scratch,
                                                     prepare_step, right_hand_side)
from rheodem.integrators.overdamped.solver import G_KTDT, active_pairs, block_preconditioner, pcg
from rheodem.integrators.samples import sample_row
from rheodem.neighbors import build_pairs, list_is_stale, transfer_history

# step-control vector of the kernels (layout shared by every overdamped scheme)
C_DISP, C_GAP, C_STRAIN, C_DT_MAX, C_DT_MIN, C_RTOL, C_MAXITER, C_HEUN, C_TOL, C_GAPTOL = range(10)
N_CTL = 10
# work counters accumulated by the kernels
W_STEPS, W_SOLVES, W_ITERS, W_RESID, W_REBUILDS, W_VIOL, W_REJECTED, W_CROSSINGS, W_RESOLVES = range(9)
N_WORK = 9


@nb.njit(cache=True, inline="always")
def clip_target(t, sample_dt, frame_dt, t_end, eps_t):
    """The next time a step must land on: the next sample, frame or the end after ``t``."""
    k_s = np.floor(t / sample_dt + 1e-9)
    target = (k_s + 1) * sample_dt
    if abs(t - target) <= eps_t:
        target += sample_dt
    if frame_dt > 0.0:
        t_frame = (np.floor(t / frame_dt + 1e-9) + 1) * frame_dt
        if t_frame < target:
            target = t_frame
    if t_end < target:
        target = t_end
    return target


@nb.njit(cache=True, inline="always")
def on_sample_time(t, sample_dt, eps_t):
    k_s = np.floor(t / sample_dt + 1e-9)
    return abs(t - k_s * sample_dt) <= eps_t or abs(t - (k_s + 1) * sample_dt) <= eps_t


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


@nb.njit(cache=True, inline="always")
def displacement_bound(U, pos, rate, y0, vslide, t_gap, amin, ctl):
    """Next step from the last velocities: displacement, gap and strain bounds."""
    n = U.shape[0]
    vmax = vslide
    for i in range(n):
        ux = U[i, 0] - rate * (pos[i, 1] - y0)
        s2 = ux * ux + U[i, 1] * U[i, 1] + U[i, 2] * U[i, 2]
        if s2 > vmax * vmax:
            vmax = np.sqrt(s2)
    dtn = ctl[C_DT_MAX]
    if vmax > 0.0 and ctl[C_DISP] * amin / vmax < dtn:
        dtn = ctl[C_DISP] * amin / vmax
    if ctl[C_GAP] * t_gap < dtn:
        dtn = ctl[C_GAP] * t_gap
    if abs(rate) > 0.0 and ctl[C_STRAIN] / abs(rate) < dtn:
        dtn = ctl[C_STRAIN] / abs(rate)
    if dtn < ctl[C_DT_MIN]:
        dtn = ctl[C_DT_MIN]
    return dtn


@nb.njit(cache=True)
def radius_range(radius):
    amin = 1e300
    amax = 0.0
    for i in range(radius.shape[0]):
        if radius[i] > amax:
            amax = radius[i]
        if radius[i] < amin:
            amin = radius[i]
    return amin, amax


@nb.njit(cache=True)
def advance_heun(pos, U, unwrapped, radius, species, coef, prm, ctl, stokes_diag,
                 pair_i, pair_j, xi, fric, nonaffine, max_na, travel, strain_total,
                 lx, ly, lz, y0, phi, fp, t, dt_cur, dt_next, step, t_stop, max_steps,
                 sample_dt, frame_dt, t_end, reach, skin, initial, samples, work):
    """Advance from time ``t`` (velocities ``U`` (N, 6) solved there for a step ``dt_cur``)
    to ``t_stop`` or by ``max_steps`` steps, whichever comes first.

    With ``initial``, first solve at ``t`` itself (the start of a run): the velocities and
    the t = 0 sample. Every solve at a multiple of ``sample_dt`` writes a row of
    ``samples``. Returns ``(pair_i, pair_j, xi, fric, max_na, travel, strain_total, t,
    dt_cur, dt_next, step, n_samples)``; ``work`` accumulates the counters ``W_*``.
    """
    n = pos.shape[0]
    volume = lx * ly * lz
    amin, amax = radius_range(radius)
    rc_max = 2.0 * amax + reach
    P = pair_i.shape[0]
    geo, mode, ft_applied, ft_trial, xi_new, fric_new = pair_scratch(P)
    inv_blocks = np.zeros((n, 6, 6))
    b = np.zeros((n, 6))
    stress = np.zeros((6, 3, 3))
    stats = np.zeros(N_STATS)
    n_samples = 0
    rtol = ctl[C_RTOL]
    maxiter = int(ctl[C_MAXITER])
    eps_t = 1e-12 * sample_dt
    steps_here = 0
    heun = ctl[C_HEUN] != 0.0
    pos_p = np.empty((n, 3))
    U_n = np.empty((n, 6))
    U_move = np.empty((n, 3))
    solve_first = initial
    no_status = np.zeros(0, np.int8)  # the pairs interact within their cutoffs (not frozen)
    while True:
        if not solve_first:
            if t >= t_stop - eps_t or steps_here >= max_steps:
                break
            # ---- the step t -> t + dt_cur (velocities at t are in U)
            dt = dt_cur
            target = clip_target(t, sample_dt, frame_dt, t_end, eps_t)
            strain = strain_at(fp, t)
            t_new = t + dt
            strain_new = strain_at(fp, t_new)
            if heun:
                # solve again at the predicted positions x + U dt (time t + dt, the committed
                # end-of-step springs) and move with the mean velocity (second order)
                for i in range(n):
                    for c in range(3):
                        pos_p[i, c] = pos[i, c] + U[i, c] * dt
                    for c in range(6):
                        U_n[i, c] = U[i, c]
                rate_p = rate_at(fp, t_new)
                prepare_step(pos_p, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz,
                             wrap_offset(strain_new * ly, lx), dt, prm, geo, mode, ft_applied, no_status,
                             False, False)
                act = active_pairs(geo, pair_i, pair_j)
                right_hand_side(pos_p, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate_p, y0, stokes_diag, b,
                                no_status, False)
                block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks)
                it, res = pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter)
                work[W_SOLVES] += 1
                work[W_ITERS] += it
                if res > work[W_RESID]:
                    work[W_RESID] = res
                for i in range(n):
                    for c in range(3):
                        U_move[i, c] = 0.5 * (U_n[i, c] + U[i, c])
            else:
                for i in range(n):
                    for c in range(3):
                        U_move[i, c] = U[i, c]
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
            rate_new = rate_at(fp, t_new)
            # wrap with the new offset; the stored velocities (warm start) get the jump too
            wrap_positions(pos, U[:, :3], lx, ly, lz, wrap_offset(strain_new * ly, lx), rate_new * ly)
            t = t_new
            if abs(t - target) <= eps_t:
                t = target
            step += 1
            steps_here += 1
            work[W_STEPS] += 1
        solve_first = False
        # ---- the velocities at t, for the step that follows
        final = t >= t_end - eps_t
        strain = strain_at(fp, t)
        rate = rate_at(fp, t)
        delta = wrap_offset(strain * ly, lx)
        on_sample = on_sample_time(t, sample_dt, eps_t)
        if final:
            dt = ctl[C_DT_MIN]  # the end: a sample only, nothing moves or is committed
        else:
            dt = dt_next if dt_next > ctl[C_DT_MIN] else ctl[C_DT_MIN]
            target = clip_target(t, sample_dt, frame_dt, t_end, eps_t)
            if t + dt >= target - eps_t:
                dt = target - t
        dt_cur = dt
        if list_is_stale(max_na, travel, rc_max, skin):
            new_i, new_j = build_pairs(pos, radius, lx, ly, lz, delta, reach + skin)
            xi, fric = transfer_history(pair_i, pair_j, xi, fric, new_i, new_j)
            pair_i = new_i
            pair_j = new_j
            P = pair_i.shape[0]
            geo, mode, ft_applied, ft_trial, xi_new, fric_new = pair_scratch(P)
            nonaffine[:, :] = 0.0
            max_na = 0.0
            travel = 0.0
            work[W_REBUILDS] += 1
        prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                     geo, mode, ft_applied, no_status, False, False)
        act = active_pairs(geo, pair_i, pair_j)
        vslide = 0.0
        t_gap = 1e300
        for attempt in range(3):
            right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate, y0, stokes_diag, b,
                            no_status, False)
            block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks)
            it, res = pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter)
            work[W_SOLVES] += 1
            work[W_ITERS] += it
            if res > work[W_RESID]:
                work[W_RESID] = res
            stress[:, :, :] = 0.0
            viol, vslide, t_gap = finish_step(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly,
                                              rate, dt, on_sample, stress, stats, xi_new, fric_new, ft_trial)
            if viol == 0 or attempt == 2:
                break
            work[W_VIOL] += 1
            coulomb_switch(mode, geo, ft_applied, ft_trial)
        if on_sample:
            sample_row(samples[n_samples], step, t, strain, strain_total, rate, stress, stats, volume, phi)
            n_samples += 1
        if final:
            continue
        for p in range(pair_i.shape[0]):
            xi[p, 0] = xi_new[p, 0]
            xi[p, 1] = xi_new[p, 1]
            xi[p, 2] = xi_new[p, 2]
            fric[p] = fric_new[p]
        dt_next = displacement_bound(U, pos, rate, y0, vslide, t_gap, amin, ctl)
    return pair_i, pair_j, xi, fric, max_na, travel, strain_total, t, dt_cur, dt_next, step, n_samples
