"""Hydroclusters: particles linked by small surface gaps, with Lees–Edwards percolation.

Two particles are adjacent when their surface gap is below ``gap_threshold``
(Lees–Edwards minimum image, :func:`rheodem.model.neighbors.find_pairs`). Clusters follow
DBSCAN on that pair graph: a particle with at least ``min_neighbors`` adjacent
particles is a core point; connected core points form a cluster, and a non-core
particle adjacent to a core joins the cluster of its first such core; everything
else is noise. With the default ``min_neighbors = 1`` this is the plain connected
components of the adjacency graph ("adjacent particles share a cluster"). Clusters
smaller than ``min_size`` are noise too. Noise particles get label -1.

Spanning: a cluster spans (percolates) the periodic box when it winds around it,
i.e. when unwrapping its particles along its bonds is inconsistent. Each cluster's
spanning tree (breadth-first) gives unwrapped positions u; every bond (i, j) with
minimum-image vector r_ij then has a mismatch ``u_j - u_i - r_ij`` that is a
Lees–Edwards lattice vector ``k (delta, Ly, 0) + m (Lx, 0, 0) + n (0, 0, Lz)``.
A non-zero (k, m, n) on any bond is a cycle of the cluster with non-zero total image
shift: the cluster spans, along gradient (k), flow (m) or vorticity (n).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.microstructure import Pairs, pairs_of
from rheodem.analysis.rundir import Snapshot

__all__ = ["Hydroclusters"]


class Hydroclusters(Compute):
    """Hydrocluster labels, sizes and spanning of one frame.

    Args:
        gap_threshold: adjacency threshold on the surface gap [a] (0.05).
        min_size: smallest cluster kept; smaller ones are noise (2).
        min_neighbors: adjacent particles needed to be a DBSCAN core point (1).

    Example:
        >>> hc = Hydroclusters(gap_threshold=0.05).compute(snapshot)   # doctest: +SKIP
        >>> hc.n_clusters, hc.largest_cluster_fraction, hc.spans      # doctest: +SKIP
    """

    def __init__(self, gap_threshold: float = 0.05, min_size: int = 2, min_neighbors: int = 1):
        if not np.isfinite(gap_threshold):
            raise ValueError("gap_threshold must be finite")
        if min_size < 1:
            raise ValueError("min_size must be >= 1")
        if min_neighbors < 1:
            raise ValueError("min_neighbors must be >= 1")
        self.gap_threshold = float(gap_threshold)
        self.min_size = int(min_size)
        self.min_neighbors = int(min_neighbors)

    def _settings(self):
        return {"gap_threshold": self.gap_threshold, "min_size": self.min_size,
                "min_neighbors": self.min_neighbors}

    def compute(self, snapshot: Snapshot, pairs: Pairs | None = None) -> "Hydroclusters":
        """Cluster one frame (``pairs``: a precomputed pair list with cutoff >= gap_threshold)."""
        p = pairs_of(snapshot, self.gap_threshold) if pairs is None else pairs.within(self.gap_threshold)
        n = int(snapshot.radii.size)
        box = snapshot.box
        i, j, r = p.i, p.j, p.r
        deg = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
        core = deg >= self.min_neighbors
        cc = core[i] & core[j]
        g = coo_matrix((np.ones(cc.sum()), (i[cc], j[cc])), shape=(n, n)).tocsr()
        _, comp = connected_components(g, directed=False)
        labels = np.where(core, comp, -1)
        # border points: join the component of the first adjacent core point
        border = ~core
        if border.any() and i.size:
            bi = np.concatenate([i, j])
            bj = np.concatenate([j, i])
            sel = border[bi] & core[bj]
            if sel.any():
                order = np.lexsort((bj[sel], bi[sel]))
                b_i, b_j = bi[sel][order], bj[sel][order]
                first = np.unique(b_i, return_index=True)[1]
                labels[b_i[first]] = comp[b_j[first]]
        # drop small clusters, relabel by decreasing size
        valid = labels >= 0
        counts = np.bincount(labels[valid], minlength=n) if valid.any() else np.zeros(n, np.int64)
        keep = counts >= self.min_size
        lab_ok = valid & keep[np.where(valid, labels, 0)]
        kept = np.nonzero(keep)[0]
        order = kept[np.lexsort((kept, -counts[kept]))]
        remap = np.full(n, -1, dtype=np.int64)
        remap[order] = np.arange(order.size)
        self._labels = np.where(lab_ok, remap[np.where(lab_ok, labels, 0)], -1)
        self._sizes = counts[order].astype(np.int64)
        self._n = n
        self._spanning = self._spanning_dirs(i, j, r, box, snapshot.strain)
        self._mark_computed()
        return self

    def _spanning_dirs(self, i, j, r, box, strain) -> np.ndarray:
        """``(n_clusters, 3)`` bools: cluster winds around the box along x, y, z."""
        nc = self._sizes.size
        out = np.zeros((nc, 3), dtype=bool)
        if nc == 0:
            return out
        lab = self._labels
        n = self._n
        inb = (lab[i] >= 0) & (lab[i] == lab[j])
        i, j, r = i[inb], j[inb], r[inb]
        if i.size == 0:
            return out
        # bond lookup: key a*n + b -> vector from a to b
        keys = np.concatenate([i * n + j, j * n + i])
        vecs = np.concatenate([r, -r])
        srt = np.argsort(keys)
        keys, vecs = keys[srt], vecs[srt]
        # BFS spanning forest over the cluster bonds: one breadth-first search from a
        # virtual node n linked to one root per cluster
        members = np.nonzero(lab >= 0)[0]
        first = np.unique(lab[members], return_index=True)[1]
        roots = members[first]
        gi = np.concatenate([i, np.full(roots.size, n)])
        gj = np.concatenate([j, roots])
        g = coo_matrix((np.ones(gi.size), (gi, gj)), shape=(n + 1, n + 1)).tocsr()
        _, pr = breadth_first_order(g, n, directed=False, return_predecessors=True)
        pred = np.asarray(pr[:n], dtype=np.int64)
        pred[roots] = roots
        # unwrapped offsets to the root by pointer jumping: u[v] = u[pred[v]] + r(pred[v] -> v)
        nodes = members
        par = pred[nodes]
        isroot = par == nodes
        step = np.zeros((nodes.size, 3))
        kq = par[~isroot] * n + nodes[~isroot]
        pos = np.searchsorted(keys, kq)
        step[~isroot] = vecs[pos]
        u = np.zeros((n, 3))
        anc = np.arange(n)
        acc = np.zeros((n, 3))
        anc[nodes] = par
        acc[nodes] = step
        for _ in range(int(math.ceil(math.log2(max(n, 2)))) + 1):
            acc = acc + acc[anc]
            anc = anc[anc]
        # acc now holds r(root -> v) summed along the tree (roots have acc = 0 as acc[root] = 0)
        u[nodes] = acc[nodes]
        mis = u[j] - u[i] - r
        k = np.rint(mis[:, 1] / box.ly)
        nz = np.rint(mis[:, 2] / box.lz)
        m = np.rint((mis[:, 0] - k * box.offset(strain)) / box.lx)
        c = lab[i]
        for d, v in enumerate((m, k, nz)):
            hit = v != 0
            out[np.unique(c[hit]), d] = True
        return out

    @computed_property
    def cluster_idx(self) -> np.ndarray:
        """``(N,)`` cluster label of each particle, 0 = largest; -1 = noise."""
        return self._labels

    @computed_property
    def cluster_sizes(self) -> np.ndarray:
        """Sizes of the clusters in label order (decreasing)."""
        return self._sizes

    @computed_property
    def n_clusters(self) -> int:
        return int(self._sizes.size)

    @computed_property
    def noise_fraction(self) -> float:
        """Fraction of particles that are noise."""
        return float((self._labels < 0).mean()) if self._n else math.nan

    @computed_property
    def largest_cluster_fraction(self) -> float:
        """Size of the largest cluster / N (0 without clusters)."""
        return float(self._sizes[0] / self._n) if self._sizes.size else 0.0

    @computed_property
    def size_distribution(self) -> tuple[np.ndarray, np.ndarray]:
        """``(sizes, counts)``: distinct cluster sizes and how many clusters have each."""
        s, c = np.unique(self._sizes, return_counts=True)
        return s, c

    @computed_property
    def spanning_directions(self) -> np.ndarray:
        """``(n_clusters, 3)`` bools: cluster winds around the box along x, y, z."""
        return self._spanning

    @computed_property
    def spanning(self) -> np.ndarray:
        """``(n_clusters,)`` bools: cluster spans the box in some direction."""
        return self._spanning.any(axis=1)

    @computed_property
    def spans(self) -> bool:
        """True when some cluster spans the periodic box."""
        return bool(self._spanning.any())
