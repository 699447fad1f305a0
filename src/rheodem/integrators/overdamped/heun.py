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

Segments (:mod:`rheodem.protocol.schedule`): samples, frames and the end are counted on the current
segment's clock from its start ``c0`` (``seg``), time or -- for a strain-limited segment under
imposed stress -- the accumulated strain; the end of a segment gets a sample-only solve as the
end of the run does, the next segment starts with an ``initial`` solve.

Imposed shear stress (flow code ``STRESS``, Euler steps here; ``heun_events`` does the same
at both of its stages, :mod:`.events`; LF_DEM's method): at fixed
configuration and step the right-hand side is affine in the rate, b(rate) = rate b_h + b_f
(b_f = right_hand_side at rate 0: springs, friction, repulsion, attraction; b_h = the
undisturbed-flow drag and the Lees–Edwards image terms of unit rate), and so are the
velocities, U = U_0 + rate U_h with U_0 = R^-1 b_f and U_h = R^-1 b_h (two solves, each
warm-started from its value at the previous step), and the stresses of
:func:`..assembly.finish_step` with the Stokes part rate (1 + 2.5 phi):
Sigma_xy(rate) = S_0 + rate (S_1 - S_0 + 1 + 2.5 phi) with S_0 = Sigma_xy(U_0, 0) and
S_1 = Sigma_xy(U_0 + U_h, 1) (particle parts). The rate that gives the target sigma is
rate = (sigma - S_0) / (S_1 - S_0 + 1 + 2.5 phi), then U = U_0 + rate U_h: the stress of
that solve is sigma to round-off. The strain is integrated (gamma += rate dt, the
Lees–Edwards offset follows it). On a strain clock a step cannot be chosen in time before
the rate is known (the implicit springs need the step): when the solved rate makes the
step reach the next sample strain, the step is solved again at dt = (strain to go) / |rate|
until the step and the rate agree to ``LAND_TOL`` (secant iterations; the step then moves
by exactly the strain to go, with springs implicit over a dt within LAND_TOL of it).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.model.box import lab_image, wrap_offset, wrap_positions, wrap_positions_shifts
from rheodem.protocol.flow import F_AMP, F_CODE, STRESS, rate_at, strain_at
from rheodem.model.forces.pairs import N_STATS
from rheodem.integrators.overdamped.assembly import (finish_or_switch, finish_step, pair_scratch, prepare_step,
                                                     right_hand_side)
from rheodem.integrators.overdamped.control import (C_DISP, C_DT_MAX, C_DT_MIN, C_GAP, C_HEUN, C_MAXITER, C_RTOL, C_THREADS,
                                                    C_STRAIN, SEG_C0, SEG_CLOCK, SEG_END_SAMPLE, W_LAND_MISMATCH,
                                                    W_LAND_SOLVES, W_LANDINGS, W_REBUILDS, W_STEPS,
                                                    clip_target_from, count_solve, landing_tolerance, on_sample_from,
                                                    radius_range)
from rheodem.integrators.overdamped.imposed_stress import stress_controlled_solve
from rheodem.integrators.overdamped.solver import active_pairs, block_preconditioner, pcg
from rheodem.integrators.samples import sample_row
from rheodem.integrators.overdamped.activity import record_interactions, transfer_seen
from rheodem.model.neighbors import build_pairs, list_is_stale, transfer_history

#: Landing on a sample strain: largest relative difference between the step the solve used
#: and the step that reaches the strain (a few times the CG tolerance, see LAND_TOL_CG).
LAND_TOL = 1e-8
LAND_TOL_CG = 10.0
LAND_MAX_ITER = 8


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
def advance_heun(pos, U, unwrapped, radius, species, coef, prm, ctl, stokes_diag,
                 pair_i, pair_j, xi, fric, nonaffine, max_na, travel, strain_total,
                 lx, ly, lz, y0, phi, fp, t, dt_cur, dt_next, step, t_stop, max_steps,
                 sample_dt, frame_dt, t_end, reach, skin, initial, samples, work,
                 seg, strain, rate, U0, Uh, irec, seen_pair, seen_part):
    """Advance from time ``t`` (velocities ``U`` (N, 6) solved there for a step ``dt_cur``)
    to ``t_stop`` or by ``max_steps`` steps, whichever comes first.

    With ``initial``, first solve at ``t`` itself (the start of a run or segment): the
    velocities and the first sample. Every solve at a multiple of ``sample_dt`` (from the
    segment's start) writes a row of ``samples``. ``t_stop``, ``sample_dt``, ``frame_dt`` and
    ``t_end`` (the segment's end) are in units of the segment's clock (``seg``: time, or the
    accumulated strain). ``strain``, ``rate``: the Lees–Edwards strain and the rate at ``t``
    (used under imposed stress, where they are state; else functions of time); ``U0``,
    ``Uh``: the two velocity parts of the imposed-stress solve (warm starts; empty
    otherwise); ``irec``, ``seen_pair``, ``seen_part``: the interaction record of
    :mod:`.activity`. Returns ``(pair_i, pair_j, xi, fric, max_na, travel, strain_total, t,
    dt_cur, dt_next, step, n_samples, strain, rate, seen_pair)``; ``work`` accumulates the
    counters ``W_*``.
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
    threads = int(ctl[C_THREADS])
    eps_t = landing_tolerance(sample_dt, t, t_stop, t_end)
    steps_here = 0
    heun = ctl[C_HEUN] != 0.0
    pos_p = np.empty((n, 3))
    U_n = np.empty((n, 6))
    U_move = np.empty((n, 3))
    solve_first = initial
    no_status = np.zeros(0, np.int8)  # the pairs interact within their cutoffs (not frozen)
    # segment clock and imposed stress
    strain_clock = seg[SEG_CLOCK] != 0.0
    c0 = seg[SEG_C0]
    end_sample = seg[SEG_END_SAMPLE] != 0.0
    stressed = fp[F_CODE] == STRESS
    sigma = fp[F_AMP]
    if stressed:
        heun = False  # stress control moves with Euler steps here (the configuration refuses heun)
        b0 = np.zeros((n, 6))
        aux_stress = np.zeros((6, 3, 3))
        aux_stats = np.zeros(N_STATS)
        aux_xi, aux_fric, aux_ft = np.zeros((P, 3)), np.zeros(P, np.int8), np.zeros((P, 3))
        shift = np.zeros(n)
    else:
        b0 = np.zeros((0, 6))
        aux_stress = np.zeros((6, 3, 3))
        aux_stats = np.zeros(N_STATS)
        aux_xi, aux_fric, aux_ft = np.zeros((0, 3)), np.zeros(0, np.int8), np.zeros((0, 3))
        shift = np.zeros(0)
    land_tol = LAND_TOL if LAND_TOL > LAND_TOL_CG * rtol else LAND_TOL_CG * rtol
    while True:
        if not solve_first:
            clock = strain_total if strain_clock else t
            if clock >= t_stop - eps_t or steps_here >= max_steps:
                break
            # ---- the step t -> t + dt_cur (velocities at t are in U)
            dt = dt_cur
            target = clip_target_from(clock, c0, sample_dt, frame_dt, t_end, eps_t)
            if stressed:
                strain_new = strain + rate * dt
            else:
                strain = strain_at(fp, t)
                strain_new = strain_at(fp, t + dt)
            t_new = t + dt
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
                             False, False, threads)
                act = active_pairs(geo, pair_i, pair_j)
                right_hand_side(pos_p, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate_p, y0, stokes_diag, b,
                                no_status, False, threads)
                block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks, threads)
                it, res = pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter, threads)
                count_solve(work, it, res)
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
                unwrapped[i, 0] += lab_image(unwrapped[i, 1], yi, ly) * ly * dgamma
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
            if stressed:
                # wrap with the new offset; U, U_h (unit rate) and U_0 (no affine part) get their jumps
                strain = strain_new
                wrap_positions_shifts(pos, lx, ly, lz, wrap_offset(strain_new * ly, lx), shift)
                for i in range(n):
                    if shift[i] != 0.0:
                        U[i, 0] -= shift[i] * rate * ly
                        Uh[i, 0] -= shift[i] * ly
            else:
                rate_new = rate_at(fp, t_new)
                # wrap with the new offset; the stored velocities (warm start) get the jump too
                wrap_positions(pos, U[:, :3], lx, ly, lz, wrap_offset(strain_new * ly, lx), rate_new * ly)
            t = t_new
            if strain_clock:
                if abs(strain_total - target) <= eps_t:
                    strain_total = target
            elif abs(t - target) <= eps_t:
                t = target
            step += 1
            steps_here += 1
            work[W_STEPS] += 1
        solve_first = False
        # ---- the velocities at t, for the step that follows
        clock = strain_total if strain_clock else t
        final = clock >= t_end - eps_t
        if not stressed:
            strain = strain_at(fp, t)
            rate = rate_at(fp, t)
        delta = wrap_offset(strain * ly, lx)
        on_sample = on_sample_from(clock, c0, sample_dt, eps_t) or (final and end_sample)
        target = clock
        if final:
            dt = ctl[C_DT_MIN]  # the end: a sample only, nothing moves or is committed
            dt_bound = dt
        else:
            dt = dt_next if dt_next > ctl[C_DT_MIN] else ctl[C_DT_MIN]
            dt_bound = dt  # the step control's bound, before any clipping to the schedule
            target = clip_target_from(clock, c0, sample_dt, frame_dt, t_end, eps_t)
            if strain_clock:  # a first guess from the last rate; the solve below lands the step
                if abs(rate) > 0.0 and dt * abs(rate) >= target - clock:
                    dt = (target - clock) / abs(rate)
            elif t + dt >= target - eps_t:
                dt = target - t
        dt_cur = dt
        if list_is_stale(max_na, travel, rc_max, skin):
            new_i, new_j = build_pairs(pos, radius, lx, ly, lz, delta, reach + skin, threads)
            xi, fric = transfer_history(pair_i, pair_j, xi, fric, new_i, new_j)
            seen_pair = transfer_seen(pair_i, pair_j, seen_pair, new_i, new_j, irec)
            pair_i = new_i
            pair_j = new_j
            P = pair_i.shape[0]
            geo, mode, ft_applied, ft_trial, xi_new, fric_new = pair_scratch(P)
            if stressed:
                aux_xi, aux_fric, aux_ft = np.zeros((P, 3)), np.zeros(P, np.int8), np.zeros((P, 3))
            nonaffine[:, :] = 0.0
            max_na = 0.0
            travel = 0.0
            work[W_REBUILDS] += 1
        if stressed:
            rate, vslide, t_gap = stress_controlled_solve(
                pos, radius, species, coef, prm, stokes_diag, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, y0,
                phi, sigma, geo, mode, ft_applied, ft_trial, xi_new, fric_new, b, b0, inv_blocks, U, U0, Uh,
                stress, stats, aux_stress, aux_stats, aux_xi, aux_fric, aux_ft, on_sample, rtol, maxiter, work, threads)
            if strain_clock and not final and abs(rate) * dt_bound >= (target - clock) * (1.0 - land_tol):
                # the next sample strain is within the step control's bound at the solved rate
                # (also when the rate fell below the guess's: else the clock would creep up on
                # the sample strain geometrically): solve again until the step that lands there
                # and the step of the solve agree (secant on g(dt) = dt - togo / |rate(dt)|)
                togo = target - clock
                work[W_LANDINGS] += 1
                dt_a = dt
                g_a = dt - togo / abs(rate) if rate != 0.0 else dt
                dt_b = togo / abs(rate) if rate != 0.0 else dt
                for _ in range(LAND_MAX_ITER):
                    if abs(dt_b - dt) <= land_tol * dt:
                        break
                    dt = dt_b
                    rate, vslide, t_gap = stress_controlled_solve(
                        pos, radius, species, coef, prm, stokes_diag, pair_i, pair_j, xi, fric, lx, ly, lz, delta,
                        dt, y0, phi, sigma, geo, mode, ft_applied, ft_trial, xi_new, fric_new, b, b0, inv_blocks,
                        U, U0, Uh, stress, stats, aux_stress, aux_stats, aux_xi, aux_fric, aux_ft, on_sample,
                        rtol, maxiter, work, threads)
                    work[W_LAND_SOLVES] += 1
                    if rate == 0.0:
                        break
                    g_b = dt - togo / abs(rate)
                    nxt = togo / abs(rate)
                    if g_b != g_a:
                        sec = dt - g_b * (dt - dt_a) / (g_b - g_a)
                        if sec > 0.0 and abs(sec - nxt) < abs(dt - nxt) + abs(dt - dt_a):
                            nxt = sec
                    dt_a, g_a = dt, g_b
                    dt_b = nxt
                if rate != 0.0:
                    dt_land = togo / abs(rate)
                    mis = abs(dt_land - dt) / dt
                    if mis > work[W_LAND_MISMATCH]:
                        work[W_LAND_MISMATCH] = mis
                    dt_cur = dt_land
                else:
                    dt_cur = dt
            else:
                dt_cur = dt
        else:
            prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                         geo, mode, ft_applied, no_status, False, False, threads)
            act = active_pairs(geo, pair_i, pair_j)
            vslide = 0.0
            t_gap = 1e300
            for attempt in range(3):
                right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate, y0, stokes_diag, b,
                                no_status, False, threads)
                block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks, threads)
                it, res = pcg(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter, threads)
                count_solve(work, it, res)
                stands, vslide, t_gap = finish_or_switch(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm,
                                                         ly, rate, dt, on_sample, stress, stats, xi_new, fric_new,
                                                         ft_trial, attempt, work)
                if stands:
                    break
        record_interactions(geo, pair_i, pair_j, seen_pair, seen_part, irec)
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
    return (pair_i, pair_j, xi, fric, max_na, travel, strain_total, t, dt_cur, dt_next, step, n_samples,
            strain, rate, seen_pair)
