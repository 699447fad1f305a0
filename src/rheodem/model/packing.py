"""Initial configurations: random non-overlapping packings and the LF_DEM/HLGD file format.

Random packings: spheres are placed uniformly at random in the cubic box of the
requested volume fraction, then overlaps are removed by repeated pairwise
pushes (each overlapping pair is moved apart along its normal, shared in
proportion to the other sphere's volume) on a Verlet list, until no pair
overlaps; a few hard-sphere Monte Carlo sweeps then remove the excess of
touching pairs the pushes leave. Below random close packing (~0.64) this
converges fast; it is reproducible from the seed.

File format (as the seed files published with the authors' code): two ``#``
header lines, the second ``# np1 np2 phi Lx Ly Lz phi1 phi2 disp``, then one line
``x y z radius`` per sphere.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from rheodem.model.box import Box, minimum_image
from rheodem.model.neighbors import build_pairs


@dataclass
class Packing:
    """Positions [a] in ``[0, L)^3``, radii [a] and the box."""

    positions: np.ndarray
    radii: np.ndarray
    box: Box
    source: str

    @property
    def volume_fraction(self) -> float:
        return float((4.0 / 3.0) * np.pi * np.sum(self.radii**3) / self.box.volume)


def bidisperse_counts(n: int, size_ratio: float, large_volume_share: float) -> tuple[int, int]:
    """Numbers of small and large spheres (radii 1 and ``size_ratio``) for a volume share."""
    if size_ratio == 1.0:
        return n, 0
    s = large_volume_share
    n_large = int(np.floor(n * s / (size_ratio**3 * (1.0 - s) + s) + 0.5))
    return n - n_large, n_large


@nb.njit(cache=True)
def _push_apart(pos, radius, pi, pj, lx, ly, lz, target_gap):
    """One Jacobi sweep of overlap removal; returns the largest overlap found."""
    n = pos.shape[0]
    disp = np.zeros((n, 3))
    worst = 0.0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        dx, dy, dz, k = minimum_image(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1],
                                      pos[j, 2] - pos[i, 2], lx, ly, lz, 0.0)
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        ov = radius[i] + radius[j] + target_gap - d
        if ov > 0.0:
            if ov - target_gap > worst:
                worst = ov - target_gap
            if d < 1e-12:  # coincident centres: push along x
                dx, dy, dz, d = 1.0, 0.0, 0.0, 1.0
            vi = radius[i] ** 3
            vj = radius[j] ** 3
            wi = vj / (vi + vj)
            wj = vi / (vi + vj)
            s = 0.5 * ov / d  # half the overlap: Jacobi sweeps overshoot otherwise
            disp[i, 0] -= wi * s * dx
            disp[i, 1] -= wi * s * dy
            disp[i, 2] -= wi * s * dz
            disp[j, 0] += wj * s * dx
            disp[j, 1] += wj * s * dy
            disp[j, 2] += wj * s * dz
    maxd = 0.0
    for i in range(n):
        for c in range(3):
            pos[i, c] += disp[i, c]
        m = disp[i, 0] ** 2 + disp[i, 1] ** 2 + disp[i, 2] ** 2
        if m > maxd:
            maxd = m
    for i in range(n):
        pos[i, 0] -= lx * np.floor(pos[i, 0] / lx)
        pos[i, 1] -= ly * np.floor(pos[i, 1] / ly)
        pos[i, 2] -= lz * np.floor(pos[i, 2] / lz)
    return worst, np.sqrt(maxd)


@nb.njit(cache=True)
def _hard_sphere_sweeps(pos, radius, lx, ly, lz, skin, steps, accept_draws):
    """Metropolis sweeps of hard spheres (a move is accepted when it creates no overlap).

    ``steps`` (sweeps, N, 3) are trial displacements; the list is rebuilt when any
    sphere has moved more than half the skin. Returns the acceptance ratio.
    """
    n = pos.shape[0]
    accepted = 0
    tried = 0
    ref = pos.copy()
    pi, pj = build_pairs(pos, radius, lx, ly, lz, 0.0, skin)
    # neighbour rows (both directions) from the half list
    for sweep in range(steps.shape[0]):
        deg = np.zeros(n + 1, np.int64)
        for p in range(pi.shape[0]):
            deg[pi[p] + 1] += 1
            deg[pj[p] + 1] += 1
        for i in range(n):
            deg[i + 1] += deg[i]
        nbr = np.empty(deg[n], np.int64)
        fill = deg[:-1].copy()
        for p in range(pi.shape[0]):
            nbr[fill[pi[p]]] = pj[p]
            fill[pi[p]] += 1
            nbr[fill[pj[p]]] = pi[p]
            fill[pj[p]] += 1
        for i in range(n):
            tried += 1
            tx = pos[i, 0] + steps[sweep, i, 0]
            ty = pos[i, 1] + steps[sweep, i, 1]
            tz = pos[i, 2] + steps[sweep, i, 2]
            # stay within half a skin of the reference so the list remains valid
            ex = tx - ref[i, 0]
            ey = ty - ref[i, 1]
            ez = tz - ref[i, 2]
            if ex * ex + ey * ey + ez * ez > 0.25 * skin * skin:
                continue
            ok = True
            for m in range(deg[i], deg[i + 1]):
                j = nbr[m]
                dx, dy, dz, k = minimum_image(pos[j, 0] - tx, pos[j, 1] - ty, pos[j, 2] - tz, lx, ly, lz, 0.0)
                rc = radius[i] + radius[j]
                if dx * dx + dy * dy + dz * dz < rc * rc:
                    ok = False
                    break
            if ok:
                pos[i, 0] = tx
                pos[i, 1] = ty
                pos[i, 2] = tz
                accepted += 1
        # refresh the list and the reference once per sweep
        for i in range(n):
            pos[i, 0] -= lx * np.floor(pos[i, 0] / lx)
            pos[i, 1] -= ly * np.floor(pos[i, 1] / ly)
            pos[i, 2] -= lz * np.floor(pos[i, 2] / lz)
        ref[:, :] = pos
        pi, pj = build_pairs(pos, radius, lx, ly, lz, 0.0, skin)
    return accepted / max(tried, 1)


def random_packing(n: int, volume_fraction: float, size_ratio: float = 1.0,
                   large_volume_share: float = 0.5, seed: int = 1,
                   max_sweeps: int = 20000, mc_sweeps: int = 100) -> Packing:
    """Random non-overlapping mono- or bidisperse packing in a cubic box.

    Args:
        n: number of spheres.
        volume_fraction: phi (up to about 0.6).
        size_ratio: large/small radius ratio (small radius 1).
        large_volume_share: share of the solid volume in large spheres.
        seed: random seed; the same seed gives the same packing.
        mc_sweeps: hard-sphere Monte Carlo sweeps after the overlaps are gone.
    """
    n_small, n_large = bidisperse_counts(n, size_ratio, large_volume_share)
    radii = np.concatenate([np.ones(n_small), np.full(n_large, float(size_ratio))])
    vol = (4.0 / 3.0) * np.pi * np.sum(radii**3)
    length = (vol / volume_fraction) ** (1.0 / 3.0)
    box = Box(length, length, length)
    if 2.0 * (2.0 * radii.max()) > length:
        raise ValueError(f"system: box edge {length:.3g} too small for spheres of radius {radii.max()} "
                         "(increase n_particles)")
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, length, size=(n, 3))
    rng.shuffle(radii)  # mix species so that index order carries no size information
    # a tiny target gap keeps pairs strictly apart after rounding
    target_gap = 1e-6
    skin = 0.25
    sweeps = 0
    while sweeps < max_sweeps:
        pi, pj = build_pairs(pos, radii, length, length, length, 0.0, skin)
        moved = 0.0
        for _ in range(50):
            worst, step = _push_apart(pos, radii, pi, pj, length, length, length, target_gap)
            sweeps += 1
            moved += step
            if worst <= 0.0 or moved > 0.5 * skin:
                break
        if worst <= 0.0 and moved <= 0.5 * skin:
            # confirm with a fresh list
            pi, pj = build_pairs(pos, radii, length, length, length, 0.0, 0.0)
            if len(pi) == 0:
                # hard-sphere Monte Carlo removes the excess of touching pairs the
                # pushes leave behind (an equilibrium-like gap distribution)
                step = 0.05
                acc = 0.0
                for _ in range(0, mc_sweeps, 10):  # blocks of 10 sweeps, step tuned to ~30-50 % acceptance
                    trials = rng.uniform(-step, step, size=(10, n, 3))
                    acc = _hard_sphere_sweeps(pos, radii, length, length, length, max(4.0 * step, 0.2),
                                              trials, None)
                    step = step * 1.5 if acc > 0.5 else (step / 1.5 if acc < 0.3 else step)
                    step = min(step, 0.5)
                return Packing(pos, radii, box, f"random packing (seed {seed}, {sweeps} push sweeps, "
                                                f"{mc_sweeps} hard-sphere MC sweeps, last acceptance {acc:.2f})")
    raise RuntimeError(f"random_packing: overlaps remain after {max_sweeps} sweeps at phi = {volume_fraction}")


#: Named axis conventions of configuration files -> the file axes that become rheodem's
#: (x = flow, y = gradient, z = vorticity).
AXIS_CONVENTIONS = {
    "hlgd": "yzx",     # Ge & Brandt's HLGD code (the paper's seed files): flow y, gradient z, vorticity x
    "lfdem": "xzy",    # LF_DEM: flow x, gradient z, vorticity y
    "rheodem": "xyz",  # rheodem's own: flow x, gradient y, vorticity z
}
AXIS_PERMUTATIONS = ("xyz", "xzy", "yxz", "yzx", "zxy", "zyx")


def axis_permutation(axes: str) -> str:
    """The permutation of a named convention (``"hlgd"``, ``"lfdem"``, ``"rheodem"``) or of an
    explicit permutation such as ``"yzx"`` (new x = file y, new y = file z, new z = file x)."""
    if axes in AXIS_CONVENTIONS:
        return AXIS_CONVENTIONS[axes]
    if axes in AXIS_PERMUTATIONS:
        return axes
    raise ValueError(f"configuration axes: {axes!r} is neither a convention ({', '.join(AXIS_CONVENTIONS)}) "
                     f"nor a permutation of xyz")


def describe_axes(axes: str) -> str:
    """One line saying which file axis became flow, gradient and vorticity."""
    perm = axis_permutation(axes)
    name = next((k for k, v in AXIS_CONVENTIONS.items() if v == perm), None)
    head = f'"{axes}"' + (f" (= {perm})" if axes != perm else "") + (f", the {name} convention" if name and name != axes else "")
    return f"{head}: file {perm[0]} -> flow x, file {perm[1]} -> gradient y, file {perm[2]} -> vorticity z"


def read_configuration(path: str | Path, axes: str = "hlgd") -> Packing:
    """Read an LF_DEM/HLGD text configuration.

    Args:
        path: the file.
        axes: the file's axis convention: ``"hlgd"`` (default: the authors' flow y /
            gradient z, as the paper's seed files), ``"lfdem"`` (flow x / gradient z),
            ``"rheodem"`` (no change), or an explicit permutation such as ``"yzx"``
            (new x = file y, new y = file z, new z = file x).

    Lengths are rescaled so that the smallest radius is 1 (the length unit).
    """
    path = Path(path)
    perm = ["xyz".index(c) for c in axis_permutation(axes)]
    with path.open() as fh:
        first = fh.readline()
        second = fh.readline()
    if not first.startswith("#") or not second.startswith("#"):
        raise ValueError(f"{path}: expected two '#' header lines")
    fields = second[1:].split()
    try:
        np1, np2 = int(float(fields[0])), int(float(fields[1]))
        lengths = np.array([float(fields[3]), float(fields[4]), float(fields[5])])
    except (IndexError, ValueError) as exc:
        raise ValueError(f"{path}: header line 2 must be '# np1 np2 phi Lx Ly Lz ...'") from exc
    try:
        data = np.loadtxt(path, comments="#", ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: particle lines must be 'x y z radius': {exc}") from exc
    if data.shape[1] < 4:
        raise ValueError(f"{path}: particle lines must have 4 columns 'x y z radius'")
    if data.shape[0] != np1 + np2:
        raise ValueError(f"{path}: header says {np1 + np2} particles, file has {data.shape[0]}")
    pos = data[:, :3][:, perm].copy()
    radii = data[:, 3].copy()
    lengths = lengths[perm]
    unit = radii.min()
    if unit <= 0:
        raise ValueError(f"{path}: radii must be positive")
    pos /= unit
    radii /= unit
    lengths = lengths / unit
    box = Box(*lengths)
    pos -= lengths * np.floor(pos / lengths)
    return Packing(pos, radii, box, f"file {path} (axes {describe_axes(axes)})")
