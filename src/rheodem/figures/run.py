"""Figures of a run analysis (matplotlib, Agg backend; each function returns a Figure).

Inputs are the compute objects of :mod:`rheodem.analysis` (already computed). Axes
use the conventions of MODEL.md: relative viscosities (stress / (mu rate)), strains,
gaps in units of the small radius a.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from rheodem.analysis.clusters import Hydroclusters  # noqa: E402
from rheodem.analysis.microstructure import GapDistribution  # noqa: E402
from rheodem.analysis.rheology import OscillatoryShearRheology, SteadyShearRheology  # noqa: E402
from rheodem.analysis.rundir import Snapshot  # noqa: E402

__all__ = ["plot_stress_signal", "plot_viscoelastic", "plot_lissajous", "plot_budget",
           "plot_gap_histogram", "plot_clusters_3d", "draw_clusters_3d", "plot_activity"]

_LABELS = {"stokes": "Stokes", "lubrication": "lubrication", "contact_normal": "contact (normal)",
           "contact_tangential": "contact (tangential)", "repulsion": "repulsion", "attraction": "attraction"}


def plot_stress_signal(stress: dict, rheology: SteadyShearRheology | OscillatoryShearRheology) -> Figure:
    """SS: eta_r(strain) with the transient cut and the plateau band; OS: Sxy/(g0 w) vs gamma_tot."""
    fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
    if isinstance(rheology, SteadyShearRheology):
        g, eta = rheology.strain, rheology.eta_series
        ax.plot(g, eta, lw=0.6, color="0.3", label=r"$\Sigma_{xy}/\mu\dot\gamma$")
        m, e = rheology.eta_r.mean, rheology.eta_r.err
        ax.axvline(rheology.discarded_strain, color="C3", ls="--", lw=1, label="end of transient")
        ax.axhspan(m - e, m + e, color="C0", alpha=0.3)
        ax.axhline(m, color="C0", lw=1.2, label=rf"$\eta_r = {m:.3g} \pm {e:.2g}$")
        ax.set_xlabel(r"strain $\gamma$")
        ax.set_ylabel(r"$\eta_r$")
    else:
        t = np.asarray(stress["t"])
        gt = np.asarray(stress["strain_total"]) if "strain_total" in stress else t
        ax.plot(gt, np.asarray(stress["sxy"]) / (rheology.strain_amplitude * rheology.angular_frequency),
                lw=0.5, color="0.3", label=r"$\Sigma_{xy}/\mu\gamma_0\omega$")
        start = np.interp(rheology.window_start_time, t, gt)
        ax.axvspan(start, gt[-1], color="C0", alpha=0.12, label=f"plateau window ({rheology.window_cycles} cycles)")
        ax.set_xlabel(r"accumulated strain $\gamma_{tot}$")
        ax.set_ylabel(r"$\Sigma_{xy}/\mu\gamma_0\omega$")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("stress signal")
    return fig


def plot_viscoelastic(rheology: OscillatoryShearRheology) -> Figure:
    """eta', eta'' and |eta*| per cycle against gamma_tot, with the plateau values."""
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    x = rheology.gamma_tot
    for y, p, lab, c in ((rheology.eta_prime, rheology.eta_prime_plateau, r"$\eta'$", "C0"),
                         (rheology.eta_double_prime, rheology.eta_double_prime_plateau, r"$\eta''$", "C1"),
                         (rheology.eta_star, rheology.eta_star_plateau, r"$|\eta^*|$", "C2")):
        ax.plot(x, y, "o-", ms=3, lw=0.8, color=c, label=f"{lab} = {p.mean:.3g} ± {p.err:.2g}")
        xs = x[p.start:]
        ax.fill_between(xs, p.mean - p.err, p.mean + p.err, color=c, alpha=0.25)
    ax.set_xscale("log")
    ax.set_xlabel(r"accumulated strain $\gamma_{tot} = 4\gamma_0 n$")
    ax.set_ylabel("relative viscosity")
    ax.legend(fontsize=8)
    ax.set_title("viscoelastic response per cycle" + ("" if rheology.steady else " (plateau drifts!)"))
    return fig


def plot_activity(activity: dict[str, np.ndarray], threshold: float, eta_prime: np.ndarray | None = None,
                  eta_inf: float | None = None) -> Figure:
    """Stroboscopic activity per cycle (``activity.csv``, :mod:`rheodem.analysis.activity`):
    active and interacting fractions, pairs inside h_out at each cycle start, the
    stroboscopic MSD, and (given) eta' - eta_inf, all against the cycle number."""
    from rheodem.analysis.activity import NOT_RECORDED

    n = activity["cycle"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    tiny = 1e-6
    a1.plot(n, np.maximum(activity["active_fraction"], tiny), "o-", ms=2, lw=0.8,
            label=f"active fraction (|dr| > {threshold:g} a)")
    inter = activity["interacting_fraction"]
    if not np.all(inter == NOT_RECORDED):
        a1.plot(n, np.maximum(inter, tiny), "s-", ms=2, lw=0.8, label="interacting fraction (in range at a step)")
    if eta_prime is not None and eta_inf is not None and eta_prime.size:
        ex = eta_prime[: n.size] - eta_inf
        a1.plot(np.arange(1, ex.size + 1), np.maximum(ex / ex[0], tiny), "-", lw=1.2, color="k",
                label=r"$(\eta' - \eta_\infty) / (\eta'_1 - \eta_\infty)$")
    a1.set_xscale("log")
    a1.set_yscale("log")
    a1.set_ylim(tiny / 2, 2.0)
    a1.set_xlabel("cycle n")
    a1.set_ylabel("fraction")
    a1.legend(fontsize=7)
    a2.plot(n, np.maximum(activity["pairs_h_out_start"], 0.5), "o-", ms=2, lw=0.8, color="C2",
            label="pairs inside $h_{out}$ at the cycle start")
    a2.plot(n, np.maximum(activity["msd"], 1e-30), "^-", ms=2, lw=0.8, color="C3",
            label=r"stroboscopic MSD [$a^2$]")
    quiet = np.nonzero(activity["absorbing"] > 0)[0]
    if quiet.size:
        a2.axvline(n[quiet[0]], color="k", ls=":", lw=1, label=f"first quiet cycle ({n[quiet[0]]:.0f})")
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel("cycle n")
    a2.legend(fontsize=7)
    fig.suptitle("stroboscopic activity (random organisation)")
    return fig


def plot_lissajous(rheology: OscillatoryShearRheology, cycle: int = -1) -> Figure:
    """Elastic (Sxy vs strain) and viscous (Sxy vs rate) Lissajous curves of one cycle."""
    g, gd, s = rheology.lissajous(cycle)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.6), layout="constrained")
    a1.plot(g, s, lw=1.2)
    a1.set_xlabel(r"strain $\gamma$")
    a1.set_ylabel(r"$\Sigma_{xy}$")
    a1.set_title("elastic Lissajous")
    a2.plot(gd, s, lw=1.2, color="C1")
    a2.set_xlabel(r"rate $\dot\gamma$")
    a2.set_title("viscous Lissajous")
    r = rheology.i3_i1_plateau
    if r is not None:
        fig.suptitle(f"I3/I1 = {r.mean:.3g} ± {r.err:.2g}", fontsize=9)
    return fig


def plot_budget(rheology: SteadyShearRheology | OscillatoryShearRheology) -> Figure:
    """Each contribution's share of the steady eta_r (SS) or of eta' (OS), as in the paper's Fig. 3."""
    b = rheology.budget
    names = list(b)
    vals = np.array([b[c].value for c in names])
    errs = np.array([b[c].err for c in names])
    fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
    ax.bar(range(len(names)), vals, yerr=errs, color=[f"C{k}" for k in range(len(names))], capsize=3)
    for k, c in enumerate(names):
        sh = b[c].share
        if np.isfinite(sh):
            ax.text(k, vals[k], f"{100 * sh:.1f}%", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(names)), [_LABELS.get(c, c) for c in names], rotation=30, ha="right")
    ax.axhline(0, color="k", lw=0.6)
    what = r"$\eta_r$" if isinstance(rheology, SteadyShearRheology) else r"$\eta'$"
    ax.set_ylabel(f"contribution to {what}")
    ax.set_title("stress budget")
    return fig


def plot_gap_histogram(gaps: GapDistribution) -> Figure:
    """Pooled surface-gap histogram with the median <h> (first bin: overlapping pairs)."""
    fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
    e = gaps.bin_edges
    ax.stairs(gaps.histogram, e, fill=True, alpha=0.6)
    m = gaps.median_gap
    if np.isfinite(m):
        ax.axvline(m, color="C3", ls="--", label=rf"$\langle h\rangle = {m:.3g}\,a$")
        ax.legend(fontsize=8)
    ax.set_xlabel(r"surface gap $h/a$ (left-most bin: contacts)")
    ax.set_ylabel(f"pairs (N = {gaps.gaps.size}, {gaps.n_frames} frames)")
    ax.set_title("gap distribution of interacting pairs")
    return fig


def plot_clusters_3d(snapshot: Snapshot, clusters: Hydroclusters, max_colored: int = 20) -> Figure:
    """3-D snapshot coloured by hydrocluster (largest first), noise particles in grey.

    Clusters beyond the ``max_colored`` largest share the last colour.
    """
    fig = plt.figure(figsize=(5.5, 5.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    draw_clusters_3d(ax, snapshot, clusters, max_colored)
    span = "spanning" if clusters.spans else "no spanning cluster"
    ax.set_title(f"hydroclusters: {clusters.n_clusters}, largest {100 * clusters.largest_cluster_fraction:.0f} % "
                 f"({span})", fontsize=9)
    return fig


def draw_clusters_3d(ax: Any, snapshot: Snapshot, clusters: Hydroclusters, max_colored: int = 20) -> None:
    """Draw the particles of ``snapshot`` on a 3-D axes, coloured by hydrocluster (noise grey),
    brought into the Lees–Edwards cell [0, L)."""
    box = snapshot.box
    p = snapshot.positions.copy()
    k = np.floor(p[:, 1] / box.ly)
    p[:, 1] -= k * box.ly
    p[:, 0] -= k * box.offset(snapshot.strain)
    p[:, 0] -= box.lx * np.floor(p[:, 0] / box.lx)
    p[:, 2] -= box.lz * np.floor(p[:, 2] / box.lz)
    lab = clusters.cluster_idx
    size = 40.0 * (snapshot.radii / snapshot.radii.min()) ** 2 * (20.0 / max(box.lx, 1.0)) ** 2
    noise = lab < 0
    ax.scatter(p[noise, 0], p[noise, 1], p[noise, 2], s=size[noise], c="0.75", alpha=0.35,
               edgecolors="none", label="noise")
    tab = plt.get_cmap("tab20")
    palette = np.array([tab(k) for k in range(20) if k not in (14, 15)])  # no greys: grey is noise
    lab_c = lab[~noise]
    col = palette[np.minimum(lab_c, max_colored - 1) % len(palette)]
    ax.scatter(p[~noise, 0], p[~noise, 1], p[~noise, 2], s=size[~noise], c=col, alpha=0.9,
               edgecolors="none")
    ax.set_xlim(0, box.lx)
    ax.set_ylim(0, box.ly)
    ax.set_zlim(0, box.lz)
    ax.set_xlabel("x (flow)")
    ax.set_ylabel("y (gradient)")
    ax.set_zlabel("z (vorticity)")
    ax.set_box_aspect((box.lx, box.ly, box.lz))
