"""Pairwise lubrication (leading-order Jeffrey & Onishi 1984 resistances).

For a pair with surface gap ``h < h_out`` (default 0.2 a_min), with the gap
regularised as ``delta = 2 max(h, h_in) / (a_i + a_j)`` (``h_in`` = 0.001 a_min, also
on overlap), ``n`` the unit vector from i to j, ``P_n = n n``, ``P_t = I - n n`` and
``v = u_i - u_j`` (absolute velocities, the Lees–Edwards image velocity of j; the
affine flow is NOT subtracted, which makes the model frame-invariant):

    F_i   = -(X_A P_n + Y_A P_t) v + Y_B^ii (w_i x n) + Y_B^ji (w_j x n)
    T_i   =  Y_B^ii (n x v) - P_t (Y_C^ii w_i + Y_C^ij w_j)
    T_j   =  Y_B^ji (n x v) - P_t (Y_C^ij w_i + Y_C^jj w_j)
    F_j   = -F_i

    X_A = a_i [R_xa1/delta + R_xa2 ln(1/delta)],  Y_A = a_i R_ya ln(1/delta),
    Y_B^ii = a_i^2 R_yb(lam) ln(1/delta),  Y_B^ji = a_j^2 R_yb(1/lam) ln(1/delta),
    Y_C^ii = a_i^3 R_yc(lam) ln(1/delta),  Y_C^ij = a_i^3 R_yijc(lam) ln(1/delta),
    Y_C^jj = a_j^3 R_yc(1/lam) ln(1/delta),  lam = a_j / a_i.

Units: forces [mu_f a^2 / time], torques [mu_f a^3 / time]. Stresslet of the pair
(added to the bulk stress times 1/V): ``S = (F_i r + r F_i) / 2`` with ``r = r_j - r_i``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

#: Order of the per-species-pair coefficient table built by :func:`coefficient_table`.
COEFFICIENTS = ("X_A/delta", "X_A log", "Y_A", "Y_B^ii", "Y_B^ji", "Y_C^ii", "Y_C^ij", "Y_C^jj")


def resistance_scalars(lam: float, mu: float = 1.0) -> dict[str, float]:
    """Leading-order resistance scalars R(lam) of Jeffrey & Onishi (1984), lam = a_j / a_i.

    Check values at lam = 1: R_xa1/6pi = 1/4, R_xa2/6pi = 9/40, R_ya/6pi = 1/6,
    R_yb/(-4pi) = 1/4, R_yc/8pi = 1/5, R_yijc/8pi = 1/20.
    """
    l = float(lam)
    return {
        "R_xa1": 6 * np.pi * mu * 2 * l**2 / (1 + l) ** 3,
        "R_xa2": 6 * np.pi * mu * l * (1 + 7 * l + l**2) / (5 * (1 + l) ** 3),
        "R_ya": 6 * np.pi * mu * 4 * l * (2 + l + 2 * l**2) / (15 * (1 + l) ** 3),
        "R_yb": -4 * np.pi * mu * l * (4 + l) / (5 * (1 + l) ** 2),
        "R_yc": 8 * np.pi * mu * 2 * l / (5 * (1 + l)),
        "R_yijc": 8 * np.pi * mu * l**2 / (10 * (1 + l)),
    }


def coefficient_table(species_radii: np.ndarray, mu: float = 1.0) -> np.ndarray:
    """Radius-scaled resistance prefactors per ordered species pair, shape (S, S, 8).

    Entry ``[si, sj]`` holds, for ``a_i = species_radii[si]``, ``a_j = species_radii[sj]``
    and in the order of :data:`COEFFICIENTS`: ``a_i R_xa1``, ``a_i R_xa2``, ``a_i R_ya``,
    ``a_i^2 R_yb(lam)``, ``a_j^2 R_yb(1/lam)``, ``a_i^3 R_yc(lam)``, ``a_i^3 R_yijc(lam)``,
    ``a_j^3 R_yc(1/lam)``; multiply by ``1/delta`` (first) or ``ln(1/delta)`` (others).
    """
    radii = np.asarray(species_radii, dtype=np.float64)
    s = len(radii)
    table = np.empty((s, s, 8))
    for a in range(s):
        for b in range(s):
            ai, aj = radii[a], radii[b]
            r = resistance_scalars(aj / ai, mu)
            rinv = resistance_scalars(ai / aj, mu)
            table[a, b] = (
                ai * r["R_xa1"], ai * r["R_xa2"], ai * r["R_ya"],
                ai**2 * r["R_yb"], aj**2 * rinv["R_yb"],
                ai**3 * r["R_yc"], ai**3 * r["R_yijc"], aj**3 * rinv["R_yc"],
            )
    return table


@nb.njit(cache=True, inline="always")
def lubrication_resistances(c, o, h, ai, aj, h_in):
    """Scalar resistances ``(X_A, Y_A, Y_B^ii, Y_B^ji, Y_C^ii, Y_C^ij, Y_C^jj)`` of one pair.

    ``c`` is :func:`coefficient_table` flattened (``table.ravel()``) and ``o`` the
    offset ``(si * S + sj) * 8`` of the pair's species; the gap is regularised at h_in.
    """
    hh = h if h > h_in else h_in
    idelta = (ai + aj) / (2.0 * hh)  # 1 / delta
    ldelta = np.log(idelta)
    return (c[o] * idelta + c[o + 1] * ldelta, c[o + 2] * ldelta, c[o + 3] * ldelta, c[o + 4] * ldelta,
            c[o + 5] * ldelta, c[o + 6] * ldelta, c[o + 7] * ldelta)


@nb.njit(cache=True, inline="always")
def lubrication_force(xa, ya, ybii, ybji, ycii, ycij, ycjj, nx, ny, nz, vx, vy, vz,
                      wix, wiy, wiz, wjx, wjy, wjz):
    """The lubrication force on i and torques on i and j for given resistances (the module's
    formula). Returns ``(Fx, Fy, Fz, Tix, Tiy, Tiz, Tjx, Tjy, Tjz)``."""
    vn = vx * nx + vy * ny + vz * nz
    vnx = vn * nx
    vny = vn * ny
    vnz = vn * nz
    vtx = vx - vnx
    vty = vy - vny
    vtz = vz - vnz
    # w x n
    aix = wiy * nz - wiz * ny
    aiy = wiz * nx - wix * nz
    aiz = wix * ny - wiy * nx
    ajx = wjy * nz - wjz * ny
    ajy = wjz * nx - wjx * nz
    ajz = wjx * ny - wjy * nx
    fx = -xa * vnx - ya * vtx + ybii * aix + ybji * ajx
    fy = -xa * vny - ya * vty + ybii * aiy + ybji * ajy
    fz = -xa * vnz - ya * vtz + ybii * aiz + ybji * ajz
    # n x v
    bx = ny * vz - nz * vy
    by = nz * vx - nx * vz
    bz = nx * vy - ny * vx
    # P_t w
    win = wix * nx + wiy * ny + wiz * nz
    wjn = wjx * nx + wjy * ny + wjz * nz
    pix = wix - win * nx
    piy = wiy - win * ny
    piz = wiz - win * nz
    pjx = wjx - wjn * nx
    pjy = wjy - wjn * ny
    pjz = wjz - wjn * nz
    tix = ybii * bx - ycii * pix - ycij * pjx
    tiy = ybii * by - ycii * piy - ycij * pjy
    tiz = ybii * bz - ycii * piz - ycij * pjz
    tjx = ybji * bx - ycij * pix - ycjj * pjx
    tjy = ybji * by - ycij * piy - ycjj * pjy
    tjz = ybji * bz - ycij * piz - ycjj * pjz
    return fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz


@nb.njit(cache=True, inline="always")
def lubrication_pair(c, o, h, ai, aj, h_in, nx, ny, nz, vx, vy, vz,
                     wix, wiy, wiz, wjx, wjy, wjz):
    """Lubrication force on i and torques on i and j for one pair (scalar form).

    ``c``, ``o``: as :func:`lubrication_resistances`. Returns
    ``(Fx, Fy, Fz, Tix, Tiy, Tiz, Tjx, Tjy, Tjz)``.
    """
    xa, ya, ybii, ybji, ycii, ycij, ycjj = lubrication_resistances(c, o, h, ai, aj, h_in)
    return lubrication_force(xa, ya, ybii, ybji, ycii, ycij, ycjj, nx, ny, nz, vx, vy, vz,
                             wix, wiy, wiz, wjx, wjy, wjz)
