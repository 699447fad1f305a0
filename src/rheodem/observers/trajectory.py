"""Trajectory frames in GSD (HOOMD schema), with the Lees–Edwards strain as box tilt.

See docs/OUTPUTS.md for the frame contents. Frames are appended and flushed as they
are written (GSD indexes a frame only once it is complete, so a kill or a full disk
leaves at most an unindexed partial frame). On resume the file has already been cut
back to the checkpoint by :func:`rheodem.storage.integrity.repair_outputs`; :meth:`open` then
appends to it (``"r+"``), without copying it. Write failures (disk full, read-only)
raise :class:`rheodem.storage.safeio.OutputError` naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import gsd.hoomd
import numpy as np

from rheodem.model.box import Box
from rheodem.storage.safeio import guard_output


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
        #: Time of the last frame in the file (None: no frame yet).
        self.last_time: float | None = None
        #: Frames in the file (for the checkpoint's record).
        self.frames = 0

    def open(self, resume: bool = False) -> None:
        """Fresh run: create the file. Resume: append to the repaired file (its frames all
        lie at or before the checkpoint), or start a fresh one if it is missing (moved
        aside). :attr:`frames` and :attr:`last_time` describe what the file holds.

        Raises:
            OutputError: the file cannot be written.
        """
        with guard_output(self.path):
            if resume and self.path.exists():
                self._file = gsd.hoomd.open(self.path, "r+")
                self.frames = len(self._file)
                self.last_time = None
                if self.frames:
                    log = self._file[self.frames - 1].log
                    self.last_time = float(log["rheodem/time"][0]) if "rheodem/time" in log else None
            else:
                self._file = gsd.hoomd.open(self.path, "w")
                self.frames = 0
                self.last_time = None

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
        with guard_output(self.path):
            self._file.append(frame)
            self._file.flush()
        self.frames += 1
        self.last_time = float(t)

    def close(self) -> None:
        """Close the file (flushes GSD's index).

        Raises:
            OutputError: the final flush cannot be written.
        """
        if self._file is not None:
            f, self._file = self._file, None
            with guard_output(self.path):
                f.close()
