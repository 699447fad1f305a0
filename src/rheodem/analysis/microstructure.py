"""Microstructure of a trajectory: surface gaps, fabric, overlaps, displacements.

Conventions (MODEL.md): pair vector ``r = r_j - r_i`` under the Lees–Edwards
minimum image, surface gap ``h = |r| - a_i - a_j`` (negative on overlap), harmonic
mean radius ``abar = 2 a_i a_j / (a_i + a_j)``. Lengths in units of the small radius
a. Pairs come from :func:`rheodem.model.neighbors.find_pairs`; each compute accepts
precomputed :class:`Pairs` (``pairs=``) so that one pair search per frame serves all
measures (pairs found with a larger gap cutoff are filtered down).

- :class:`GapDistribution` -- pooled histogram of gaps of interacting pairs and its
  median <h>.
- :func:`adhesive_force_scale`, :func:`relative_shear_rate` -- F_a and Sr = b rate / F.
- :class:`Fabric` -- <n n> and <r r> over interacting pairs per frame; the xy
  component at zero strain.
- :class:`ContactStatistics` -- mean overlap of contacting pairs and contact number.
- :class:`MeanSquareDisplacement` -- MSD between frames (stroboscopic in OS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.rundir import Snapshot
from rheodem.analysis.statistics import BlockAverage, block_average
from rheodem.model.neighbors import find_pairs

__all__ = [
    "Pairs", "pairs_of", "GapDistribution", "Fabric", "ContactStatistics", "MeanSquareDisplacement",
    "adhesive_force_scale", "relative_shear_rate",
]


@dataclass(frozen=True)
class Pairs:
    """Pairs of one frame with surface gap ``h < gap_cutoff``.

    Attributes:
        i, j: ``(P,)`` particle indices (i < j); r: ``(P, 3)`` minimum-image ``r_j - r_i``
        [a]; h: ``(P,)`` surface gaps [a]; abar: ``(P,)`` harmonic mean radii [a];
        gap_cutoff: the cutoff used [a]; n_particles: N.
    """

    i: np.ndarray
    j: np.ndarray
    r: np.ndarray
    h: np.ndarray
    abar: np.ndarray
    gap_cutoff: float
    n_particles: int

    def within(self, gap_cutoff: float) -> "Pairs":
        """The subset with ``h < gap_cutoff`` (must not exceed the cutoff used)."""
        if gap_cutoff > self.gap_cutoff * (1 + 1e-12):
            raise ValueError(f"pairs were searched up to h < {self.gap_cutoff}, not {gap_cutoff}")
        if gap_cutoff >= self.gap_cutoff:
            return self
        k = self.h < gap_cutoff
        return Pairs(self.i[k], self.j[k], self.r[k], self.h[k], self.abar[k], float(gap_cutoff),
                     self.n_particles)


def pairs_of(snapshot: Snapshot, gap_cutoff: float) -> Pairs:
    """All pairs of a frame with surface gap ``h < gap_cutoff`` [a] (Lees–Edwards minimum image)."""
    i, j, r, h = find_pairs(snapshot.positions, snapshot.radii, snapshot.box, snapshot.strain, gap_cutoff)
    ai, aj = snapshot.radii[i], snapshot.radii[j]
    return Pairs(i, j, r, h, 2.0 * ai * aj / (ai + aj), float(gap_cutoff), int(snapshot.radii.size))


def _frame_pairs(snapshots: Sequence[Snapshot], pairs: Sequence[Pairs] | None, cutoff: float) -> list[Pairs]:
    if pairs is None:
        return [pairs_of(s, cutoff) for s in snapshots]
    if len(pairs) != len(snapshots):
        raise ValueError("pairs must have one entry per snapshot")
    return [p.within(cutoff) for p in pairs]


def adhesive_force_scale(hamaker: float, median_gap: float, epsilon: float, abar: float = 1.0) -> float:
    """Adhesive force scale ``F_a = A abar / (12 <h>^2 + 12 eps^2)`` [force].

    Args:
        hamaker: Hamaker constant A [force x length].
        median_gap: <h>, median surface gap of interacting pairs [a] (a negative median,
            i.e. most pairs overlapping, is set to 0 as the force law does).
        epsilon: regularisation as a fraction of abar (config ``attraction.epsilon``);
            eps = epsilon x abar.
        abar: harmonic mean radius of the pairs [a] (1 for the monodisperse case).
    """
    h = max(float(median_gap), 0.0)
    eps = float(epsilon) * float(abar)
    return float(hamaker) * float(abar) / (12.0 * h * h + 12.0 * eps * eps)


def relative_shear_rate(force: float, reference_rate: float, prefactor: float = 1e-3,
                        radius: float = 1.0, viscosity: float = 1.0) -> float:
    """Relative shear rate ``Sr = b rate / F`` with ``b = 6 pi mu a^2 c`` (MODEL.md).

    Args:
        force: force scale F_r or F_a [force].
        reference_rate: gamma_dot (SS) or gamma0 omega (OS) [1/time].
        prefactor: c (1e-3). radius: a [a]. viscosity: mu_f.
    """
    b = 6.0 * math.pi * viscosity * radius**2 * prefactor
    return b * float(reference_rate) / float(force)


# ----------------------------------------------------------------------------- gaps
class GapDistribution(Compute):
    """Surface-gap distribution of interacting pairs, pooled over frames.

    Every pair with ``h < gap_cutoff`` in every frame counts once. The histogram has
    ``bins`` equal bins on ``[0, gap_cutoff)`` plus one bin of the same width just
    below 0 that holds all overlapping pairs (h < 0, clipped), as the left-most bin
    of the paper's Fig. 4. The median <h> is of the raw gaps (overlaps negative).

    Args:
        gap_cutoff: largest gap of an interacting pair [a] (0.2).
        bins: number of bins on [0, gap_cutoff) (40).
    """

    def __init__(self, gap_cutoff: float = 0.2, bins: int = 40):
        if not gap_cutoff > 0:
            raise ValueError("gap_cutoff must be > 0")
        if bins < 1:
            raise ValueError("bins must be >= 1")
        self.gap_cutoff = float(gap_cutoff)
        self.bins = int(bins)

    def _settings(self):
        return {"gap_cutoff": self.gap_cutoff, "bins": self.bins}

    def compute(self, snapshots: Sequence[Snapshot], pairs: Sequence[Pairs] | None = None) -> "GapDistribution":
        """Pool the gaps of ``snapshots`` (a sequence of frames, or one :class:`Snapshot`)."""
        if isinstance(snapshots, Snapshot):
            snapshots = [snapshots]
            pairs = None if pairs is None else [pairs] if isinstance(pairs, Pairs) else pairs
        fp = _frame_pairs(snapshots, pairs, self.gap_cutoff)
        self._h = np.concatenate([p.h for p in fp]) if fp else np.empty(0)
        self._abar = np.concatenate([p.abar for p in fp]) if fp else np.empty(0)
        self._n_per_frame = np.array([p.h.size for p in fp], dtype=np.int64)
        self._n_frames = len(fp)
        width = self.gap_cutoff / self.bins
        self._edges = np.linspace(-width, self.gap_cutoff, self.bins + 2)
        clipped = np.clip(self._h, -0.5 * width, None)
        self._hist = np.histogram(clipped, bins=self._edges)[0]
        self._mark_computed()
        return self

    @computed_property
    def gaps(self) -> np.ndarray:
        """All pooled gaps [a]."""
        return self._h

    @computed_property
    def abar(self) -> np.ndarray:
        """Harmonic mean radius of each pooled pair [a]."""
        return self._abar

    @computed_property
    def median_gap(self) -> float:
        """<h>, the median gap of the pooled pairs [a] (nan without pairs)."""
        return float(np.median(self._h)) if self._h.size else math.nan

    @computed_property
    def median_abar(self) -> float:
        """Median harmonic-mean radius of the pooled pairs [a] (used for F_a)."""
        return float(np.median(self._abar)) if self._abar.size else math.nan

    @computed_property
    def bin_edges(self) -> np.ndarray:
        return self._edges

    @computed_property
    def bin_centers(self) -> np.ndarray:
        return 0.5 * (self._edges[1:] + self._edges[:-1])

    @computed_property
    def histogram(self) -> np.ndarray:
        """Pair counts per bin, pooled over frames (first bin: overlapping pairs)."""
        return self._hist

    @computed_property
    def pairs_per_frame(self) -> np.ndarray:
        """Number of interacting pairs in each frame."""
        return self._n_per_frame

    @computed_property
    def n_frames(self) -> int:
        return self._n_frames


# --------------------------------------------------------------------------- fabric
class Fabric(Compute):
    """Fabric tensors over interacting pairs, per frame.

    ``nn = <n n>`` (n = r/|r|, trace 1; isotropic: I/3) and ``rr = <r r>`` [a^2],
    averaged over the pairs with ``h < gap_cutoff`` of each frame. In OS the xy
    component at the zero-strain phases (gamma = 0, e.g. the frames at every cycle
    start) is ~0 in absorbing states.

    Args:
        gap_cutoff: largest gap of an interacting pair [a] (0.2).
        zero_strain_tol: frames with ``|gamma| <= zero_strain_tol`` count as zero strain.
    """

    def __init__(self, gap_cutoff: float = 0.2, zero_strain_tol: float = 1e-6):
        if not gap_cutoff > 0:
            raise ValueError("gap_cutoff must be > 0")
        self.gap_cutoff = float(gap_cutoff)
        self.zero_strain_tol = float(zero_strain_tol)

    def _settings(self):
        return {"gap_cutoff": self.gap_cutoff, "zero_strain_tol": self.zero_strain_tol}

    def compute(self, snapshots: Sequence[Snapshot], pairs: Sequence[Pairs] | None = None) -> "Fabric":
        if isinstance(snapshots, Snapshot):
            snapshots = [snapshots]
            pairs = None if pairs is None else [pairs] if isinstance(pairs, Pairs) else pairs
        fp = _frame_pairs(snapshots, pairs, self.gap_cutoff)
        f = len(fp)
        self._rr = np.full((f, 3, 3), math.nan)
        self._nn = np.full((f, 3, 3), math.nan)
        for k, p in enumerate(fp):  # loop over frames; pairs are vectorised
            if p.h.size:
                r = p.r
                self._rr[k] = np.einsum("pi,pj->ij", r, r) / r.shape[0]
                n = r / np.linalg.norm(r, axis=1)[:, None]
                self._nn[k] = np.einsum("pi,pj->ij", n, n) / r.shape[0]
        self._strain = np.array([s.strain for s in snapshots], dtype=np.float64)
        self._n_pairs = np.array([p.h.size for p in fp], dtype=np.int64)
        self._mark_computed()
        return self

    @computed_property
    def rr(self) -> np.ndarray:
        """``(F, 3, 3)`` <r r> of each frame [a^2] (nan without pairs)."""
        return self._rr

    @computed_property
    def nn(self) -> np.ndarray:
        """``(F, 3, 3)`` <n n> of each frame (dimensionless)."""
        return self._nn

    @computed_property
    def strain(self) -> np.ndarray:
        """Lees–Edwards strain of each frame."""
        return self._strain

    @computed_property
    def mean_nn(self) -> np.ndarray:
        """<n n> averaged over frames (pair-weighted)."""
        w = self._n_pairs.astype(np.float64)
        ok = w > 0
        if not ok.any():
            return np.full((3, 3), math.nan)
        return np.einsum("f,fij->ij", w[ok], self._nn[ok]) / w[ok].sum()

    @computed_property
    def mean_rr(self) -> np.ndarray:
        """<r r> averaged over frames (pair-weighted) [a^2]."""
        w = self._n_pairs.astype(np.float64)
        ok = w > 0
        if not ok.any():
            return np.full((3, 3), math.nan)
        return np.einsum("f,fij->ij", w[ok], self._rr[ok]) / w[ok].sum()

    @computed_property
    def zero_strain(self) -> np.ndarray:
        """Boolean mask of the frames at zero strain."""
        return (np.abs(self._strain) <= self.zero_strain_tol) & (self._n_pairs > 0)

    @computed_property
    def xy_at_zero_strain(self) -> BlockAverage | None:
        """<n_x n_y> over the zero-strain frames, mean and error (None if there are none)."""
        m = self.zero_strain
        if not m.any():
            return None
        return block_average(self._nn[m, 0, 1])

    @computed_property
    def rr_xy_at_zero_strain(self) -> BlockAverage | None:
        """<r_x r_y> over the zero-strain frames [a^2] (None if there are none)."""
        m = self.zero_strain
        if not m.any():
            return None
        return block_average(self._rr[m, 0, 1])


# ------------------------------------------------------------------------- contacts
class ContactStatistics(Compute):
    """Overlaps and contact numbers.

    A contact is a pair with ``h < 0``; its overlap is ``-h`` [a]. The contact number
    of a frame is ``Z = 2 N_contacts / N``; the interacting-pair number
    ``2 N_pairs / N`` counts pairs with ``h < gap_cutoff``.

    Args:
        gap_cutoff: interaction range for the pair number [a] (0.2).
    """

    def __init__(self, gap_cutoff: float = 0.2):
        self.gap_cutoff = float(gap_cutoff)

    def _settings(self):
        return {"gap_cutoff": self.gap_cutoff}

    def compute(self, snapshots: Sequence[Snapshot], pairs: Sequence[Pairs] | None = None) -> "ContactStatistics":
        if isinstance(snapshots, Snapshot):
            snapshots = [snapshots]
            pairs = None if pairs is None else [pairs] if isinstance(pairs, Pairs) else pairs
        fp = _frame_pairs(snapshots, pairs, max(self.gap_cutoff, 1e-300))
        ov = [-p.h[p.h < 0] for p in fp]
        self._overlaps = np.concatenate(ov) if ov else np.empty(0)
        n = np.array([p.n_particles for p in fp], dtype=np.float64)
        self._z = 2.0 * np.array([o.size for o in ov], dtype=np.float64) / n
        self._zp = 2.0 * np.array([p.h.size for p in fp], dtype=np.float64) / n
        self._mark_computed()
        return self

    @computed_property
    def overlaps(self) -> np.ndarray:
        """Pooled overlaps -h > 0 of all contacts [a]."""
        return self._overlaps

    @computed_property
    def mean_overlap(self) -> float:
        """Mean overlap of contacting pairs [a] (0 when there is no contact)."""
        return float(self._overlaps.mean()) if self._overlaps.size else 0.0

    @computed_property
    def max_overlap(self) -> float:
        return float(self._overlaps.max()) if self._overlaps.size else 0.0

    @computed_property
    def contact_number(self) -> np.ndarray:
        """Z = 2 N_contacts / N per frame."""
        return self._z

    @computed_property
    def mean_contact_number(self) -> float:
        return float(self._z.mean()) if self._z.size else math.nan

    @computed_property
    def pair_number(self) -> np.ndarray:
        """2 N_pairs(h < gap_cutoff) / N per frame."""
        return self._zp


# ----------------------------------------------------------------------------- MSD
class MeanSquareDisplacement(Compute):
    """Mean-square displacement between frames, averaged over particles and time origins.

    ``MSD(m) = < |x_i(k + m) - x_i(k) - (X(k + m) - X(k))|^2 >_{i,k}`` over the chosen
    Cartesian directions, with X the centre of mass (its drift is removed). Frames must
    be equally spaced (e.g. one per cycle: the stroboscopic MSD of OS, where the affine
    displacement vanishes over whole cycles; or uniform in strain in SS, using only
    the gradient and vorticity directions y, z, which carry no affine motion). The
    time-origin average uses the FFT algorithm (as freud's ``MSD`` in window mode).

    A state is called ``reversible`` when the displacement per lag of one frame is
    below ``reversible_threshold`` [a^2] (default 1e-3, rms 0.03 a).

    Args:
        dims: Cartesian directions included, e.g. ``(0, 1, 2)`` or ``(1, 2)``.
        reversible_threshold: MSD per frame lag below which the state is reversible [a^2].
    """

    def __init__(self, dims: Sequence[int] = (0, 1, 2), reversible_threshold: float = 1e-3):
        dims = tuple(int(d) for d in dims)
        if not dims or any(d not in (0, 1, 2) for d in dims) or len(set(dims)) != len(dims):
            raise ValueError("dims must be distinct directions among 0, 1, 2")
        self.dims = dims
        self.reversible_threshold = float(reversible_threshold)

    def _settings(self):
        return {"dims": self.dims, "reversible_threshold": self.reversible_threshold}

    def compute(self, positions: np.ndarray, lag_unit: float = 1.0) -> "MeanSquareDisplacement":
        """Args:
            positions: ``(F, N, 3)`` unwrapped positions [a] of equally spaced frames.
            lag_unit: spacing of the frames in the unit wanted for :attr:`lags`
                (1 = cycles for stroboscopic frames; strain per frame in SS).
        """
        x = np.asarray(positions, dtype=np.float64)
        if x.ndim != 3 or x.shape[2] != 3:
            raise ValueError("positions must be (F, N, 3)")
        f = x.shape[0]
        if f < 2:
            raise ValueError("MSD needs at least two frames")
        x = x[:, :, list(self.dims)]
        x = x - x.mean(axis=1, keepdims=True)  # remove centre-of-mass drift
        # S1(m) = 1/(F-m) sum_k (|x_{k+m}|^2 + |x_k|^2); S2(m) = 1/(F-m) sum_k x_k . x_{k+m}
        d = (x * x).sum(axis=2)  # (F, N)
        dpad = np.concatenate([d, np.zeros((1, d.shape[1]))])
        q = 2.0 * d.sum(axis=0)
        s1 = np.empty((f, d.shape[1]))
        for m in range(f):  # O(F) vector updates (not a loop over particles)
            q = q - dpad[m - 1] - dpad[f - m] if m > 0 else q
            s1[m] = q / (f - m)
        nfft = 1 << (2 * f - 1).bit_length()
        ft = np.fft.rfft(x, nfft, axis=0)
        ac = np.fft.irfft(ft * np.conj(ft), nfft, axis=0)[:f].sum(axis=2)
        s2 = ac / (f - np.arange(f))[:, None]
        msd = (s1 - 2.0 * s2).mean(axis=1)
        msd[0] = 0.0
        self._msd = np.maximum(msd, 0.0)
        self._lags = np.arange(f) * float(lag_unit)
        self._mark_computed()
        return self

    @computed_property
    def lags(self) -> np.ndarray:
        """Lag of each MSD value (frames x lag_unit)."""
        return self._lags

    @computed_property
    def msd(self) -> np.ndarray:
        """MSD at each lag [a^2] (msd[0] = 0)."""
        return self._msd

    @computed_property
    def msd_one_lag(self) -> float:
        """MSD over one frame spacing (one cycle when stroboscopic) [a^2]."""
        return float(self._msd[1])

    @computed_property
    def reversible(self) -> bool:
        """True when :attr:`msd_one_lag` is below the threshold."""
        return bool(self._msd[1] < self.reversible_threshold)

    @computed_property
    def diffusivity(self) -> float:
        """Slope of MSD vs lag for lags F/4 .. F/2 (least squares), / (2 x number of dims) [a^2 per lag unit]."""
        f = self._msd.size
        lo = max(1, f // 4)
        hi = max(lo + 2, f // 2 + 1)
        lags, msd = self._lags[lo:hi], self._msd[lo:hi]
        if lags.size < 2:
            lags, msd = self._lags[:2], self._msd[:2]
        slope = np.polyfit(lags, msd, 1)[0]
        return float(slope / (2 * len(self.dims)))
