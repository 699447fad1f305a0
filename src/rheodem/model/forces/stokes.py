"""One-body Stokes drag and the Stokes (Einstein) stress.

Force and torque on particle i in the undisturbed simple shear
``U_inf(r) = gamma_dot(t) (y - y0) e_x``, ``Omega_inf = -gamma_dot(t)/2 e_z``:

    F = -6 pi mu a_i (u_i - U_inf(r_i)),    T = -8 pi mu a_i^3 (w_i - Omega_inf)

``y0`` is the height where the undisturbed flow vanishes (the box centre by
default, as in the authors' code; a Galilean choice). Stress contribution
``2 mu E_inf (1 + 2.5 phi)``: only xy and yx, equal to ``mu gamma_dot (1 + 2.5 phi)``.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def stokes_drag(pos, vel, omg, radius, rate, y0, mu, force, torque):
    """Set ``force`` and ``torque`` (N, 3) to the Stokes drag (overwrites them)."""
    six_pi_mu = 6.0 * np.pi * mu
    eight_pi_mu = 8.0 * np.pi * mu
    wz_inf = -0.5 * rate
    for i in range(pos.shape[0]):
        a = radius[i]
        cf = six_pi_mu * a
        ct = eight_pi_mu * a * a * a
        force[i, 0] = -cf * (vel[i, 0] - rate * (pos[i, 1] - y0))
        force[i, 1] = -cf * vel[i, 1]
        force[i, 2] = -cf * vel[i, 2]
        torque[i, 0] = -ct * omg[i, 0]
        torque[i, 1] = -ct * omg[i, 1]
        torque[i, 2] = -ct * (omg[i, 2] - wz_inf)


def stokes_stress(rate: float, phi: float, mu: float = 1.0) -> np.ndarray:
    """``2 mu E_inf (1 + 2.5 phi)`` as a 3x3 tensor [mu_f / time]."""
    s = np.zeros((3, 3))
    s[0, 1] = s[1, 0] = mu * rate * (1.0 + 2.5 * phi)
    return s
