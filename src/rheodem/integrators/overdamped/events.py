"""Heun with the interacting pairs held over each step and the cutoff crossings corrected
(``scheme = "heun_events"``), under local error control.

Why: lubrication switches on at ``h = h_out`` (from nothing to ``X_A(h_out)``: a pair's
relative normal velocity changes by a factor of about four) and repulsion and attraction
at their cutoffs, hundreds of times per cycle in a sheared suspension. A time stepper that
evaluates each stage with the pairs inside the cutoff at that stage integrates these
jumps to first order only, whatever its order elsewhere: per-cycle viscosities then
converge erratically and slowly with the step (measured in the closing note of the
issue). Here the right-hand side is made smooth within each step and the jumps are
put where they belong:

1. the step ``t -> t + h`` starts from the velocities ``k1`` solved at ``x`` with the pairs
   inside their cutoffs there (the flags ``status``) and the contact modes of that solve;
2. predictor ``x* = x + h k1``; ``k2`` is solved at ``(x*, t + h)`` with the same pairs
   interacting (formulas continued past the cutoff for pairs that left it, none for pairs
   that entered) and the same contact modes: a smooth right-hand side, so
3. ``x_new = x + h (k1 + k2) / 2`` is second order, and ``e = h/2 |w2 - w1|`` (non-affine
   velocities ``w``: the embedded Euler estimate) measures its local error; a step with
   ``e > error_tolerance`` is rejected and retried shorter;
4. at ``x_new`` the pairs whose flags changed crossed a cutoff at a fraction ``theta`` of
   the step (linear interpolation of the gap); the velocities ``U`` at ``(x_new, t + h)``
   are solved with the new flags (they are the next step's ``k1``), and the crossing is
   corrected: ``x_new += h (1 - theta) (U - k2)``, the part of the step the new interaction
   should have acted. ``U - k2`` is the velocity change the crossings cause (plus an
   O(h^2) part); its response is local, so superposing the pairs' responses with
   per-particle weights (``1 - theta`` of the particle's own crossings, else of its
   crossing neighbours, else the mean) is exact for isolated crossings;
5. a pair that crossed in the step before may be sliding along the cutoff (a repulsion
   that vanishes there pushes it out, the flow pushes it back in: it toggles every step);
   for one step it follows its gap at every stage, as in plain Heun, is not corrected, and
   its particles are left out of the error estimate (the jump of their velocities is not a
   truncation error any step size would resolve).

Contacts: normal springs act through their force (explicit; no ``k_n dt`` resistance),
stable for ``dt < ~ X_A(h_in)/k_n`` and watched by the error estimate; sticking tangential
springs stay implicit (``k_t dt``, they are far stiffer), with the modes of the step's start
held in the predictor stage; at the start of a step a sticking contact beyond the Coulomb
bound slides and the solve is repeated (as in ``heun``); the stretch is advanced with the
mean slip of the two stages and capped at the bound. The next step is
``h (0.9 / sqrt(err))`` bounded by ``max_strain_step / |gamma_dot|``, ``gap_fraction`` of the
closing time of the nearest approaching gap and the sample spacing, clipped so that
samples, frames and the end land exactly on their times. The block-Jacobi factors are
reused for :data:`REFACTOR_EVERY` steps.

Imposed shear stress (flow code ``STRESS``; LF_DEM's decomposition, :mod:`.heun`'s docstring
has the algebra): each stage solves U = U_0 + rate U_h with the stage's pairs and modes
(:func:`..imposed_stress.split_rate_solve`: the velocities at a guessed rate, the last one,
and the unit-rate part U_h, whose solve is looser as it enters only times the rate's change
from the guess) and takes the rate at which that stage's Sigma_xy is the target. The rate is
state: the predictor's Lees–Edwards strain is ``gamma + h rate1``, the step's
``gamma + h (rate1 + rate2) / 2`` (second order) and the offset follows it. The error estimate
adds the strain's, ``h/2 |rate2 - rate1|`` times the separation ``2 a_max`` of two touching
particles. Crossings: the correction acts on the non-affine velocities, and the rate's jump
on the strain with the mean weight of the crossings (an affine displacement, the offset with
it; the segment clock takes it at the next step). Segments (:mod:`rheodem.protocol.schedule`)
as in :mod:`.heun`: samples, frames and the end on the segment's clock from its start; on a
strain clock (a strain-limited stress segment) a step whose bound reaches the next sample
strain at the start's rate is taken as ``h = (strain to go) / |rate1|`` for the stages and
moved by ``h' = 2 (strain to go) / |rate1 + rate2|``, so that it lands exactly; the stages'
springs were implicit over h (and the start's over the step the last rate gave), within a
relative O(h) of h', which keeps the step second order (the difference enters once per sample
strain, not per step; ``max_landing_step_mismatch`` reports the largest).

Oscillatory shear: the affine part of a step's displacement is the flow's exact strain increment
times the mean of the start's and the predictor's y (Heun's trapezoid of the two stages' rates
drifts from the box's strain by O(h^3) per step where steps are not uniform, which the error
estimate, on non-affine velocities, does not see). Dense output (``ctl[C_LAND] > 0``,
``[output] sample_times = "interpolated"``): steps land only on cycle starts (steady shear: units
of strain), frames and the end; every solve computes its stress, and the sample rows between
two solves are interpolated with the exact integrals of each row's interval
(:func:`rheodem.integrators.samples.dense_samples`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.model.box import lab_image, wrap_offset, wrap_positions_shifts
from rheodem.protocol.flow import F_AMP, F_CODE, OSCILLATORY, STRESS, rate_at, strain_at
from rheodem.model.forces.pairs import N_STATS, P_H_IN
from rheodem.integrators.overdamped.activity import record_interactions, transfer_seen
from rheodem.integrators.overdamped.assembly import (MODE_SLIDE, MODE_STICK, S_FREE, finish_or_switch, finish_step,
                                                     pair_scratch, pair_status, prepare_step, right_hand_side)
from rheodem.integrators.overdamped.crossings import (crossing_weights, find_crossings, gap_error, list_gaps,
                                                      nonaffine_error)
from rheodem.integrators.overdamped.control import (C_DT_MAX, C_DT_MIN, C_GAP, C_GAPTOL, C_LAND, C_MAXITER,
                                                    C_RTOL, C_STRAIN, C_THREADS, C_TOL, SEG_C0, SEG_CLOCK,
                                                    SEG_END_SAMPLE,
                                                    W_CROSSINGS, W_LAND_MISMATCH, W_LANDINGS, W_REBUILDS,
                                                    W_REJECTED, W_STEPS, clip_target_from, count_solve,
                                                    landing_tolerance,
                                                    on_sample_from, radius_range)
from rheodem.integrators.overdamped.heun import LAND_TOL, LAND_TOL_CG
from rheodem.integrators.overdamped.imposed_stress import split_rate_solve
from rheodem.integrators.overdamped.solver import active_pairs, factor_blocks, pcg_factored
from rheodem.integrators.samples import N_DENSE_STATE, close_dense_row, dense_samples, sample_row, store_dense
from rheodem.model.neighbors import build_pairs, list_is_stale, transfer_history

# step-size controller: safety factor, largest growth and shrink per step
SAFETY, GROW_MAX, SHRINK_MIN = 0.9, 2.0, 0.2
# the block-Jacobi factors are refreshed every this many steps (and after a list build): they
# change little from step to step, and stale ones cost ~2 % more CG iterations against ~10 %
# of the step (measured: 1, 4, 8, 16 -> 3.92, 3.95, 4.01, 4.13 iterations per solve)
REFACTOR_EVERY = 8


@nb.njit(cache=True)
def _has_friction(mode):
    for p in range(mode.shape[0]):
        if mode[p] == MODE_STICK or mode[p] == MODE_SLIDE:
            return True
    return False


@nb.njit(cache=True)
def _solve_start(pos, U, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm, geo,
                 mode, ft_applied, ft_trial, status, rate, y0, stokes_diag, b, inv_blocks, rtol, maxiter, want_stress,
                 stress, stats, xi1, fric1, work, cg_work, refactor, threads=1):
    """The velocities at a step's start with the pairs inside their cutoffs: sticking
    contacts whose implicit force exceeds the Coulomb bound switch to sliding at it and the
    solve is repeated (at most twice), as in the Heun scheme. Without ``refactor`` the first
    solve keeps the preconditioner in ``inv_blocks`` (the previous stage's, a configuration
    a step's error away: still SPD, and CG converges just as well). Returns the step bounds of
    :func:`..assembly.finish_step` (max sliding speed, closing time of the nearest gap)."""
    prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                 geo, mode, ft_applied, status, False, True, threads)
    act = active_pairs(geo, pair_i, pair_j)
    vslide = 0.0
    t_gap = 1e300
    for attempt in range(3):
        right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate, y0, stokes_diag, b,
                        status, False, threads)
        if refactor or attempt > 0:
            factor_blocks(geo, act, stokes_diag, inv_blocks, threads)
        it, res = pcg_factored(U, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter, cg_work[0], cg_work[1],
                               cg_work[2], cg_work[3], threads)
        count_solve(work, it, res)
        stands, vslide, t_gap = finish_or_switch(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate,
                                                 dt, want_stress, stress, stats, xi1, fric1, ft_trial, attempt, work)
        if stands:
            break
    return vslide, t_gap


@nb.njit(cache=True)
def _stress_start(pos, U, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm, geo,
                  mode, ft_applied, ft_trial, status, y0, phi, sigma, rate_guess, stokes_diag, b, b0, inv_blocks,
                  U0, Uh, U1,
                  rtol, maxiter, want_stress, stress, stats, xi1, fric1, aux_stress, aux_stats, aux_xi, aux_fric,
                  aux_ft, work, cg_work, refactor, threads=1):
    """:func:`_solve_start` under imposed stress: the two solves of
    :func:`..imposed_stress.split_rate_solve` (pairs inside their cutoffs at ``pos``) and the
    rate that gives ``sigma`` (``rate_guess``: the last rate, for the solve at a guessed rate);
    the Coulomb switches and repeats as there. Returns (rate, max sliding speed, closing time
    of the nearest gap)."""
    prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                 geo, mode, ft_applied, status, False, True, threads)
    act = active_pairs(geo, pair_i, pair_j)
    volume = lx * ly * lz
    rate = 0.0
    vslide = 0.0
    t_gap = 1e300
    for attempt in range(3):
        if refactor or attempt > 0:
            factor_blocks(geo, act, stokes_diag, inv_blocks, threads)
        rate = split_rate_solve(pos, radius, pair_i, pair_j, geo, act, ft_applied, mode, xi, prm, ly, volume, y0,
                                phi, sigma, dt, stokes_diag, status, False, rate_guess, b, b0, inv_blocks, U0, Uh, U,
                                U1,
                                cg_work, aux_stress, aux_stats, aux_xi, aux_fric, aux_ft, rtol, maxiter, work,
                                threads)
        stands, vslide, t_gap = finish_or_switch(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate,
                                                 dt, want_stress, stress, stats, xi1, fric1, ft_trial, attempt, work)
        if stands:
            break
    return rate, vslide, t_gap


@nb.njit(cache=True, inline="always")
def _strain_clock_step(bound, rate, togo, land_tol):
    """A step on a strain clock from the step control's ``bound`` and the rate at the step's
    start: (step, lands on the target) -- the step reaching the strain ``togo`` when the bound
    does, half of it when the bound reaches more than half (two even steps rather than a long
    one and a sliver), else the bound."""
    r = abs(rate)
    if r > 0.0 and r * bound >= togo * (1.0 - land_tol):
        return togo / r, True
    if r > 0.0 and 2.0 * r * bound > togo:
        return 0.5 * togo / r, False
    return bound, False


@nb.njit(cache=True)
def advance_events(pos, U, unwrapped, radius, species, coef, prm, ctl, stokes_diag,
                   pair_i, pair_j, xi, fric, nonaffine, max_na, travel, strain_total,
                   lx, ly, lz, y0, phi, fp, t, dt_cur, dt_next, step, t_stop, max_steps,
                   sample_dt, frame_dt, t_end, reach, skin, initial, samples, work,
                   seg, strain, rate, U0, Uh,
                   status, h0, mode1, xi1, fric1, U_prev, K2_prev, t_prev, factors, factor_age,
                   Uh_prev, Uh2_prev, carry, dense, irec, seen_pair, seen_part):
    """Advance from ``t`` (velocities ``U`` solved there, for a step ``dt_cur``) to ``t_stop``
    or by ``max_steps`` steps; the arguments are those of
    :func:`rheodem.integrators.overdamped.heun.advance_heun` (the segment vector ``seg``, the
    state ``strain`` and ``rate`` and the imposed-stress parts ``U0``, ``Uh``) plus the
    scheme's own: per-pair ``status`` (interaction flags of the solve at ``t``), ``h0`` (gaps
    there), ``mode1``, ``xi1``, ``fric1`` (contact modes and history of that solve), ``U_prev``
    and ``K2_prev`` (the disturbance velocities of the previous step's two stages, for the warm
    start; under imposed stress its U_0 parts, and ``Uh_prev``, ``Uh2_prev`` its U_h parts),
    ``t_prev`` (its time, a 1-array), ``carry`` (a 2-array: the step the implicit springs of
    the solve at ``t`` used, and under imposed stress the crossing correction of the strain
    not yet on the segment clock), the dense-output state ``dense`` (layout
    :data:`rheodem.integrators.samples.DN_*`; used when ``ctl[C_LAND] > 0``: steps land only on
    that grid, frames and the end, and the sample rows between two solves are interpolated,
    :func:`rheodem.integrators.samples.dense_samples`) and the interaction record of
    :mod:`.activity` (``irec``, ``seen_pair``, ``seen_part``). ``t_stop``, ``sample_dt``,
    ``frame_dt``, ``t_end`` are on the segment's clock. Returns those of ``advance_heun`` (``strain`` and ``rate`` after
    ``n_samples``) plus the per-pair arrays and ``seen_pair``."""
    n = pos.shape[0]
    volume = lx * ly * lz
    amin, amax = radius_range(radius)
    rc_max = 2.0 * amax + reach
    P = pair_i.shape[0]
    geo, mode, ft_applied, ft_trial, xi2, fric2 = pair_scratch(P)
    inv_blocks = factors  # kept between calls (and in the checkpoint): results do not depend on chunking
    cg_work = np.zeros((4, n, 6))
    b = np.zeros((n, 6))
    stress = np.zeros((6, 3, 3))
    stats = np.zeros(N_STATS)
    n_samples = 0
    rtol = ctl[C_RTOL]
    maxiter = int(ctl[C_MAXITER])
    tol = ctl[C_TOL]
    threads = int(ctl[C_THREADS])
    eps_t = landing_tolerance(sample_dt, t, t_stop, t_end)
    steps_here = 0
    pos_p = np.empty((n, 3))
    pos_p_y = np.empty(n)
    k2 = np.empty((n, 6))
    shift = np.zeros(n)
    weight_sum = np.zeros(n)
    weight_cnt = np.zeros(n)
    weight = np.zeros(n)
    toggled = np.zeros(P, np.int8)
    free_part = np.zeros(n, np.bool_)
    h_last = 0.0
    n_cross = 0
    mean_w = 0.0
    solve_first = initial
    # segment clock and imposed stress (rate and strain are state; else functions of time)
    strain_clock = seg[SEG_CLOCK] != 0.0
    c0 = seg[SEG_C0]
    end_sample = seg[SEG_END_SAMPLE] != 0.0
    stressed = fp[F_CODE] == STRESS
    sigma = fp[F_AMP]
    m = n if stressed else 0
    mp = P if stressed else 0
    b0 = np.zeros((m, 6))
    U1 = np.zeros((m, 6))
    U0_2 = np.zeros((m, 6))
    Uh_2 = np.zeros((m, 6))
    aux_stress = np.zeros((6, 3, 3))
    aux_stats = np.zeros(N_STATS)
    aux_xi, aux_fric, aux_ft = np.zeros((mp, 3)), np.zeros(mp, np.int8), np.zeros((mp, 3))
    land_tol = LAND_TOL if LAND_TOL > LAND_TOL_CG * rtol else LAND_TOL_CG * rtol
    # dense output: steps land on the coarser grid (cycle starts, units of strain) only
    dense_mode = ctl[C_LAND] > 0.0
    land_dt = ctl[C_LAND] if dense_mode else sample_dt
    scratch = np.zeros((6, 3, 3))
    if not stressed:
        strain = strain_at(fp, t)
        rate = rate_at(fp, t)
    rate_last = rate
    # oscillatory rate control: the affine displacement of a step from the exact strain increment
    exact_affine = fp[F_CODE] == OSCILLATORY
    while True:
        if not solve_first:
            clock = strain_total if strain_clock else t
            if clock >= t_stop - eps_t or steps_here >= max_steps:
                break
            target = clip_target_from(clock, c0, land_dt, frame_dt, t_end, eps_t)
            if not stressed:
                strain = strain_at(fp, t)
                rate = rate_at(fp, t)
            friction_here = _has_friction(mode1)
            free_part[:] = False
            for p in range(P):
                if (status[p] & S_FREE) != 0:
                    free_part[pair_i[p]] = True
                    free_part[pair_j[p]] = True
            landing = False
            togo = target - clock
            while True:
                h = dt_cur
                if strain_clock:
                    h, landing = _strain_clock_step(dt_cur, rate, togo, land_tol)
                t_new = t + h
                if not strain_clock and abs(t_new - target) <= eps_t:
                    t_new = target
                if stressed:  # the predictor's strain: Euler with the rate at the start
                    strain_new = strain + rate * h
                    rate_new = rate
                else:
                    strain_new = strain_at(fp, t_new)
                    rate_new = rate_at(fp, t_new)
                # ---- stage 2 at the predicted positions, the pairs and modes of stage 1
                for i in range(n):
                    for c in range(3):
                        pos_p[i, c] = pos[i, c] + U[i, c] * h
                # warm start: the undisturbed flow at (x*, t + h) plus the disturbance velocity
                # of k1 advanced with the rate of change of the previous step's two stages
                # (same interacting pairs there, so no crossing jump is extrapolated)
                f = h / (t - t_prev[0]) if t_prev[0] < t else 0.0
                if stressed:  # the same for the two parts (U_h: unit rate; U_0: no affine part)
                    for i in range(n):
                        for c in range(6):
                            U0_2[i, c] = U0[i, c] + f * (K2_prev[i, c] - U_prev[i, c])
                            Uh_2[i, c] = Uh[i, c] + f * (Uh2_prev[i, c] - Uh_prev[i, c])
                        Uh_2[i, 0] += pos_p[i, 1] - pos[i, 1]
                else:
                    for i in range(n):
                        for c in range(6):
                            k2[i, c] = U[i, c] + f * (K2_prev[i, c] - U_prev[i, c])
                        k2[i, 0] += rate_new * (pos_p[i, 1] - y0) - rate * (pos[i, 1] - y0)
                        k2[i, 5] += -0.5 * (rate_new - rate)
                for p in range(P):
                    mode[p] = mode1[p]
                prepare_step(pos_p, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz,
                             wrap_offset(strain_new * ly, lx), h, prm, geo, mode, ft_applied, status, True, True,
                             threads)
                act = active_pairs(geo, pair_i, pair_j)
                if stressed:
                    if factor_age[0] >= REFACTOR_EVERY:
                        factor_blocks(geo, act, stokes_diag, inv_blocks, threads)
                        factor_age[0] = 0
                    # the rate at stage 2 that gives sigma with the stage's pairs and modes
                    rate_new = split_rate_solve(pos_p, radius, pair_i, pair_j, geo, act, ft_applied, mode, xi, prm,
                                                ly, volume, y0, phi, sigma, h, stokes_diag, status, True, rate, b, b0,
                                                inv_blocks, U0_2, Uh_2, k2, U1, cg_work, aux_stress, aux_stats,
                                                aux_xi, aux_fric, aux_ft, rtol, maxiter, work, threads)
                else:
                    right_hand_side(pos_p, radius, pair_i, pair_j, geo, ft_applied, prm, ly, rate_new, y0,
                                    stokes_diag, b, status, True, threads)
                    if factor_age[0] >= REFACTOR_EVERY:
                        factor_blocks(geo, act, stokes_diag, inv_blocks, threads)
                        factor_age[0] = 0
                    it, res = pcg_factored(k2, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter, cg_work[0],
                                           cg_work[1], cg_work[2], cg_work[3], threads)
                    count_solve(work, it, res)
                err = nonaffine_error(U, k2, pos, pos_p, rate, rate_new, y0, h, free_part) / tol
                if stressed:
                    # the strain's estimate h/2 |rate2 - rate1| as the relative displacement of
                    # two touching particles (their separation 2 a_max)
                    er = h * abs(rate_new - rate) * amax / tol
                    if er > err:
                        err = er
                if ctl[C_GAPTOL] < 1e300:
                    eg = gap_error(U, k2, pos, pos_p, rate, rate_new, y0, h, geo, pair_i, pair_j, prm[P_H_IN],
                                    ctl[C_GAPTOL], status)
                    if eg > err:
                        err = eg
                if err <= 1.0 or h <= ctl[C_DT_MIN] * 1.000001:
                    break
                # reject: shorter step; the start velocities depend on the step only through
                # the implicit sticking springs, so they are solved again only with friction
                work[W_REJECTED] += 1
                fac = SAFETY / np.sqrt(err)
                dt_cur = h * (fac if fac > SHRINK_MIN else SHRINK_MIN)
                if dt_cur < ctl[C_DT_MIN]:
                    dt_cur = ctl[C_DT_MIN]
                if friction_here:
                    dt_s = dt_cur
                    if strain_clock:
                        dt_s, lands_s = _strain_clock_step(dt_cur, rate, togo, land_tol)
                    carry[0] = dt_s
                    if stressed:
                        rate, vs_s, tg_s = _stress_start(
                            pos, U, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz,
                            wrap_offset(strain * ly, lx), dt_s, prm, geo, mode1, ft_applied, ft_trial, status, y0,
                            phi, sigma, rate, stokes_diag, b, b0, inv_blocks, U0, Uh, U1, rtol, maxiter, False, stress,
                            stats, xi1, fric1, aux_stress, aux_stats, aux_xi, aux_fric, aux_ft, work, cg_work, True,
                            threads)
                    else:
                        _solve_start(pos, U, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz,
                                     wrap_offset(strain * ly, lx), dt_s, prm, geo, mode1, ft_applied, ft_trial,
                                     status, rate, y0, stokes_diag, b, inv_blocks, rtol, maxiter, False, stress,
                                     stats, xi1, fric1, work, cg_work, True, threads)
            # ---- accept: the step moved (h_move; under imposed stress the strain with the mean rate)
            h_move = h
            if stressed:
                if landing and rate + rate_new != 0.0 and togo - carry[1] > 0.0:
                    # the step whose mean rate reaches the sample strain exactly; the stages used h
                    # (and the start's springs carry[0]): a relative difference O(h), which leaves
                    # the step second order (module docstring)
                    h_move = 2.0 * (togo - carry[1]) / abs(rate + rate_new)
                    mis = abs(h_move - h) / h_move
                    if friction_here and abs(h_move - carry[0]) / h_move > mis:
                        mis = abs(h_move - carry[0]) / h_move
                    work[W_LANDINGS] += 1
                    if mis > work[W_LAND_MISMATCH]:
                        work[W_LAND_MISMATCH] = mis
                    t_new = t + h_move
                strain_new = strain + 0.5 * h_move * (rate + rate_new)
            # contact history with the mean slip of the two stages
            if friction_here:
                finish_step(k2, pos_p, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate_new, h, False,
                            stress, stats, xi2, fric2, ft_trial)
                for p in range(P):
                    xi[p, 0] = 0.5 * (xi1[p, 0] + xi2[p, 0])
                    xi[p, 1] = 0.5 * (xi1[p, 1] + xi2[p, 1])
                    xi[p, 2] = 0.5 * (xi1[p, 2] + xi2[p, 2])
            else:  # no tangential springs: every stretch is zero
                for p in range(P):
                    xi[p, 0] = 0.0
                    xi[p, 1] = 0.0
                    xi[p, 2] = 0.0
            for p in range(P):
                fric[p] = fric1[p]
            # the new positions (the predictor array becomes x_new), bookkeeping
            dgamma = strain_new - strain
            for i in range(n):
                pos_p_y[i] = pos_p[i, 1]
            for i in range(n):
                yi = pos[i, 1]
                unwrapped[i, 0] += lab_image(unwrapped[i, 1], yi, ly) * ly * dgamma
                for c in range(3):
                    dd = 0.5 * h_move * (U[i, c] + k2[i, c])
                    if c == 0 and exact_affine:
                        # the affine part with the flow's exact strain increment (the trapezoid of
                        # the two stages' rates drifts from the box's strain by O(h^3) per step
                        # where the steps are not uniform; the error estimate does not see it)
                        w1 = U[i, 0] - rate * (yi - y0)
                        w2 = k2[i, 0] - rate_new * (pos_p_y[i] - y0)
                        dd = 0.5 * h_move * (w1 + w2) + dgamma * (0.5 * (yi + pos_p_y[i]) - y0)
                    pos_p[i, c] = pos[i, c] + dd
                    unwrapped[i, c] += dd
                    nonaffine[i, c] += dd
                nonaffine[i, 0] -= dgamma * (yi - y0)
            # cutoff crossings of the step (on the list these pairs have now)
            weight_sum[:] = 0.0
            weight_cnt[:] = 0.0
            n_cross, w_total = find_crossings(pos_p, radius, pair_i, pair_j, lx, ly, lz,
                                          wrap_offset(strain_new * ly, lx), prm, status, h0, weight_sum, weight_cnt,
                                          toggled)
            mean_w = w_total / n_cross if n_cross > 0 else 0.0
            if n_cross > 0:
                crossing_weights(pair_i, pair_j, weight_sum, weight_cnt, mean_w, weight)
            work[W_CROSSINGS] += n_cross
            h_last = h_move
            for i in range(n):
                for c in range(3):
                    pos[i, c] = pos_p[i, c]
                if stressed:
                    for c in range(6):
                        U_prev[i, c] = U0[i, c]
                        K2_prev[i, c] = U0_2[i, c]
                        Uh_prev[i, c] = Uh[i, c]
                        Uh2_prev[i, c] = Uh_2[i, c]
                    Uh_prev[i, 0] -= pos[i, 1] - y0
                    Uh_prev[i, 5] += 0.5
                    Uh2_prev[i, 0] -= pos_p_y[i] - y0
                    Uh2_prev[i, 5] += 0.5
                else:
                    for c in range(6):
                        U_prev[i, c] = U[i, c]
                        K2_prev[i, c] = k2[i, c]
                    # as disturbances of the undisturbed flow (at x, t and at x*, t + h)
                    U_prev[i, 0] -= rate * (pos[i, 1] - y0)
                    U_prev[i, 5] += 0.5 * rate
                    K2_prev[i, 0] -= rate_new * (pos_p_y[i] - y0)
                    K2_prev[i, 5] += 0.5 * rate_new
            t_prev[0] = t
            # wrap with the new offset; every stored velocity gets the Lees–Edwards jump
            wrap_positions_shifts(pos, lx, ly, lz, wrap_offset(strain_new * ly, lx), shift)
            jump = rate_new * ly
            for i in range(n):
                if shift[i] != 0.0:
                    k2[i, 0] -= shift[i] * jump
                    if stressed:
                        Uh_2[i, 0] -= shift[i] * ly
            travel += abs(dgamma)
            strain_total += abs(dgamma)
            if stressed:  # the last crossing correction of the strain joins the clock here
                strain_total += carry[1]
                carry[1] = 0.0
            t = t_new
            if stressed:
                strain = strain_new
                rate = rate_new
                if strain_clock and abs(strain_total - target) <= eps_t:
                    strain_total = target
            rate_last = rate_new
            step += 1
            steps_here += 1
            factor_age[0] += 1
            work[W_STEPS] += 1
            fac = SAFETY / np.sqrt(err) if err > 0.0 else GROW_MAX
            if fac > GROW_MAX:
                fac = GROW_MAX
            if fac < SHRINK_MIN:
                fac = SHRINK_MIN
            dt_next = h * fac
            for i in range(n):  # warm start of the solve at the new time: k2 at x_new
                for c in range(6):
                    U[i, c] = k2[i, c]
                U[i, 0] += rate_new * (pos[i, 1] - pos_p_y[i] + shift[i] * ly)
                if stressed:
                    for c in range(6):
                        U0[i, c] = U0_2[i, c]
                        Uh[i, c] = Uh_2[i, c]
                    Uh[i, 0] += pos[i, 1] - pos_p_y[i] + shift[i] * ly
        fresh = solve_first  # no stage-2 factors to reuse yet
        if fresh:
            toggled[:] = 0
        solve_first = False
        # ---- the velocities at t with the pairs inside their cutoffs here (next step's k1)
        clock = strain_total if strain_clock else t
        final = clock >= t_end - eps_t
        if not stressed:
            strain = strain_at(fp, t)
            rate = rate_at(fp, t)
        delta = wrap_offset(strain * ly, lx)
        on_sample = on_sample_from(clock, c0, sample_dt, eps_t) or (final and end_sample)
        if final:
            dt = ctl[C_DT_MIN]
            dt_cur = dt
        else:
            dt = dt_next if dt_next > ctl[C_DT_MIN] else ctl[C_DT_MIN]
            if dt > ctl[C_DT_MAX]:
                dt = ctl[C_DT_MAX]
            if abs(rate) > 0.0 and ctl[C_STRAIN] / abs(rate) < dt:
                dt = ctl[C_STRAIN] / abs(rate)
            target = clip_target_from(clock, c0, land_dt, frame_dt, t_end, eps_t)
            if strain_clock:
                # dt_cur is the step control's bound; the springs take the step the last rate
                # gives (the step itself follows from the rate solved here)
                dt_cur = dt
                dt, lands_s = _strain_clock_step(dt, rate, target - clock, land_tol)
            else:
                if t + dt >= target - eps_t:
                    dt = target - t
                elif t + 2.0 * dt > target:  # two even steps rather than a long and a sliver
                    dt = 0.5 * (target - t)
                dt_cur = dt
        carry[0] = dt
        rebuilt = list_is_stale(max_na, travel, rc_max, skin)
        if rebuilt:
            new_i, new_j = build_pairs(pos, radius, lx, ly, lz, delta, reach + skin, threads)
            xi, fric = transfer_history(pair_i, pair_j, xi, fric, new_i, new_j)
            seen_pair = transfer_seen(pair_i, pair_j, seen_pair, new_i, new_j, irec)
            pair_i = new_i
            pair_j = new_j
            P = pair_i.shape[0]
            geo, mode, ft_applied, ft_trial, xi2, fric2 = pair_scratch(P)
            status = np.zeros(P, np.int8)
            toggled = np.zeros(P, np.int8)
            h0 = np.zeros(P)
            mode1 = np.zeros(P, np.int8)
            xi1 = np.zeros((P, 3))
            fric1 = np.zeros(P, np.int8)
            if stressed:
                aux_xi, aux_fric, aux_ft = np.zeros((P, 3)), np.zeros(P, np.int8), np.zeros((P, 3))
            nonaffine[:, :] = 0.0
            max_na = 0.0
            travel = 0.0
            work[W_REBUILDS] += 1
        refactor = fresh or rebuilt
        if refactor:
            factor_age[0] = 0
        want_stress = on_sample or dense_mode
        if stressed:
            rate, vslide, t_gap = _stress_start(
                pos, U, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm, geo, mode1,
                ft_applied, ft_trial, status, y0, phi, sigma, rate, stokes_diag, b, b0, inv_blocks, U0, Uh, U1, rtol,
                maxiter, on_sample, stress, stats, xi1, fric1, aux_stress, aux_stats, aux_xi, aux_fric, aux_ft,
                work, cg_work, refactor, threads)
        else:
            vslide, t_gap = _solve_start(pos, U, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz,
                                         delta, dt, prm, geo, mode1, ft_applied, ft_trial, status, rate, y0,
                                         stokes_diag, b, inv_blocks, rtol, maxiter, want_stress, stress, stats,
                                         xi1, fric1, work, cg_work, refactor, threads)
        record_interactions(geo, pair_i, pair_j, seen_pair, seen_part, irec)
        pair_status(geo, prm, status)
        if not rebuilt:  # pairs that crossed in this step follow their gaps in the next one
            for p in range(P):
                if toggled[p] != 0:
                    status[p] |= S_FREE
        list_gaps(pos, radius, pair_i, pair_j, lx, ly, lz, delta, h0)
        strain_solve = strain  # (the sample's: that of the solve)
        if n_cross > 0:
            # the crossings: the new interactions act for the part of the step after them (under
            # imposed stress on the non-affine velocities: the rate's jump acts from the next step)
            for i in range(n):
                for c in range(3):
                    du = U[i, c] - k2[i, c]
                    if stressed and c == 0:
                        du -= (rate - rate_last) * (pos[i, 1] - y0)
                    dd = h_last * weight[i] * du
                    pos[i, c] += dd
                    unwrapped[i, c] += dd
                    nonaffine[i, c] += dd
            if stressed and not final:
                # and the rate's jump acts on the strain for the mean part of the step after the
                # crossings (an affine displacement with the Lees–Edwards offset); the segment
                # clock takes it at the next step, so that a sample strain just landed on stays
                # (at a segment's end it is left to the next segment's steps: the two samples at
                # the boundary keep one strain)
                dg_c = h_last * mean_w * (rate - rate_last)
                for i in range(n):
                    pos[i, 0] += dg_c * (pos[i, 1] - y0)
                    unwrapped[i, 0] += dg_c * (pos[i, 1] - y0) + lab_image(unwrapped[i, 1], pos[i, 1], ly) * ly * dg_c
                strain += dg_c
                travel += abs(dg_c)
                carry[1] += dg_c if rate >= 0.0 else -dg_c
            n_cross = 0
        m2 = 0.0
        for i in range(n):
            s2 = nonaffine[i, 0] ** 2 + nonaffine[i, 1] ** 2 + nonaffine[i, 2] ** 2
            if s2 > m2:
                m2 = s2
        if np.sqrt(m2) > max_na:
            max_na = np.sqrt(m2)
        if dense_mode:  # the rows between the last solve and this one, then this one's
            n_samples = dense_samples(samples, n_samples, dense, t, strain_total, stress, sample_dt, eps_t, fp,
                                      volume, phi, scratch)
            store_dense(dense, t, strain_total, step, stress, stats)
        if on_sample:
            sample_row(samples[n_samples], step, t, strain_solve, strain_total, rate, stress, stats, volume, phi)
            if dense_mode:
                close_dense_row(samples[n_samples], dense)
            n_samples += 1
        if not final and ctl[C_GAP] * t_gap < dt_next:
            dt_next = ctl[C_GAP] * t_gap
    return (pair_i, pair_j, xi, fric, max_na, travel, strain_total, t, dt_cur, dt_next, step, n_samples,
            strain, rate, status, h0, mode1, xi1, fric1, seen_pair)


class EventsScheme:
    """The per-pair and warm-start arrays of :func:`advance_events`, carried between calls
    and into the checkpoint (``ev_*`` fields; the U_h parts of the warm start only under
    imposed stress)."""

    def __init__(self, system, stressed: bool = False):
        n = system.n
        self.status = np.zeros(0, np.int8)
        self.h0 = np.zeros(0)
        self.mode1 = np.zeros(0, np.int8)
        self.xi1 = np.zeros((0, 3))
        self.fric1 = np.zeros(0, np.int8)
        self.U_prev = np.zeros((n, 6))
        self.K2_prev = np.zeros((n, 6))
        self.factors = np.zeros((n, 6, 6))
        self.factor_age = np.array([REFACTOR_EVERY], np.int64)  # factor at the first step
        self.t_prev = np.array([np.inf])  # no previous step yet
        m = n if stressed else 0
        self.Uh_prev = np.zeros((m, 6))
        self.Uh2_prev = np.zeros((m, 6))
        self.carry = np.zeros(2)
        self.dense = np.zeros(N_DENSE_STATE)

    def _sized(self, P: int) -> None:
        if self.status.shape[0] != P:
            self.status = np.zeros(P, np.int8)
            self.h0 = np.zeros(P)
            self.mode1 = np.zeros(P, np.int8)
            self.xi1 = np.zeros((P, 3))
            self.fric1 = np.zeros(P, np.int8)

    def advance(self, *args, record):
        """``args``: those of :func:`advance_events` up to ``Uh``; returns its first 14 results."""
        self._sized(args[9].shape[0])
        res = advance_events(*args, self.status, self.h0, self.mode1, self.xi1, self.fric1, self.U_prev,
                             self.K2_prev, self.t_prev, self.factors, self.factor_age, self.Uh_prev, self.Uh2_prev,
                             self.carry, self.dense, record.acc, record.sized(args[9].shape[0]), record.seen_part)
        self.status, self.h0, self.mode1, self.xi1, self.fric1, record.seen_pair = res[14:]
        return res[:14]

    def checkpoint(self) -> dict[str, np.ndarray]:
        out = {"ev_status": self.status.copy(), "ev_h0": self.h0.copy(), "ev_mode1": self.mode1.copy(),
               "ev_xi1": self.xi1.copy(), "ev_fric1": self.fric1.copy(), "ev_U_prev": self.U_prev.copy(),
               "ev_K2_prev": self.K2_prev.copy(),
               "ev_factors": self.factors.copy(), "ev_factor_age": self.factor_age.copy(),
               "ev_t_prev": self.t_prev.copy(), "ev_carry": self.carry.copy(), "ev_dense": self.dense.copy()}
        if self.Uh_prev.shape[0]:
            out.update(ev_Uh_prev=self.Uh_prev.copy(), ev_Uh2_prev=self.Uh2_prev.copy())
        return out

    def restore(self, fields: dict[str, np.ndarray]) -> None:
        self.status = np.array(fields["ev_status"], np.int8)
        self.h0 = np.array(fields["ev_h0"], np.float64)
        self.mode1 = np.array(fields["ev_mode1"], np.int8)
        self.xi1 = np.array(fields["ev_xi1"], np.float64).reshape(-1, 3)
        self.fric1 = np.array(fields["ev_fric1"], np.int8)
        self.U_prev[:] = fields["ev_U_prev"]
        self.K2_prev[:] = fields["ev_K2_prev"]
        self.factors[:] = fields["ev_factors"]
        self.factor_age[:] = fields["ev_factor_age"]
        self.t_prev[:] = fields["ev_t_prev"]
        if "ev_carry" in fields:  # (absent from checkpoints before imposed stress; unused in rate control)
            self.carry[:] = fields["ev_carry"]
        if "ev_dense" in fields:  # (absent before dense output; unused with exact sample times)
            self.dense[:] = fields["ev_dense"]
        if self.Uh_prev.shape[0]:
            self.Uh_prev[:] = fields["ev_Uh_prev"]
            self.Uh2_prev[:] = fields["ev_Uh2_prev"]
