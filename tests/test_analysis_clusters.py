"""Hydroclusters of built configurations: chains, rings, spanning across periodic and LE boundaries."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from analysis_helpers import random_packing
from rheodem.analysis.clusters import Hydroclusters
from rheodem.analysis.rundir import Snapshot
from rheodem.model.box import Box

L = 10.1


def two_chains():
    """Chain A: 5 spheres along x, gaps 0.02, closing through the x boundary (spans).
    Chain B: 3 spheres along z (does not span). Two isolated spheres (noise)."""
    a = np.array([[0.5 + 2.02 * k, 2.0, 2.0] for k in range(5)])
    b = np.array([[5.0, 7.0, 2.0 + 2.02 * k] for k in range(3)])
    iso = np.array([[5.0, 4.5, 8.5], [8.5, 8.5, 8.5]])
    return np.vstack([b, iso, a])  # chain A last so that labels are not just index order


def test_two_chains_one_spanning():
    pos = two_chains()
    hc = Hydroclusters(gap_threshold=0.05, min_size=2).compute(Snapshot(pos, np.ones(10), Box(L, L, L), 0.0))
    assert hc.n_clusters == 2
    np.testing.assert_array_equal(hc.cluster_sizes, [5, 3])
    np.testing.assert_array_equal(hc.cluster_idx, [1, 1, 1, -1, -1, 0, 0, 0, 0, 0])
    assert hc.largest_cluster_fraction == pytest.approx(0.5)
    assert hc.noise_fraction == pytest.approx(0.2)
    np.testing.assert_array_equal(hc.spanning, [True, False])
    np.testing.assert_array_equal(hc.spanning_directions[0], [True, False, False])
    assert hc.spans
    sizes, counts = hc.size_distribution
    assert sizes.tolist() == [3, 5] and counts.tolist() == [1, 1]
    # a longer box breaks the periodic closure of chain A: nothing spans
    hc2 = Hydroclusters().compute(Snapshot(pos, np.ones(10), Box(L + 0.5, L, L), 0.0))
    assert hc2.cluster_sizes.tolist() == [5, 3] and not hc2.spans


def test_threshold_min_size_and_core_points():
    pos = two_chains()
    snap = Snapshot(pos, np.ones(10), Box(L, L, L), 0.0)
    assert Hydroclusters(gap_threshold=0.01).compute(snap).n_clusters == 0  # gaps are 0.02
    hc = Hydroclusters(min_size=4).compute(snap)
    assert hc.cluster_sizes.tolist() == [5]
    assert (hc.cluster_idx[:3] == -1).all()
    # DBSCAN cores need 2 neighbours: chain ends are border points, still in the cluster
    hc = Hydroclusters(min_neighbors=2).compute(snap)
    assert hc.cluster_sizes.tolist() == [5, 3]
    # with 3 neighbours there is no core point: everything is noise
    assert Hydroclusters(min_neighbors=3).compute(snap).n_clusters == 0
    with pytest.raises(ValueError):
        Hydroclusters(min_size=0)
    with pytest.raises(AttributeError):
        _ = Hydroclusters().cluster_idx


def le_chain(strain: float, build_strain: float = 0.3):
    """5 spheres on a line of slope build_strain in (y, x): closes through the LE boundary
    exactly when the box's offset equals build_strain * Ly."""
    g = build_strain
    dy = 2.02 / math.sqrt(1 + g * g)
    ly = 5 * dy
    y = 1.0 + dy * np.arange(5)
    pos = np.column_stack([3.0 + g * y, y, np.full(5, 5.0)])
    return Snapshot(pos, np.ones(5), Box(L, ly, L), strain)


def test_spanning_through_lees_edwards_boundary():
    hc = Hydroclusters().compute(le_chain(0.3))
    assert hc.cluster_sizes.tolist() == [5]
    np.testing.assert_array_equal(hc.spanning_directions[0], [False, True, False])
    # the same offset reached after more strain (LE offset wraps every Lx/Ly)
    box = le_chain(0.3).box
    hc_w = Hydroclusters().compute(le_chain(0.3 + box.lx / box.ly))
    assert hc_w.spans
    # at zero strain the chain does not close: an open chain cannot span
    hc0 = Hydroclusters().compute(le_chain(0.0))
    assert hc0.cluster_sizes.tolist() == [5] and not hc0.spans


def test_ring_inside_box_does_not_span():
    s = 2.02
    ring = np.array([[3, 3, 5], [3 + s, 3, 5], [3 + s, 3 + s, 5], [3, 3 + s, 5]], dtype=float)
    hc = Hydroclusters().compute(Snapshot(ring, np.ones(4), Box(L, L, L), 0.2))
    assert hc.cluster_sizes.tolist() == [4] and not hc.spans


def test_dense_packing_fast_and_consistent():
    rng = np.random.default_rng(0)
    pos, radii, box = random_packing(2000, 0.45, rng)
    snap = Snapshot(pos, radii, box, 0.17)
    t = time.perf_counter()
    hc = Hydroclusters(gap_threshold=0.2).compute(snap)
    assert time.perf_counter() - t < 2.0
    lab = hc.cluster_idx
    assert (np.bincount(lab[lab >= 0]) == hc.cluster_sizes).all()
    assert np.all(np.diff(hc.cluster_sizes) <= 0)
    # a huge threshold links everything into one cluster that winds in all three directions
    big = Hydroclusters(gap_threshold=2.0).compute(snap)
    assert big.n_clusters == 1 and big.largest_cluster_fraction == 1.0
    np.testing.assert_array_equal(big.spanning_directions[0], [True, True, True])
