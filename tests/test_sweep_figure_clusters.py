"""Hydrocluster figure of a sweep: the clusters it reports are those of the last frame of each
adhesive OS case, the adjacency threshold acts as it should, and the image is drawn."""

from __future__ import annotations

import tomllib

import pytest
from sweep_helpers import TINY_OS

from rheodem.analysis.clusters import Hydroclusters
from rheodem.analysis.rundir import RunDir
from rheodem.cli import main
from rheodem.sweep.execute import prepare_case, run_case
from rheodem.figures.clusters import cluster_cases, figure_clusters
from rheodem.figures.sweep import FigureError
from rheodem.sweep.spec import expand

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def adhesive_sweep(tmp_path_factory):
    """Three adhesive OS cases (three Hamaker constants) and one repulsive OS case (ignored)."""
    root = tmp_path_factory.mktemp("clusters") / "sw"
    base = tomllib.loads(TINY_OS)
    base["system"]["volume_fraction"] = 0.40
    base["repulsion"] = {"sr": 1.0}
    adh = dict(base, attraction={"hamaker": 0.01})
    cases = expand(adh, {"attraction.hamaker": [0.003, 0.01, 0.03]}, {}) + expand(base, {"repulsion.sr": [1.0]}, {})
    for k, case in enumerate(cases):
        object.__setattr__(case, "index", k)
        run_case(str(prepare_case(root, case)), case.config)
    return root


def test_cluster_cases_are_the_last_frames_of_the_adhesive_cases(adhesive_sweep):
    got = cluster_cases([adhesive_sweep], gap_threshold=0.05)
    assert len(got) == 3                                         # the repulsive case is not one
    srs = [c.sr for c, _, _ in got]
    assert srs == sorted(srs) and srs[0] < srs[-1]               # more adhesion: lower Sr_attr
    for c, snap, hc in got:
        run = RunDir(c.run_dir)
        assert snap.index == run.n_frames - 1
        ref = Hydroclusters(gap_threshold=0.05).compute(run.snapshot(-1))
        assert c.n_clusters == ref.n_clusters
        assert c.largest_fraction == pytest.approx(ref.largest_cluster_fraction)
        assert c.spans == (bool(ref.spanning[0]) if ref.n_clusters else False)


def test_adjacency_threshold(adhesive_sweep):
    # every pair within the box is adjacent at a huge threshold: one cluster of all particles, spanning
    for c, _, _ in cluster_cases([adhesive_sweep], gap_threshold=50.0):
        assert c.n_clusters == 1 and c.largest_fraction == 1.0 and c.spans
    # no two spheres of a non-overlapping packing are within a negative gap of -0.5 a
    for c, _, _ in cluster_cases([adhesive_sweep], gap_threshold=-0.5):
        assert c.n_clusters == 0 and c.largest_fraction == 0.0 and not c.spans


def test_figure_and_command(adhesive_sweep, tmp_path):
    out = figure_clusters([adhesive_sweep], tmp_path / "c.png")
    assert out.read_bytes()[:8] == PNG
    with pytest.raises(FigureError, match="gamma0 = 0.5"):
        figure_clusters([adhesive_sweep], tmp_path / "d.png", gamma0=0.5)
    assert main(["figure", "clusters", str(adhesive_sweep), "--out", str(tmp_path / "e.png")]) == 0
    assert (tmp_path / "e.png").read_bytes()[:8] == PNG


def test_no_adhesive_case(tmp_path):
    with pytest.raises(FigureError, match="case directory"):
        cluster_cases([tmp_path])
