"""Imposed flow protocols: steady shear, oscillatory shear and imposed shear stress.

Steady (SS): gamma(t) = gamma0_seg + gamma_dot (t - t0), rate gamma_dot. Oscillatory (OS):
gamma(t) = gamma0 sin(omega t), rate gamma0 omega cos(omega t) (so OS starts at zero strain
with the largest rate). Imposed stress (``STRESS``, amplitude = the target Sigma_xy in code
units mu_f/time): the rate is solved at every step from the force balance, so the strain is
not a function of time: the overdamped kernel integrates it (``State.strain``), starting from
``strain0`` at ``t0``. The kernels take the protocol as a small float vector
``(code, amplitude, omega, t0, strain0)`` (:meth:`Flow.params`, layout ``F_*``), so that a
protocol made of segments (a rate step, a reversal, a creep test) is a sequence of such
vectors whose strains join continuously (:mod:`rheodem.protocol.schedule` builds the segments; the
driver gives the integrator each one with ``t0``, ``strain0`` where the previous one ended).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from rheodem.sections import Config, as_config, imposed_stress_unit
from rheodem.sections import reference_rate as _reference_rate

STEADY = 0
OSCILLATORY = 1
STRESS = 2

#: Layout of the flow parameter vector passed to the kernels.
F_CODE, F_AMP, F_OMEGA, F_T0, F_STRAIN0 = range(5)
N_FLOW = 5


@nb.njit(cache=True, inline="always")
def strain_at(fp, t):
    """Lees–Edwards strain gamma(t) of the flow vector ``fp`` (imposed stress: ``strain0``, the
    strain at the segment start; the kernel integrates the rest)."""
    if fp[F_CODE] == STEADY:
        return fp[F_STRAIN0] + fp[F_AMP] * (t - fp[F_T0])
    if fp[F_CODE] == STRESS:
        return fp[F_STRAIN0]
    return fp[F_STRAIN0] + fp[F_AMP] * np.sin(fp[F_OMEGA] * (t - fp[F_T0]))


@nb.njit(cache=True, inline="always")
def rate_at(fp, t):
    """Shear rate gamma_dot(t) [1/time] of the flow vector ``fp`` (imposed stress: 0, the rate is
    solved)."""
    if fp[F_CODE] == STEADY:
        return fp[F_AMP]
    if fp[F_CODE] == STRESS:
        return 0.0
    return fp[F_AMP] * fp[F_OMEGA] * np.cos(fp[F_OMEGA] * (t - fp[F_T0]))


def reference_rate(flow: dict[str, Any] | None = None, cfg: Config | dict[str, Any] | None = None) -> float:
    """The rate that sets the force scales [1/time] (:func:`rheodem.sections.reference_rate`) of a
    resolved configuration ``cfg``, or of a resolved ``[flow]`` table alone (``cfg`` None; a
    stress must then be in viscous units)."""
    if cfg is None:
        if (flow or {}).get("stress_units", "viscous") != "viscous":
            raise ValueError("reference_rate: a stress in force units needs the whole configuration")
        cfg = {"flow": flow}
    return _reference_rate(cfg)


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
    def from_config(cls, flow: Any = None, cfg: Config | dict[str, Any] | None = None) -> "Flow":
        """The flow of a resolved configuration ``cfg`` (or of its ``[flow]`` table ``flow`` alone,
        stresses then in code units); for a stress, reversal or sequence flow, the flow of its
        first segment (the first of :func:`rheodem.protocol.schedule.protocol_segments`)."""
        if cfg is None:
            config = as_config({"flow": flow if isinstance(flow, dict) else dataclasses.asdict(flow)})
            unit = 1.0
        else:
            config = as_config(cfg)
            unit = imposed_stress_unit(config)
        f = config.flow
        if f.type == "oscillatory":
            return cls(OSCILLATORY, float(f.strain_amplitude), float(f.angular_frequency))
        if f.type == "steady":
            return cls(STEADY, float(f.shear_rate))
        if f.type == "sequence":
            first = f.segments[0]
            rate, stress = first.shear_rate, first.shear_stress
        else:  # stress, reversal: the forward segment
            rate, stress = f.shear_rate, f.shear_stress
        if stress is not None:
            return cls(STRESS, float(stress * unit))
        return cls(STEADY, float(rate))

    @property
    def is_oscillatory(self) -> bool:
        return self.code == OSCILLATORY

    @property
    def is_stress(self) -> bool:
        """Imposed shear stress (the rate is solved; the strain is integrated)."""
        return self.code == STRESS

    def starting(self, t0: float, strain0: float) -> "Flow":
        """This flow as a segment that starts at time ``t0`` from strain ``strain0``."""
        return Flow(self.code, self.amplitude, self.omega, float(t0), float(strain0))

    @property
    def period(self) -> float:
        """T = 2 pi / omega (OS), infinite in SS [time]."""
        return 2.0 * math.pi / self.omega if self.is_oscillatory else math.inf

    @property
    def reference_rate(self) -> float:
        """gamma0 omega (OS), gamma_dot (SS) or sigma / mu_f (imposed stress) [1/time]."""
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
