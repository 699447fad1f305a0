"""The overdamped solve under imposed shear stress (LF_DEM's decomposition).

At fixed configuration and step the right-hand side is affine in the rate, b(rate) =
rate b_h + b_f, and so are the velocities, U = U_0 + rate U_h: two solves (each warm-started
from its value at the previous step) and the particle stress at (U_0, 0) and (U_0 + U_h, 1)
give the rate at which Sigma_xy equals the target (:mod:`.heun`'s docstring has the algebra).
:func:`stress_controlled_solve` is the Euler scheme's solve (pairs within their cutoffs,
implicit springs); :func:`split_rate_solve` the same decomposition at a prepared geometry with
factored block-Jacobi blocks, for each stage of ``heun_events`` (:mod:`.events`; the pairs
and modes of the stage, frozen or not).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from rheodem.integrators.overdamped.assembly import finish_or_switch, finish_step, prepare_step, right_hand_side
from rheodem.integrators.overdamped.control import count_solve
from rheodem.integrators.overdamped.solver import active_pairs, block_preconditioner, pcg, pcg_factored

#: heun_events: the unit-rate solve's CG tolerance relative to the run's (at most UH_TOL_MAX);
#: :func:`split_rate_solve` tightens it when the rate moved far from its guess.
UH_TOL_FACTOR = 100.0
UH_TOL_MAX = 1e-2


@nb.njit(cache=True, inline="always")
def pair_shear_stress(stress):
    """Symmetrised xy of the summed pair stresslets (the Stokes entry is not filled here)."""
    s = 0.0
    for c in range(stress.shape[0]):
        s += 0.5 * (stress[c, 0, 1] + stress[c, 1, 0])
    return s


@nb.njit(cache=True)
def stress_controlled_solve(pos, radius, species, coef, prm, stokes_diag, pair_i, pair_j, xi, fric, lx, ly, lz,
                            delta, dt, y0, phi, sigma, geo, mode, ft_applied, ft_trial, xi_new, fric_new, b, b0,
                            inv_blocks, U, U0, Uh, stress, stats, aux_stress, aux_stats, aux_xi, aux_fric,
                            aux_ft, want_stress, rtol, maxiter, work, threads=1):
    """Velocities and rate at fixed configuration for the imposed shear stress ``sigma``
    (symmetrised Sigma_xy, code units), springs implicit over ``dt`` (module docstring).

    ``U0``, ``Uh`` hold the warm starts and receive the two solutions; ``U`` receives
    U_0 + rate U_h; ``stress``, ``stats``, ``xi_new``, ``fric_new`` those of :func:`finish_step`
    at (U, rate) (the stress when ``want_stress``); the Coulomb switches as in the rate-
    controlled solve. Returns (rate, max sliding speed, min gap time)."""
    n = pos.shape[0]
    volume = lx * ly * lz
    no_status = np.zeros(0, np.int8)
    prepare_step(pos, radius, species, coef, pair_i, pair_j, xi, fric, lx, ly, lz, delta, dt, prm,
                 geo, mode, ft_applied, no_status, False, False, threads)
    act = active_pairs(geo, pair_i, pair_j)
    rate = 0.0
    vslide = 0.0
    t_gap = 1e300
    for attempt in range(3):
        right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, 0.0, y0, stokes_diag, b0,
                        no_status, False, threads)
        right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, 1.0, y0, stokes_diag, b,
                        no_status, False, threads)
        for i in range(n):
            for c in range(6):
                b[i, c] -= b0[i, c]
        block_preconditioner(geo, pair_i, pair_j, stokes_diag, inv_blocks, threads)
        it, res = pcg(Uh, b, geo, act, stokes_diag, inv_blocks, rtol, maxiter, threads)
        count_solve(work, it, res)
        it, res = pcg(U0, b0, geo, act, stokes_diag, inv_blocks, rtol, maxiter, threads)
        count_solve(work, it, res)
        rate = _rate_of(U0, Uh, U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, volume, phi, sigma, dt,
                        aux_stress, aux_stats, aux_xi, aux_fric, aux_ft)
        stands, vslide, t_gap = finish_or_switch(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, rate,
                                                 dt, want_stress, stress, stats, xi_new, fric_new, ft_trial,
                                                 attempt, work)
        if stands:
            break
    return rate, vslide, t_gap


@nb.njit(cache=True)
def split_rate_solve(pos, radius, pair_i, pair_j, geo, act, ft_applied, mode, xi, prm, ly, volume, y0, phi, sigma,
                     dt, stokes_diag, status, frozen, rate_guess, b, b0, fac, U0, Uh, U, U1, cg_work, aux_stress,
                     aux_stats, aux_xi, aux_fric, aux_ft, rtol, maxiter, work, threads=1):
    """LF_DEM's decomposition at a prepared geometry (``geo``, ``act``, ``ft_applied``, ``mode``
    from :func:`..assembly.prepare_step` with ``status`` / ``frozen``) and the factored blocks
    ``fac``. The two solves are those of U_h = R^-1 b_h (unit rate) and of U_g = R^-1 (b_f +
    rate_guess b_h) (the velocities at a guess of the rate: the solve of rate control, which
    a warm start U_0 + rate_guess U_h from the last stage makes as short as there; a solve of
    U_0 = R^-1 b_f alone would be as long as from scratch, its right-hand side being small);
    then U_0 = U_g - rate_guess U_h. U_h enters the velocities only times the rate's change
    from the guess, so it is solved to ``UH_TOL_FACTOR`` times the CG tolerance, and further
    when that change makes the residual of U exceed the tolerance (relative to b(rate)).
    ``U0``, ``Uh`` hold the warm starts and receive the parts,
    ``U`` the velocities U_0 + rate U_h at the rate whose Sigma_xy (symmetrised, Stokes part
    ``rate (1 + 2.5 phi)`` included) is ``sigma``. Returns the rate."""
    n = pos.shape[0]
    right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, 0.0, y0, stokes_diag, b0,
                    status, frozen, threads)
    right_hand_side(pos, radius, pair_i, pair_j, geo, ft_applied, prm, ly, 1.0, y0, stokes_diag, b,
                    status, frozen, threads)
    for i in range(n):
        for c in range(6):
            b[i, c] -= b0[i, c]  # b_h
            b0[i, c] += rate_guess * b[i, c]  # b_f + rate_guess b_h
            U1[i, c] = U0[i, c] + rate_guess * Uh[i, c]
    tol_h = UH_TOL_FACTOR * rtol if UH_TOL_FACTOR * rtol < UH_TOL_MAX else UH_TOL_MAX
    it, res_h = pcg_factored(Uh, b, geo, act, stokes_diag, fac, tol_h, maxiter, cg_work[0], cg_work[1],
                             cg_work[2], cg_work[3], threads)
    count_solve(work, it, res_h)
    it, res = pcg_factored(U1, b0, geo, act, stokes_diag, fac, rtol, maxiter, cg_work[0], cg_work[1], cg_work[2],
                           cg_work[3], threads)
    count_solve(work, it, res)
    for i in range(n):
        for c in range(6):
            U0[i, c] = U1[i, c] - rate_guess * Uh[i, c]  # (U1 keeps U_g)
    bh2 = 0.0
    for i in range(n):
        for c in range(6):
            bh2 += b[i, c] * b[i, c]
    bh_norm = np.sqrt(bh2)
    rate = rate_guess
    for attempt in range(2):
        rate = _rate_of(U0, Uh, U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, volume, phi, sigma, dt,
                        aux_stress, aux_stats, aux_xi, aux_fric, aux_ft)
        # the residual of U is that of U_g plus (rate - rate_guess) times that of U_h: within the
        # CG tolerance of b(rate) when the (looser) U_h solve is, else U_h is solved further
        d = abs(rate - rate_guess)
        if attempt == 1 or d == 0.0 or bh_norm == 0.0:
            break
        br2 = 0.0
        for i in range(n):
            for c in range(6):
                v = b0[i, c] + (rate - rate_guess) * b[i, c]
                br2 += v * v
        need = rtol * np.sqrt(br2) / (d * bh_norm)
        if res_h <= need:
            break
        it, res_h = pcg_factored(Uh, b, geo, act, stokes_diag, fac, need, maxiter, cg_work[0], cg_work[1],
                                 cg_work[2], cg_work[3], threads)
        count_solve(work, it, res_h)
        for i in range(n):
            for c in range(6):
                U0[i, c] = U1[i, c] - rate_guess * Uh[i, c]
    return rate


@nb.njit(cache=True)
def _rate_of(U0, Uh, U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, volume, phi, sigma, dt, aux_stress,
             aux_stats, aux_xi, aux_fric, aux_ft):
    """The rate at which U_0 + rate U_h has Sigma_xy = sigma (the particle stress is affine in
    (U, rate): its values at (U_0, 0) and (U_0 + U_h, 1)); ``U`` receives those velocities."""
    n = U0.shape[0]
    aux_stress[:, :, :] = 0.0
    finish_step(U0, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, 0.0, dt, True, aux_stress,
                aux_stats, aux_xi, aux_fric, aux_ft)
    s0 = pair_shear_stress(aux_stress) / volume
    for i in range(n):
        for c in range(6):
            U[i, c] = U0[i, c] + Uh[i, c]
    aux_stress[:, :, :] = 0.0
    finish_step(U, pos, pair_i, pair_j, geo, mode, ft_applied, xi, prm, ly, 1.0, dt, True, aux_stress,
                aux_stats, aux_xi, aux_fric, aux_ft)
    s1 = pair_shear_stress(aux_stress) / volume
    rate = (sigma - s0) / (s1 - s0 + (1.0 + 2.5 * phi))
    for i in range(n):
        for c in range(6):
            U[i, c] = U0[i, c] + rate * Uh[i, c]
    return rate
