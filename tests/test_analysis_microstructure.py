"""Gaps, fabric, contacts and MSD of hand-built configurations (across the Lees–Edwards boundary)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis_helpers import FrameSpec, RunSpec, os_stress_rows, write_run
from rheodem.analysis.microstructure import (
    ContactStatistics, Fabric, GapDistribution, MeanSquareDisplacement, adhesive_force_scale,
    pairs_of, relative_shear_rate,
)
from rheodem.analysis.rundir import RunDir, Snapshot
from rheodem.model.box import Box

BOX = Box(10.0, 10.0, 10.0)
STRAIN = 0.35  # LE offset 3.5


def le_config():
    """Three pairs: one only through the LE image, one across x (bidisperse), one overlapping."""
    d = STRAIN * BOX.ly
    r_le = np.array([1.3, 1.5, 0.4])  # |r| = 2.02485 -> h = 0.02485
    p0 = np.array([2.0, 9.5, 5.0])
    p1 = p0 + r_le - np.array([d, BOX.ly, 0.0])  # the image one box up is p0 + r_le
    p1[0] %= BOX.lx
    p2 = np.array([0.5, 5.0, 8.0])  # radius 1
    p3 = np.array([0.5 - 2.513 + BOX.lx, 5.0, 8.0])  # radius 1.4, across x: h = 0.113
    p4 = np.array([6.0, 5.0, 2.0])
    p5 = np.array([6.0, 5.0 + 1.99, 2.0])  # h = -0.01
    pos = np.array([p0, p1, p2, p3, p4, p5])
    radii = np.array([1.0, 1.0, 1.0, 1.4, 1.0, 1.0])
    return pos, radii


def expected_h():
    return np.array([math.sqrt(1.3**2 + 1.5**2 + 0.4**2) - 2.0, 0.113, -0.01])


def test_pairs_across_lees_edwards_boundary():
    pos, radii = le_config()
    p = pairs_of(Snapshot(pos, radii, BOX, STRAIN), 0.2)
    order = np.argsort(p.i)
    np.testing.assert_array_equal(p.i[order], [0, 2, 4])
    np.testing.assert_array_equal(p.j[order], [1, 3, 5])
    np.testing.assert_allclose(p.h[order], expected_h(), atol=1e-12)
    np.testing.assert_allclose(p.r[order][0], [1.3, 1.5, 0.4], atol=1e-12)
    np.testing.assert_allclose(p.r[order][1], [-2.513, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p.abar[order], [1.0, 2 * 1.4 / 2.4, 1.0])
    # without the LE offset pair (0, 1) is not a neighbour: the offset really matters
    q = pairs_of(Snapshot(pos, radii, BOX, 0.0), 0.2)
    assert 0 not in q.i
    # any unwrapped strain with the same wrapped offset gives the same pairs
    r = pairs_of(Snapshot(pos, radii, BOX, STRAIN + 1.0), 0.2)
    np.testing.assert_allclose(np.sort(r.h), np.sort(p.h), atol=1e-12)


def test_gap_distribution_pooled_histogram_and_median():
    pos, radii = le_config()
    snaps = [Snapshot(pos, radii, BOX, STRAIN), Snapshot(pos, radii, BOX, STRAIN + 2.0)]
    g = GapDistribution(gap_cutoff=0.2, bins=40).compute(snaps)
    assert g.gaps.size == 6 and g.n_frames == 2
    np.testing.assert_array_equal(g.pairs_per_frame, [3, 3])
    assert g.median_gap == pytest.approx(expected_h()[0], abs=1e-12)
    assert g.histogram.sum() == 6
    assert g.histogram[0] == 2  # overlapping pairs (left-most bin)
    assert g.histogram[5] == 2  # h = 0.0248 in [0.020, 0.025)
    assert g.histogram[23] == 2  # h = 0.113 in [0.110, 0.115)
    assert g.bin_edges[1] == pytest.approx(0.0)
    # a tighter cutoff drops the bidisperse pair
    assert GapDistribution(gap_cutoff=0.05).compute(snaps).gaps.size == 4
    with pytest.raises(AttributeError):
        _ = GapDistribution().median_gap


def test_fabric_of_known_pairs_and_zero_strain():
    pos, radii = le_config()
    h = expected_h()
    n0 = np.array([1.3, 1.5, 0.4]) / (h[0] + 2.0)
    n1 = np.array([-1.0, 0.0, 0.0])
    n2 = np.array([0.0, 1.0, 0.0])
    want = (np.outer(n0, n0) + np.outer(n1, n1) + np.outer(n2, n2)) / 3
    f = Fabric().compute([Snapshot(pos, radii, BOX, STRAIN)])
    np.testing.assert_allclose(f.nn[0], want, atol=1e-12)
    assert np.trace(f.nn[0]) == pytest.approx(1.0)
    rr = (np.outer([1.3, 1.5, 0.4], [1.3, 1.5, 0.4]) + np.outer([2.513, 0, 0], [2.513, 0, 0])
          + np.outer([0, 1.99, 0], [0, 1.99, 0])) / 3
    np.testing.assert_allclose(f.rr[0], rr, atol=1e-12)
    assert f.xy_at_zero_strain is None  # no zero-strain frame
    # an isotropic-in-xy frame at zero strain: pairs along +-(1,1,0) and (1,-1,0) cancel xy
    c = np.array([5.0, 5.0, 5.0])
    s = 2.05 / math.sqrt(2)
    iso = np.array([c, c + [s, s, 0], c + [0, 0, 4], c + [s, -s, 4]])
    fz = Fabric().compute([Snapshot(iso, np.ones(4), BOX, 0.0), Snapshot(pos, radii, BOX, STRAIN)])
    assert fz.zero_strain.tolist() == [True, False]
    assert fz.xy_at_zero_strain.mean == pytest.approx(0.0, abs=1e-12)
    assert fz.mean_nn[0, 1] == pytest.approx(want[0, 1] * 3 / 5, abs=1e-12)  # pair-weighted: 2 + 3 pairs

def test_contact_statistics():
    pos, radii = le_config()
    c = ContactStatistics().compute([Snapshot(pos, radii, BOX, STRAIN)])
    assert c.mean_overlap == pytest.approx(0.01, abs=1e-12)
    assert c.max_overlap == pytest.approx(0.01, abs=1e-12)
    np.testing.assert_allclose(c.contact_number, [2 * 1 / 6])
    np.testing.assert_allclose(c.pair_number, [2 * 3 / 6])
    empty = ContactStatistics().compute([Snapshot(np.array([[1.0, 1, 1], [5, 5, 5]]), np.ones(2), BOX, 0.0)])
    assert empty.mean_overlap == 0.0 and empty.contact_number[0] == 0.0


def test_adhesive_force_scale_and_sr():
    fa = adhesive_force_scale(1e-3, 0.05, 0.1, abar=1.0)
    assert fa == pytest.approx(1e-3 / (12 * 0.05**2 + 12 * 0.1**2))
    # bidisperse abar: eps = 0.1 abar
    assert adhesive_force_scale(1e-3, 0.05, 0.1, abar=1.2) == pytest.approx(
        1e-3 * 1.2 / (12 * 0.05**2 + 12 * 0.12**2))
    assert adhesive_force_scale(1e-3, -1e-5, 0.1) == pytest.approx(1e-3 / (12 * 0.01))
    sr = relative_shear_rate(fa, 0.01, prefactor=1e-3)
    assert sr == pytest.approx(6 * math.pi * 1e-3 * 0.01 / fa)


def test_msd_random_walk_and_reversibility():
    rng = np.random.default_rng(0)
    n, f, sig = 2000, 40, 0.05
    steps = rng.normal(0, sig, size=(f, n, 3))
    steps[0] = 0
    x = np.cumsum(steps, axis=0) + rng.uniform(0, 10, size=(1, n, 3))
    x += np.arange(f)[:, None, None] * np.array([0.3, 0.0, 0.0])  # collective drift: removed
    m = MeanSquareDisplacement().compute(x)
    lags = np.arange(f)
    np.testing.assert_allclose(m.msd[1:10], 3 * sig**2 * lags[1:10] * (1 - 1 / n), rtol=0.06)
    assert m.diffusivity == pytest.approx(sig**2 / 2, rel=0.1)
    assert not m.reversible  # 3 sig^2 = 7.5e-3 > 1e-3
    # brute-force check of the FFT algorithm at a few lags
    xc = x - x.mean(axis=1, keepdims=True)
    for lag in (1, 7, 39):
        d = xc[lag:] - xc[:-lag]
        assert m.msd[lag] == pytest.approx((d**2).sum(axis=2).mean(), rel=1e-9)
    small = MeanSquareDisplacement(dims=(1, 2)).compute(x[:, :, :] * 0 + x[:1] + rng.normal(0, 1e-3, (f, n, 3)))
    assert small.reversible
    assert small.msd_one_lag == pytest.approx(2 * 2 * 1e-6, rel=0.1)
    with pytest.raises(ValueError):
        MeanSquareDisplacement(dims=(0, 0))


def test_gsd_round_trip_matches_direct(tmp_path):
    pos, radii = le_config()
    frames = [FrameSpec(pos, radii, STRAIN, time=0.0), FrameSpec(pos, radii, STRAIN + 1.0, time=1.0)]
    cols = os_stress_rows(0.1, 0.1, 2, 5.0, 1.5)
    spec = RunSpec(box=(10.0, 10.0, 10.0))
    run = RunDir(write_run(tmp_path / "run", spec, cols, frames))
    assert run.n_frames == 2
    s = run.snapshot(-1, unwrapped=True)
    assert s.strain == pytest.approx(STRAIN + 1.0)
    np.testing.assert_allclose(s.radii, radii, rtol=1e-7)
    p = pairs_of(s, 0.2)
    np.testing.assert_allclose(np.sort(p.h), np.sort(expected_h()), atol=1e-9)
    np.testing.assert_allclose(run.frame_times(), [0.0, 1.0])
