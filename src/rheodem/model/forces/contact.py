"""Frictional contact: linear normal spring, tangential spring with history, Coulomb.

For an overlapping pair (``h < 0``), force on i by j:

    F_n = k_n h n - gamma_n (n . v) n            (repulsive since h < 0)
    v_s = P_t [v + (a_i w_i + a_j w_j) x n]       (zero for a rolling pair)
    xi <- P_t (xi + v_s dt),   F_t = -k_t xi
    if |F_t| > mu_c (|F_n| - F_CL):  F_t rescaled to that bound, xi = -F_t / k_t
    torques: a_i n x F_t on i and a_j n x F_t on j

Friction acts only while ``|F_n| > F_CL`` (critical-load model; F_CL = 0: always).
Bookkeeping as in the authors' code: on the first step a pair is frictional its
``xi`` is set to zero and no tangential force acts; ``xi`` grows from the next step.
The history ``xi`` and the frictional flag of each pair are committed once per step,
after the force evaluation, by the integrator. Units: k_n, k_t [force / length],
forces [mu_f a^2/time]. Stresslets: ``F_n r`` (contact_normal) and ``F_t r``
(contact_tangential), ``r = r_j - r_i``.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def slip_velocity(ai, aj, nx, ny, nz, vx, vy, vz, wix, wiy, wiz, wjx, wjy, wjz):
    """``v_s = P_t [v + (a_i w_i + a_j w_j) x n]`` (w x n is already tangential)."""
    vn = vx * nx + vy * ny + vz * nz
    sx = vx - vn * nx + ai * (wiy * nz - wiz * ny) + aj * (wjy * nz - wjz * ny)
    sy = vy - vn * ny + ai * (wiz * nx - wix * nz) + aj * (wjz * nx - wjx * nz)
    sz = vz - vn * nz + ai * (wix * ny - wiy * nx) + aj * (wjx * ny - wjy * nx)
    return sx, sy, sz


@nb.njit(cache=True, inline="always")
def contact_pair(h, ai, aj, nx, ny, nz, vx, vy, vz, wix, wiy, wiz, wjx, wjy, wjz,
                 xox, xoy, xoz, was_frictional, kn, kt, gamma_n, mu_c, f_cl, frictional, dt):
    """Contact force on i for an overlapping pair (``h < 0``).

    ``(xox, xoy, xoz)`` is the committed spring stretch, ``was_frictional`` the committed
    flag. Returns ``(Fnx, Fny, Fnz, Ftx, Fty, Ftz, xix, xiy, xiz, is_frictional)``:
    normal and tangential forces on i and the new (uncommitted) history.
    """
    vn = vx * nx + vy * ny + vz * nz
    fn = kn * h - gamma_n * vn
    fnx = fn * nx
    fny = fn * ny
    fnz = fn * nz
    fn_mag = abs(fn)
    ftx = 0.0
    fty = 0.0
    ftz = 0.0
    xix = 0.0
    xiy = 0.0
    xiz = 0.0
    is_fric = 0
    if frictional and fn_mag > f_cl:
        is_fric = 1
        if was_frictional != 0:
            sx, sy, sz = slip_velocity(ai, aj, nx, ny, nz, vx, vy, vz, wix, wiy, wiz, wjx, wjy, wjz)
            bx = xox + sx * dt
            by = xoy + sy * dt
            bz = xoz + sz * dt
            bn = bx * nx + by * ny + bz * nz
            xix = bx - bn * nx
            xiy = by - bn * ny
            xiz = bz - bn * nz
            ftx = -kt * xix
            fty = -kt * xiy
            ftz = -kt * xiz
            ft_mag = np.sqrt(ftx * ftx + fty * fty + ftz * ftz)
            bound = mu_c * (fn_mag - f_cl)
            if ft_mag > bound:  # sliding: Coulomb saturation
                scale = bound / ft_mag
                ftx *= scale
                fty *= scale
                ftz *= scale
                xix = -ftx / kt
                xiy = -fty / kt
                xiz = -ftz / kt
    return fnx, fny, fnz, ftx, fty, ftz, xix, xiy, xiz, is_fric
