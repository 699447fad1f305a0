"""Trajectory frames in GSD (HOOMD schema), with the Lees–Edwards strain as box tilt.

See docs/OUTPUTS.md for the frame contents. Frames are flushed as they are
written; on resume, frames after the checkpoint step are dropped by rewriting
the file with the frames that precede it.
"""

from __future__ import annotations

import json
from pathlib import Path

import gsd.hoomd
import numpy as np

from rheodem.box import Box


class TrajectoryWriter:
    """Writes GSD frames of the state."""

    def __init__(self, path: Path, box: Box, radii: np.ndarray, species: np.ndarray, header: dict | None = None):
        self.path = path
        self.header = header  # run metadata, stored with the first frame
        self.box = box
        self.radii = radii
        self.species = species
        self.types = [chr(ord("A") + k) for k in range(int(species.max()) + 1)]
        self._file = None

    def open(self, resume_step: int | None) -> None:
        if resume_step is not None and self.path.exists():
            kept = []
            with gsd.hoomd.open(self.path, "r") as old:
                for frame in old:
                    if frame.configuration.step <= resume_step:
                        kept.append(frame)
            tmp = self.path.with_name(self.path.name + ".tmp")
            with gsd.hoomd.open(tmp, "w") as new:
                for frame in kept:
                    new.append(frame)
            tmp.replace(self.path)
            self._file = gsd.hoomd.open(self.path, "r+")
        else:
            self._file = gsd.hoomd.open(self.path, "w")

    def write(self, step: int, position: np.ndarray, velocity: np.ndarray, omega: np.ndarray,
              unwrapped: np.ndarray, t: float, strain: float, strain_total: float, rate: float,
              cycle: float) -> None:
        gbox, centred = self.box.to_gsd(position, strain)
        frame = gsd.hoomd.Frame()
        frame.configuration.step = int(step)
        frame.configuration.box = gbox
        frame.configuration.dimensions = 3
        frame.particles.N = len(position)
        frame.particles.types = self.types
        frame.particles.typeid = self.species.astype(np.uint32)
        frame.particles.diameter = (2.0 * self.radii).astype(np.float32)
        frame.particles.position = centred.astype(np.float32)
        frame.particles.velocity = velocity.astype(np.float32)
        frame.log["particles/position64"] = centred
        frame.log["particles/angular_velocity"] = omega.copy()
        frame.log["particles/unwrapped_position"] = unwrapped.copy()
        for key, value in (("time", t), ("strain", strain), ("strain_total", strain_total),
                           ("rate", rate), ("cycle", cycle)):
            frame.log[f"rheodem/{key}"] = np.array([value], dtype=np.float64)
        if self.header is not None and len(self._file) == 0:
            # the resolved config, groups, version and seed travel with the trajectory:
            # json.loads(bytes(frame.log["rheodem/run_json"]))
            text = json.dumps(self.header, default=str).encode()
            frame.log["rheodem/run_json"] = np.frombuffer(text, dtype=np.uint8).copy()
        self._file.append(frame)
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
