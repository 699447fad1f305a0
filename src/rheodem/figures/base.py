"""Shared drawing helpers of the figures: a matplotlib figure on the Agg canvas (no display
needed), saving, colour maps, thinning of long series."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["new_figure", "save"]


def _new_figure(ncols: int, nrows: int = 1, width: float = 5.0, height: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False))
    return fig, axes


def _save(fig: Any, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    return out


def _cmap(name: str):
    import matplotlib

    return matplotlib.colormaps[name]


def _thin(n: np.ndarray, y: np.ndarray, per_decade: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Every point up to n = 100, then means in log-n bins (for drawing long series)."""
    if n.size <= 200:
        return n, y
    keep = n <= 100
    ln = np.log10(n[~keep])
    b = np.floor(ln * per_decade).astype(np.int64)
    b -= b[0]
    cnt = np.bincount(b)
    nz = cnt > 0
    nn = 10.0 ** (np.bincount(b, weights=ln)[nz] / cnt[nz])
    yy = np.bincount(b, weights=y[~keep])[nz] / cnt[nz]
    return np.concatenate([n[keep], nn]), np.concatenate([y[keep], yy])


new_figure = _new_figure
save = _save
