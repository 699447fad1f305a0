"""Reading a run directory (``run.json``, ``stress.csv``, ``stress_tensors.csv``, ``trajectory.gsd``).

The format is the one of ``docs/OUTPUTS.md``. Files may be read while the run is
still writing them: an incomplete last CSV line is ignored, and frames are read
through :mod:`gsd.fl` chunk by chunk (a chunk missing from a frame falls back to
frame 0, as in the HOOMD schema).

Positions returned by :meth:`RunDir.snapshot` are in the rheodem frame: the GSD
``log/particles/position64`` (centred tilted cell) plus L/2, which is a Lees–Edwards
image of the simulation positions, so :func:`rheodem.model.neighbors.find_pairs` can be
used on them directly with the frame's strain.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from rheodem.model.box import Box

__all__ = ["RunDirError", "Snapshot", "RunDir", "CONTRIBUTIONS"]

#: Stress contributions of ``stress.csv`` (column ``sxy_<name>``), in budget order.
CONTRIBUTIONS: tuple[str, ...] = (
    "stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction",
)


class RunDirError(RuntimeError):
    """A run directory is missing, incomplete or not in the documented format."""


@dataclass(frozen=True)
class Snapshot:
    """One trajectory frame, ready for pair searches.

    Attributes:
        positions: ``(N, 3)`` float64 positions in the rheodem frame [a] (a Lees–Edwards
            image of ``[0, L)``).
        radii: ``(N,)`` radii [a] (GSD diameters / 2, snapped to the float64
            ``system.radii_species`` of run.json when they agree to 1e-6).
        box: the Lees–Edwards box.
        strain: unwrapped Lees–Edwards strain gamma(t) of the frame.
        time: simulation time [time]; strain_total: accumulated strain;
        cycle: ``t omega / 2 pi`` (OS), else 0; rate: gamma_dot(t) [1/time].
        unwrapped: ``(N, 3)`` continuous lab-frame positions [a] or None.
        index: frame index in the file.
    """

    positions: np.ndarray
    radii: np.ndarray
    box: Box
    strain: float
    time: float = 0.0
    strain_total: float = 0.0
    cycle: float = 0.0
    rate: float = 0.0
    unwrapped: np.ndarray | None = None
    index: int = 0


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a header + numeric rows CSV into ``{column: float64 array}``.

    A trailing line without its newline (a row being written) is dropped. Uses the
    multi-threaded pyarrow reader when installed (:func:`rheodem.analysis.cycles.read_stress_columns`).
    """
    from rheodem.analysis.cycles import read_stress_columns

    with path.open() as fh:
        header = fh.readline()
    if not header.strip():
        raise RunDirError(f"{path}: empty file (no header)")
    names = [c.strip() for c in header.split(",")]
    try:
        data = read_stress_columns(path, names)
    except ValueError as exc:
        raise RunDirError(f"{path}: not a numeric CSV ({exc})") from exc
    if set(data) != set(names):
        raise RunDirError(f"{path}: the header names {len(names)} columns, the rows do not match")
    return {n: data[n] for n in names}


class RunDir:
    """A run directory written by ``rheodem run``.

    Args:
        path: the directory.

    Raises:
        RunDirError: the directory or ``run.json`` / ``stress.csv`` is missing or unreadable.

    Attributes:
        path: the directory; meta: the parsed ``run.json``; stress: ``stress.csv``
        columns as float64 arrays.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise RunDirError(f"not a run directory: {self.path} does not exist or is not a directory")
        meta_path = self.path / "run.json"
        if not meta_path.is_file():
            raise RunDirError(f"{self.path}: no run.json (is this a rheodem run directory?)")
        try:
            self.meta: dict = json.loads(meta_path.read_text())
        except json.JSONDecodeError as exc:
            raise RunDirError(f"{meta_path}: invalid JSON ({exc})") from exc
        stress_path = self.path / "stress.csv"
        if not stress_path.is_file():
            raise RunDirError(f"{self.path}: no stress.csv (the run has not written any stress sample)")
        self.stress: dict[str, np.ndarray] = _read_csv(stress_path)
        for col in ("t", "strain", "strain_total", "rate", "sxy"):
            if col not in self.stress:
                raise RunDirError(f"{stress_path}: missing column '{col}'")
        if self.stress["t"].size == 0:
            raise RunDirError(f"{stress_path}: no stress samples yet")
        self._tensors: dict[str, np.ndarray] | None = None
        self._static: dict[str, np.ndarray] = {}

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    # ------------------------------------------------------------------ metadata
    @property
    def config(self) -> dict:
        return self.meta.get("config", {})

    @property
    def flow(self) -> str:
        """``"steady"``, ``"oscillatory"``, ``"stress"``, ``"reversal"`` or ``"sequence"``."""
        return str(self.config.get("flow", {}).get("type", "steady"))

    @property
    def oscillatory(self) -> bool:
        return self.flow == "oscillatory"

    @property
    def segmented(self) -> bool:
        """A stress, reversal or sequence run (a ``segment`` column, segments in run.json)."""
        return self.flow in ("stress", "reversal", "sequence")

    @property
    def segment_meta(self) -> list[dict]:
        """``run.json``'s description of the protocol's segments (``schedule.segments``)."""
        return list(self.meta.get("schedule", {}).get("segments") or [])

    @property
    def shear_stress(self) -> float | None:
        """The imposed shear stress of a stress run in code units mu_f/time (None otherwise)."""
        if self.flow != "stress":
            return None
        segs = self.segment_meta
        if segs and segs[0].get("shear_stress") is not None:
            return float(segs[0]["shear_stress"])
        v = self.config.get("flow", {}).get("shear_stress")
        return None if v is None else float(v)

    @property
    def shear_rate(self) -> float | None:
        """Steady shear rate [1/time] (None in OS)."""
        v = self.config.get("flow", {}).get("shear_rate")
        return None if v is None else float(v)

    @property
    def strain_amplitude(self) -> float | None:
        v = self.config.get("flow", {}).get("strain_amplitude")
        return None if v is None else float(v)

    @property
    def angular_frequency(self) -> float | None:
        v = self.config.get("flow", {}).get("angular_frequency")
        return None if v is None else float(v)

    @property
    def reference_rate(self) -> float:
        """gamma_dot (SS) or gamma0 omega (OS) [1/time]."""
        g = self.meta.get("groups", {}).get("reference_rate")
        if g is not None:
            return float(g)
        if self.oscillatory:
            return float(self.strain_amplitude) * float(self.angular_frequency)
        return float(self.shear_rate)

    @property
    def box(self) -> Box:
        b = self.meta.get("system", {}).get("box")
        if b is None:
            raise RunDirError(f"{self.path}/run.json: no system.box")
        return Box(float(b[0]), float(b[1]), float(b[2]))

    @property
    def n_particles(self) -> int:
        return int(self.meta.get("system", {}).get("n_particles", 0))

    @property
    def volume_fraction(self) -> float | None:
        v = self.meta.get("system", {}).get("volume_fraction")
        return None if v is None else float(v)

    @property
    def contributions(self) -> list[str]:
        """Contributions present in ``stress.csv`` (``sxy_<name>`` columns)."""
        named = [c for c in CONTRIBUTIONS if f"sxy_{c}" in self.stress]
        extra = sorted(k[4:] for k in self.stress if k.startswith("sxy_") and k[4:] not in CONTRIBUTIONS)
        return named + extra

    @property
    def tensors(self) -> dict[str, np.ndarray] | None:
        """``stress_tensors.csv`` columns, or None when absent."""
        if self._tensors is None:
            p = self.path / "stress_tensors.csv"
            if p.is_file():
                self._tensors = _read_csv(p)
        return self._tensors

    def budget_stress(self) -> dict[str, np.ndarray]:
        """``stress`` with each ``sxy_<c>`` replaced by the symmetrised ``(c_xy + c_yx)/2``.

        The logged total ``sxy`` is symmetrised, but the F r stresslets of contact
        (tangential) forces are not symmetric, so the raw ``sxy_<c>`` columns need not
        add up to ``sxy``; their symmetrised parts from ``stress_tensors.csv`` do, and
        are what the stress budget uses. Without ``stress_tensors.csv``, or when its rows
        do not match those of ``stress.csv``, the columns are returned unchanged.
        """
        out = dict(self.stress)
        t = self.tensors
        if t is None or "t" not in t or t["t"].size != out["t"].size:
            return out  # absent, or lagging behind the stress log while the run writes
        if "step" in t and "step" in out and not np.array_equal(t["step"], out["step"]):
            return out
        for c in self.contributions:
            if f"{c}_xy" in t and f"{c}_yx" in t:
                out[f"sxy_{c}"] = 0.5 * (t[f"{c}_xy"] + t[f"{c}_yx"])
        return out

    # ---------------------------------------------------------------- trajectory
    @property
    def trajectory_path(self) -> Path:
        return self.path / "trajectory.gsd"

    @property
    def has_trajectory(self) -> bool:
        return self.trajectory_path.is_file() and self.n_frames > 0

    @property
    def n_frames(self) -> int:
        if not self.trajectory_path.is_file():
            return 0
        import gsd.fl

        try:
            with gsd.fl.open(str(self.trajectory_path), "r") as f:
                return int(f.nframes)
        except (RuntimeError, OSError):
            return 0

    def frame_log(self, key: str) -> np.ndarray:
        """A scalar ``log/<key>`` (e.g. ``"rheodem/time"``) of every frame, ``(n_frames,)``."""
        import gsd.fl

        name = f"log/{key}"
        with gsd.fl.open(str(self.trajectory_path), "r") as f:
            out = np.full(f.nframes, math.nan)
            for k in range(f.nframes):
                if f.chunk_exists(frame=k, name=name):
                    out[k] = float(np.asarray(f.read_chunk(frame=k, name=name)).ravel()[0])
        return out

    @staticmethod
    def _chunk(f, k: int, name: str):
        if f.chunk_exists(frame=k, name=name):
            return f.read_chunk(frame=k, name=name)
        if f.chunk_exists(frame=0, name=name):
            return f.read_chunk(frame=0, name=name)
        return None

    def _exact_radii(self, radii: np.ndarray) -> np.ndarray:
        """Snap float32 GSD radii to the float64 ``system.radii_species`` of run.json (within 1e-6)."""
        species = self.meta.get("system", {}).get("radii_species")
        if not species:
            return radii
        sp = np.asarray(species, dtype=np.float64)
        k = np.argmin(np.abs(radii[:, None] - sp[None, :]), axis=1)  # few species: (N, S) is small
        near = sp[k]
        ok = np.abs(near - radii) <= 1e-6 * np.abs(near)
        return np.where(ok, near, radii)

    def snapshots(self, frames=None, unwrapped: bool = False) -> Iterator[Snapshot]:
        """Iterate over frames as :class:`Snapshot` objects.

        Args:
            frames: iterable of frame indices (default all).
            unwrapped: also read ``log/particles/unwrapped_position``.
        """
        import gsd.fl

        box = self.box
        half = 0.5 * box.lengths
        with gsd.fl.open(str(self.trajectory_path), "r") as f:
            idx = range(f.nframes) if frames is None else frames
            for k in idx:
                k = int(k)
                pos = self._chunk(f, k, "log/particles/position64")
                if pos is None:
                    pos = self._chunk(f, k, "particles/position")
                if pos is None:
                    raise RunDirError(f"{self.trajectory_path}: frame {k} has no positions")
                pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3) + half
                diam = self._chunk(f, k, "particles/diameter")
                radii = (np.full(pos.shape[0], 1.0) if diam is None
                         else self._exact_radii(0.5 * np.asarray(diam, dtype=np.float64)))

                def scalar(name: str, default: float = 0.0) -> float:
                    v = self._chunk(f, k, f"log/rheodem/{name}")
                    return default if v is None else float(np.asarray(v).ravel()[0])

                strain = scalar("strain", math.nan)
                if not math.isfinite(strain):
                    bx = self._chunk(f, k, "configuration/box")
                    strain = 0.0 if bx is None else float(bx[3])
                unw = None
                if unwrapped:
                    u = self._chunk(f, k, "log/particles/unwrapped_position")
                    unw = None if u is None else np.asarray(u, dtype=np.float64).reshape(-1, 3)
                yield Snapshot(pos, radii, box, strain, scalar("time"), scalar("strain_total"),
                               scalar("cycle"), scalar("rate"), unw, k)

    def snapshot(self, index: int, unwrapped: bool = False) -> Snapshot:
        """One frame (negative indices count from the end)."""
        n = self.n_frames
        if n == 0:
            raise RunDirError(f"{self.path}: no trajectory frames")
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"frame {index} out of range (0..{n - 1})")
        return next(self.snapshots([index], unwrapped=unwrapped))

    def frame_times(self) -> np.ndarray:
        """``log/rheodem/time`` of every frame [time]."""
        return self.frame_log("rheodem/time")
