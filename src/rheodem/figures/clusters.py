"""Hydrocluster snapshots of adhesive OS cases at three Sr_attr (the insets of the paper's Fig. 4).

The paper shows, for its cases A1–A3 (lowest to highest Sr_attr at the middle gamma0), the
particles of the final state coloured by hydrocluster, noise particles grey, and states that
the largest cluster spans the box at the lowest Sr_attr and breaks up as Sr_attr grows. This
figure draws the same three snapshots from sweep directories (the last trajectory frame of
each case, a cycle start, gamma = 0) and, below them, the measured statement for *every*
adhesive OS case: the largest cluster's fraction of the particles against Sr_attr, filled
markers where it spans the Lees–Edwards box.

Clusters: :class:`rheodem.analysis.clusters.Hydroclusters` (pairs with surface gap below
``gap_threshold`` [a] are adjacent; DBSCAN-like core/border/noise with ``min_size``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rheodem.figures.base import _save
from rheodem.sweep.series import FigureError, load_rows
from rheodem.sweep.tables import _is_os, case_kind, relative_rate

__all__ = ["ClusterCase", "cluster_cases", "figure_clusters"]


@dataclass(frozen=True)
class ClusterCase:
    """Hydroclusters of the last frame of one adhesive OS case.

    Attributes:
        case: case hash.
        run_dir: the case's run directory.
        sr: Sr_attr of the case (measured, as in the results table).
        gamma0: strain amplitude.
        cycle: cycle number of the frame.
        n_clusters: clusters of at least ``min_size`` particles.
        largest_fraction: size of the largest cluster / N.
        spans: the largest cluster winds around the box in some direction.
    """

    case: str
    run_dir: Path
    sr: float
    gamma0: float
    cycle: float
    n_clusters: int
    largest_fraction: float
    spans: bool


def _case_dirs(sources: Sequence[str | Path]) -> dict[str, Path]:
    """Case hash -> run directory over the sweep directories among ``sources``."""
    out: dict[str, Path] = {}
    for s in sources:
        cases = Path(s) / "cases"
        if not cases.is_dir():
            continue
        for d in sorted(cases.iterdir()):
            if (d / "trajectory.gsd").is_file():
                out[d.name] = d
    return out


def _largest(hc: Any) -> tuple[float, bool]:
    if hc.n_clusters == 0:
        return 0.0, False
    return float(hc.largest_cluster_fraction), bool(hc.spanning[0])


def cluster_cases(sources: Sequence[str | Path], gap_threshold: float = 0.05,
                  min_size: int = 2) -> list[tuple[ClusterCase, Any, Any]]:
    """``(summary, snapshot, Hydroclusters)`` of every finished adhesive OS case in sweep dirs.

    Sorted by (gamma0, Sr_attr). Raises :class:`FigureError` when there is none.
    """
    from rheodem.analysis.clusters import Hydroclusters
    from rheodem.analysis.rundir import RunDir

    dirs = _case_dirs(sources)
    if not dirs:
        raise FigureError("no case directory with a trajectory among the sources (give sweep directories)")
    rows = [r for r in load_rows([s for s in sources if Path(s).is_dir()])
            if _is_os(r) and case_kind(r) == "adhesive" and relative_rate(r) and r.get("case") in dirs]
    if not rows:
        raise FigureError("no finished adhesive oscillatory case with a trajectory")
    out = []
    for r in rows:
        run = RunDir(dirs[r["case"]])
        snap = run.snapshot(-1)
        hc = Hydroclusters(gap_threshold=gap_threshold, min_size=min_size).compute(snap)
        frac, spans = _largest(hc)
        g0 = float(json.loads((run.path / "run.json").read_text())["config"]["flow"]["strain_amplitude"])
        out.append((ClusterCase(r["case"], run.path, float(relative_rate(r)), g0, float(snap.cycle),
                                int(hc.n_clusters), frac, spans), snap, hc))
    out.sort(key=lambda t: (t[0].gamma0, t[0].sr))
    return out


def figure_clusters(sources: Sequence[str | Path], out: str | Path, gamma0: float | None = None,
                    gap_threshold: float = 0.05, min_size: int = 2) -> Path:
    """Three hydrocluster snapshots (lowest, middle, highest Sr_attr at ``gamma0``) over the
    largest-cluster fraction of every adhesive OS case against Sr_attr.

    Args:
        sources: sweep directories (their ``cases/<hash>/`` run directories are read).
        out: image path (.png, .pdf, .svg).
        gamma0: amplitude of the three snapshots (default: the middle of those present).
        gap_threshold: adjacency threshold on the surface gap [a].
        min_size: smallest cluster kept.
    """
    import matplotlib.pyplot as plt

    from rheodem.figures.run import draw_clusters_3d

    cases = cluster_cases(sources, gap_threshold, min_size)
    amps = sorted({c.gamma0 for c, _, _ in cases})
    g0 = amps[len(amps) // 2] if gamma0 is None else gamma0
    at = [t for t in cases if abs(t[0].gamma0 - g0) <= 1e-9 * max(1.0, abs(g0))]
    if not at:
        raise FigureError(f"no adhesive OS case at gamma0 = {g0:g} (present: {', '.join(f'{a:g}' for a in amps)})")
    picks = [at[i] for i in sorted({0, len(at) // 2, len(at) - 1})]

    fig = plt.figure(figsize=(4.2 * len(picks), 8.0), layout="constrained")
    grid = fig.add_gridspec(2, len(picks), height_ratios=(1.25, 1.0))
    for k, (c, snap, hc) in enumerate(picks):
        ax = fig.add_subplot(grid[0, k], projection="3d")
        draw_clusters_3d(ax, snap, hc)
        ax.set_title(f"A{k + 1}: Sr$_{{attr}}$ = {c.sr:.2g}, $\\gamma_0$ = {c.gamma0:g}, cycle {c.cycle:.0f}\n"
                     f"{c.n_clusters} clusters, largest {100 * c.largest_fraction:.0f} %"
                     f" ({'spans' if c.spans else 'does not span'})", fontsize=8)
    ax = fig.add_subplot(grid[1, :])
    for a, marker in zip(amps, "osD^v<>"):
        sel = [c for c, _, _ in cases if c.gamma0 == a]
        sr = np.array([c.sr for c in sel])
        fr = np.array([c.largest_fraction for c in sel])
        sp = np.array([c.spans for c in sel])
        (line,) = ax.plot(sr, fr, "-", lw=0.8, label=f"$\\gamma_0$ = {a:g}")
        ax.plot(sr[sp], fr[sp], marker, color=line.get_color(), ms=6)
        ax.plot(sr[~sp], fr[~sp], marker, mfc="none", color=line.get_color(), ms=6)
    ax.set_xscale("log")
    ax.set_xlabel(r"Sr$_{attr}$")
    ax.set_ylabel("largest hydrocluster / N")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"last frame of each adhesive OS case; adjacency h < {gap_threshold:g} a; "
                 "filled: spans the box", fontsize=9)
    ax.legend(fontsize=8)
    return _save(fig, out)
