"""Imposed flow protocols: steady shear and oscillatory shear.

Steady (SS): gamma(t) = gamma_dot t, rate gamma_dot. Oscillatory (OS):
gamma(t) = gamma0 sin(omega t), rate gamma0 omega cos(omega t) (so OS starts at
zero strain with the largest rate). The kernels take the protocol as
``(flow_code, rate_or_gamma0, omega)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

STEADY = 0
OSCILLATORY = 1


@nb.njit(cache=True, inline="always")
def strain_at(code, amp, omega, t):
    """Lees–Edwards strain gamma(t)."""
    if code == STEADY:
        return amp * t
    return amp * np.sin(omega * t)


@nb.njit(cache=True, inline="always")
def rate_at(code, amp, omega, t):
    """Shear rate gamma_dot(t) [1/time]."""
    if code == STEADY:
        return amp
    return amp * omega * np.cos(omega * t)


@dataclass(frozen=True)
class Flow:
    """A shear protocol; ``amplitude`` is gamma_dot (SS) or gamma0 (OS)."""

    code: int
    amplitude: float
    omega: float = 0.0

    @classmethod
    def from_config(cls, flow: dict) -> "Flow":
        if flow["type"] == "steady":
            return cls(STEADY, float(flow["shear_rate"]))
        return cls(OSCILLATORY, float(flow["strain_amplitude"]), float(flow["angular_frequency"]))

    @property
    def is_oscillatory(self) -> bool:
        return self.code == OSCILLATORY

    @property
    def period(self) -> float:
        return 2.0 * math.pi / self.omega if self.is_oscillatory else math.inf

    @property
    def reference_rate(self) -> float:
        return self.amplitude * self.omega if self.is_oscillatory else self.amplitude

    def strain(self, t: float) -> float:
        return float(strain_at(self.code, self.amplitude, self.omega, t))

    def rate(self, t: float) -> float:
        return float(rate_at(self.code, self.amplitude, self.omega, t))
