"""The simulation state: particle arrays, contact history, neighbour-list bookkeeping.

Everything every integrator needs for an exact restart lives here (positions and
velocities at the current time, the Verlet list in its order with each pair's
tangential spring and frictional flag, and the list's displacement bookkeeping); what
only one scheme needs (accelerations, its next step, warm starts) is that integrator's
own checkpoint fields. :meth:`State.to_arrays` / :meth:`State.from_arrays` turn it into
the flat dictionary a checkpoint stores.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from rheodem.model.neighbors import build_pairs
from rheodem.model.system import System

_INT_FIELDS = ("step", "rebuilds", "segment")
_FLOAT_FIELDS = ("time", "max_nonaffine", "strain_travel", "strain_total", "strain", "rate", "segment_t0",
                 "segment_strain0", "segment_clock0")
#: Fields added in rheodem 0.3 (a checkpoint without them is of a steady or oscillatory run).
_NEW_FIELDS = ("strain", "rate", "segment", "segment_t0", "segment_strain0", "segment_clock0")


@dataclass
class State:
    """Arrays of a run at time ``time``. Units: a, mu_f, time of the configured rate.

    Attributes:
        step: steps taken so far (a count; the clock is ``time``).
        time: t [time].
        position: (N, 3) in ``[0, L)`` (Lees–Edwards wrapped).
        velocity, omega: (N, 3) translational [a/time] and angular [1/time] velocities at
            ``time`` (overdamped: the solution of the force balance at ``time``).
        unwrapped: (N, 3) continuous lab-frame trajectory.
        pair_i, pair_j: Verlet list (int32, i < j, sorted).
        xi: (P, 3) committed tangential spring stretch; frictional: (P,) int8 flags.
        nonaffine: (N, 3) non-affine displacement since the last list build.
        max_nonaffine, strain_travel: list-validity bookkeeping.
        strain_total: integral of |gamma_dot| dt since t = 0.
        rebuilds: neighbour-list builds so far.
        strain: the Lees–Edwards strain gamma(t) (unwrapped), and rate: gamma_dot(t) of the
            last solve; kept by the overdamped integrator (under imposed stress the strain
            is integrated, not a function of time, and the rate is solved).
        segment, segment_t0, segment_strain0, segment_clock0: the current protocol segment
            (:mod:`rheodem.protocol.schedule`) and where it started: time, strain, and the value of its
            clock (time, or strain_total for a strain-limited segment under imposed stress).
    """

    step: int
    time: float
    position: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    unwrapped: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    xi: np.ndarray
    frictional: np.ndarray
    nonaffine: np.ndarray
    max_nonaffine: float = 0.0
    strain_travel: float = 0.0
    strain_total: float = 0.0
    rebuilds: int = 0
    strain: float = 0.0
    rate: float = 0.0
    segment: int = 0
    segment_t0: float = 0.0
    segment_strain0: float = 0.0
    segment_clock0: float = 0.0

    @property
    def n(self) -> int:
        return self.position.shape[0]

    @classmethod
    def initial(cls, system: System, rate0: float) -> "State":
        """Packing positions, affine velocities ``u = gamma_dot(0) (y - y0) e_x``, zero spins,
        a fresh Verlet list and no contact history (t = 0)."""
        pos = system.packing.positions.copy()
        n = len(pos)
        vel = np.zeros((n, 3))
        vel[:, 0] = rate0 * (pos[:, 1] - system.y0)
        b = system.box
        pi, pj = build_pairs(pos, system.radius, b.lx, b.ly, b.lz, 0.0, system.reach + system.skin)
        return cls(step=0, time=0.0, position=pos, velocity=vel, omega=np.zeros((n, 3)), unwrapped=pos.copy(),
                   pair_i=pi, pair_j=pj, xi=np.zeros((len(pi), 3)), frictional=np.zeros(len(pi), np.int8),
                   nonaffine=np.zeros((n, 3)), rate=float(rate0))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """All fields as arrays (scalars as 0-d arrays), for a checkpoint."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "State":
        kw = {}
        for f in fields(cls):
            if f.name not in arrays and f.name in _NEW_FIELDS:
                continue  # a checkpoint of rheodem 0.2: the defaults (one segment from t = 0)
            v = arrays[f.name]
            if f.name in _INT_FIELDS:
                kw[f.name] = int(v)
            elif f.name in _FLOAT_FIELDS:
                kw[f.name] = float(v)
            else:
                kw[f.name] = np.array(v)
        return cls(**kw)
