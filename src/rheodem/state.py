"""The simulation state: particle arrays, contact history, neighbour-list bookkeeping.

Everything needed for an exact restart lives here (positions, velocities,
accelerations, the Verlet list in its order with each pair's tangential spring
and frictional flag, and the list's displacement bookkeeping), so a checkpoint is
just this object's arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np


@dataclass
class State:
    """Arrays of a run at one step. Units: a, mu_f, time of the configured rate.

    Attributes:
        step: steps taken; t = step * dt.
        position: (N, 3) in ``[0, L)`` (Lees–Edwards wrapped).
        velocity, omega: (N, 3) translational [a/time] and angular [1/time] velocities.
        acceleration, angular_acceleration: (N, 3) of the last force evaluation.
        unwrapped: (N, 3) continuous lab-frame trajectory.
        pair_i, pair_j: Verlet list (int32, i < j, sorted).
        xi: (P, 3) committed tangential spring stretch; frictional: (P,) int8 flags.
        nonaffine: (N, 3) non-affine displacement since the last list build.
        max_nonaffine, strain_travel: list-validity bookkeeping.
        strain_total: integral of |gamma_dot| dt since t = 0.
        time: t (inertial: step * dt); dt_next: the overdamped integrator's next step.
        For the overdamped integrator ``velocity``/``omega`` are the last solved ones.
    """

    step: int
    position: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    acceleration: np.ndarray
    angular_acceleration: np.ndarray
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
    time: float = 0.0
    dt_next: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.position.shape[0]

    def save(self, path: str | Path, **meta) -> None:
        """Write the state atomically (temporary file, then rename) as ``.npz``."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        arrays.update({f"meta_{k}": np.asarray(v) for k, v in meta.items()})
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            import os
            os.fsync(fh.fileno())
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> tuple["State", dict]:
        with np.load(path) as data:
            kw = {}
            meta = {}
            for k in data.files:
                if k.startswith("meta_"):
                    meta[k[5:]] = data[k][()]
                else:
                    kw[k] = data[k]
        for k in ("step", "rebuilds"):
            kw[k] = int(kw[k])
        for k in ("max_nonaffine", "strain_travel", "strain_total", "time", "dt_next"):
            kw[k] = float(kw[k])
        return cls(**kw), meta
