"""Imposed flow protocols: steady shear and oscillatory shear.

Steady (SS): gamma(t) = gamma0_seg + gamma_dot (t - t0), rate gamma_dot. Oscillatory (OS):
gamma(t) = gamma0 sin(omega t), rate gamma0 omega cos(omega t) (so OS starts at zero strain
with the largest rate). The kernels take the protocol as a small float vector
``(code, amplitude, omega, t0, strain0)`` (:meth:`Flow.params`, layout ``F_*``), so that a
protocol made of segments (a rate step, a reversal) is a sequence of such vectors whose
strains join continuously.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

STEADY = 0
OSCILLATORY = 1

#: Layout of the flow parameter vector passed to the kernels.
F_CODE, F_AMP, F_OMEGA, F_T0, F_STRAIN0 = range(5)
N_FLOW = 5


@nb.njit(cache=True, inline="always")
def strain_at(fp, t):
    """Lees–Edwards strain gamma(t) of the flow vector ``fp``."""
    if fp[F_CODE] == STEADY:
        return fp[F_STRAIN0] + fp[F_AMP] * (t - fp[F_T0])
    return fp[F_STRAIN0] + fp[F_AMP] * np.sin(fp[F_OMEGA] * (t - fp[F_T0]))


@nb.njit(cache=True, inline="always")
def rate_at(fp, t):
    """Shear rate gamma_dot(t) [1/time] of the flow vector ``fp``."""
    if fp[F_CODE] == STEADY:
        return fp[F_AMP]
    return fp[F_AMP] * fp[F_OMEGA] * np.cos(fp[F_OMEGA] * (t - fp[F_T0]))


def reference_rate(flow: dict[str, Any]) -> float:
    """The rate that sets the force scales of a resolved ``[flow]`` table: gamma_dot (steady)
    or gamma0 * omega (oscillatory, the largest rate) [1/time]."""
    if flow["type"] == "oscillatory":
        return float(flow["strain_amplitude"] * flow["angular_frequency"])
    return float(flow["shear_rate"])


@dataclass(frozen=True)
class Flow:
    """A shear protocol; ``amplitude`` is gamma_dot (SS) or gamma0 (OS).

    ``t0`` and ``strain0`` shift a steady segment so that it starts at time ``t0`` from
    strain ``strain0`` (both 0 for a protocol that starts the run).
    """

    code: int
    amplitude: float
    omega: float = 0.0
    t0: float = 0.0
    strain0: float = 0.0

    @classmethod
    def from_config(cls, flow: dict) -> "Flow":
        if flow["type"] == "oscillatory":
            return cls(OSCILLATORY, float(flow["strain_amplitude"]), float(flow["angular_frequency"]))
        return cls(STEADY, float(flow["shear_rate"]))

    @property
    def is_oscillatory(self) -> bool:
        return self.code == OSCILLATORY

    @property
    def period(self) -> float:
        """T = 2 pi / omega (OS), infinite in SS [time]."""
        return 2.0 * math.pi / self.omega if self.is_oscillatory else math.inf

    @property
    def reference_rate(self) -> float:
        """gamma0 omega (OS) or gamma_dot (SS) [1/time]."""
        return abs(self.amplitude * self.omega) if self.is_oscillatory else abs(self.amplitude)

    def params(self) -> np.ndarray:
        """The kernels' flow vector (layout ``F_*``)."""
        p = np.zeros(N_FLOW)
        p[F_CODE] = self.code
        p[F_AMP] = self.amplitude
        p[F_OMEGA] = self.omega
        p[F_T0] = self.t0
        p[F_STRAIN0] = self.strain0
        return p

    def strain(self, t: float) -> float:
        return float(strain_at(self.params(), t))

    def rate(self, t: float) -> float:
        return float(rate_at(self.params(), t))
