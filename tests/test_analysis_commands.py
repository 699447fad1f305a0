"""Whole-run analysis, `rheodem analyze` / `rheodem report`, a real short run, and speed."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from analysis_helpers import FrameSpec, RunSpec, os_stress_rows, random_packing, ss_stress_rows, write_run
from rheodem.analysis.microstructure import adhesive_force_scale
from rheodem.analysis.summary import analyze_run
from rheodem.model.box import Box
from rheodem.cli import main

REQUIRED_OS = {"flow", "n_cycles", "eta_prime", "eta_prime_err", "eta_double_prime", "eta_double_prime_err",
               "eta_star", "eta_star_err", "steady", "budget", "median_gap", "sr_attr", "sr_repl",
               "mean_overlap", "largest_cluster_fraction"}
REQUIRED_SS = {"flow", "strain", "eta_r", "eta_r_err", "steady", "budget", "median_gap", "sr_repl",
               "sr_attr", "mean_overlap", "largest_cluster_fraction"}


def pair_frames(times, strains, cycles, jitter=0.0, rng=None):
    """Frames of two chains (one spanning in x) plus a touching pair, h known."""
    rng = rng or np.random.default_rng(0)
    lx = 10.1
    a = [[0.5 + 2.02 * k, 2.0, 2.0] for k in range(5)]
    b = [[5.0, 7.0, 2.0 + 2.04 * k] for k in range(3)]
    c = [[5.0, 4.0, 8.0], [5.0 + 2.1, 4.0, 8.0]]
    pos = np.array(a + b + c, dtype=float)
    out = []
    for t, g, cyc in zip(times, strains, cycles):
        p = pos + rng.normal(0, jitter, size=pos.shape) if jitter else pos
        out.append(FrameSpec(p, np.ones(len(pos)), g, t, 0.0, 0.0, cyc, p))
    return out, Box(lx, lx, lx)


@pytest.fixture
def os_run(tmp_path):
    g0, w, nc = 0.1, 0.1, 15
    T = 2 * math.pi / w
    cols = os_stress_rows(g0, w, nc, 5.0, 1.5, noise=0.005, rng=np.random.default_rng(1),
                          shares={"stokes": 0.3, "lubrication": 0.6, "contact_normal": 0.1})
    times = np.arange(nc + 1) * T
    frames, box = pair_frames(times, g0 * np.sin(w * times), times / T, jitter=1e-4)
    spec = RunSpec(flow="oscillatory", strain_amplitude=g0, angular_frequency=w, cycles=nc,
                   box=tuple(box.lengths), hamaker=1e-2, epsilon=0.1)
    return write_run(tmp_path / "os", spec, cols, frames)


@pytest.fixture
def ss_run(tmp_path):
    cols = ss_stress_rows(0.01, 20.0, 6.2, noise=0.3, phi=0.8, transient=5.0, tau=1.0,
                          rng=np.random.default_rng(2))
    strains = np.arange(0.0, 20.01, 1.0)
    frames, box = pair_frames(strains / 0.01, strains, np.zeros_like(strains))
    spec = RunSpec(flow="steady", shear_rate=0.01, box=tuple(box.lengths), sr_repl=0.3)
    return write_run(tmp_path / "ss", spec, cols, frames)


def test_os_run_analysis_numbers(os_run):
    res = analyze_run(os_run)
    d = res.to_dict()
    assert d["flow"] == "oscillatory" and d["n_cycles"] == 15 and d["window_cycles"] == 10
    assert abs(d["eta_prime"] - 5.0) < 4 * d["eta_prime_err"]
    assert abs(d["eta_double_prime"] - 1.5) < 4 * d["eta_double_prime_err"]
    # no drift over the window, but 15 cycles are fewer than two windows: the slow-drift test
    # has no earlier window to compare with, so the run is not called steady
    assert d["window_steady"] is True and d["steady"] is False
    assert d["slow_drift"]["drift"] is None
    assert d["budget"]["lubrication"] == pytest.approx(0.6, abs=0.02)
    assert d["budget_values"]["stokes"]["value"] == pytest.approx(1.5, rel=1e-4)  # 0.3 x 5.0
    assert d["budget"]["stokes"] == pytest.approx(1.5 / d["eta_prime"], rel=1e-9)
    # frames in the last ten cycles: t >= 5 T -> 11 frames
    assert d["n_frames_used"] == 11
    # gaps: chain A 0.02 (x5), chain B 0.04 (x2), pair C 0.1 -> median 0.02
    assert d["median_gap"] == pytest.approx(0.02, abs=1e-3)
    fa = adhesive_force_scale(1e-2, d["median_gap"], 0.1, 1.0)
    assert d["adhesive_force"] == pytest.approx(fa)
    assert d["sr_attr"] == pytest.approx(6 * math.pi * 1e-3 * 0.01 / fa)
    assert d["sr_repl"] is None
    # hydroclusters (gap < 0.05): chain A (5, spanning) and chain B (3) of N = 10
    assert d["largest_cluster_fraction"] == pytest.approx(0.5)
    assert d["spanning_fraction"] == 1.0 and d["n_clusters"] == 2
    assert d["mean_overlap"] == 0.0
    assert d["reversible"] is True  # jitter 1e-4: MSD ~ 6e-8 per cycle
    assert d["fabric_xy_zero_strain"] == pytest.approx(0.0, abs=1e-3)
    assert REQUIRED_OS <= set(d)
    json.dumps(d, allow_nan=False)


def test_ss_run_analysis_numbers(ss_run):
    d = analyze_run(ss_run).to_dict()
    assert d["flow"] == "steady" and d["strain"] == pytest.approx(20.0)
    assert abs(d["eta_r"] - 6.2) < 4 * d["eta_r_err"]
    assert d["discarded_strain"] > 1.0
    assert d["n1"] == pytest.approx(-0.5) and d["n2"] == pytest.approx(-1.0)
    assert d["pressure"] == pytest.approx(3.0)
    assert d["sr_repl"] == pytest.approx(0.3) and d["sr_attr"] is None
    assert d["budget"]["contact_normal"] == pytest.approx(0.3)
    assert REQUIRED_SS <= set(d)
    d2 = analyze_run(ss_run, discard_strain=10.0).to_dict()
    assert d2["discarded_strain"] == pytest.approx(10.0) and d2["n_frames_used"] == 11


def test_analyze_command_text_and_json(os_run, ss_run, capsys):
    assert main(["analyze", str(os_run), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert REQUIRED_OS <= set(d)
    assert main(["analyze", str(os_run), "--json", "--window", "5"]) == 0
    assert json.loads(capsys.readouterr().out)["window_cycles"] == 5
    assert main(["analyze", str(ss_run)]) == 0
    out = capsys.readouterr().out
    assert "eta_r =" in out and "stress budget" in out and "median gap" in out


def test_commands_errors_exit_1(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "missing")]) == 1
    assert "not a run directory" in capsys.readouterr().err
    (tmp_path / "run.json").write_text("{}")
    assert main(["analyze", str(tmp_path)]) == 1
    assert "no stress.csv" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 1
    assert "no stress.csv" in capsys.readouterr().err


def test_report_writes_html_and_pngs(os_run, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(os_run), "--out", str(out)]) == 0
    html = (out / "report.html").read_text()
    for name in ("stress_signal", "viscoelastic", "lissajous", "budget", "gap_histogram", "hydroclusters"):
        png = out / f"{name}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f'alt="{name}"' in html
    assert html.count("data:image/png;base64,") == 6
    assert json.loads((out / "summary.json").read_text())["flow"] == "oscillatory"


def test_real_short_run(tmp_path, capsys):
    """A real `rheodem run` (40 spheres, 3 cycles) analysed end to end."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text("""
[system]
n_particles = 40
volume_fraction = 0.3
seed = 3
[flow]
type = "oscillatory"
strain_amplitude = 0.2
angular_frequency = 10.0
cycles = 3
[attraction]
hamaker = 0.01
[output]
stress_samples_per_cycle = 40
frames_per_cycle = 2
""")
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    res = analyze_run(out)
    d = res.to_dict()
    assert d["n_cycles"] == 3 and d["window_cycles"] == 3
    # the stress budget adds up, Stokes is 2 mu E (1 + 2.5 phi) -> eta'_stokes = 1 + 2.5 phi
    assert sum(d["budget"].values()) == pytest.approx(1.0, rel=1e-9)
    assert d["budget_values"]["stokes"]["value"] == pytest.approx(1 + 2.5 * res.run.volume_fraction, rel=1e-3)
    assert d["eta_prime"] > 1 + 2.5 * 0.3 - 0.1
    assert 0.0 < d["median_gap"] < 0.2
    assert d["sr_attr"] > 0 and d["n_frames_used"] >= 3
    # the per-cycle eta' from the library equals the sum of the rows' exact step integrals over
    # the cycle (dense output, the default in OS), and the trapezoid over the rows to its error
    s = res.run.stress
    T = 2 * math.pi / 10.0
    assert res.run.meta["integrator"]["sample_times"] == "interpolated"
    sel = (s["t"] >= 2 * T - 1e-12) & (s["t"] <= 3 * T + 1e-12)
    after = (s["t"] > 2 * T + 1e-12) & (s["t"] <= 3 * T + 1e-12)
    integ = sum(np.asarray(s[k])[after].sum() for k in s if k.startswith("int_cos_sxy_"))
    assert res.rheology.eta_prime[-1] == pytest.approx(2 / (T * 0.2 * 10.0) * integ, rel=1e-12)
    eta1 = 2 / (T * 0.2 * 10.0) * np.trapezoid(s["sxy"][sel] * np.cos(10.0 * s["t"][sel]), s["t"][sel])
    assert res.rheology.eta_prime[-1] == pytest.approx(eta1, rel=2e-3)


def test_analysis_speed_500_particles(tmp_path):
    """Pair search, gaps, fabric, clusters and MSD: milliseconds per 500-particle frame."""
    rng = np.random.default_rng(3)
    pos, radii, box = random_packing(500, 0.4, rng)
    g0, w, nc, nf = 0.1, 0.1, 10, 200
    T = 2 * math.pi / w
    times = np.arange(nf) * nc * T / nf
    frames = []
    for t in times:
        p = pos + rng.normal(0, 0.01, size=pos.shape)
        frames.append(FrameSpec(p, radii, g0 * math.sin(w * t), t, 0.0, 0.0, t / T, p))
    cols = os_stress_rows(g0, w, nc, 5.0, 1.5, noise=0.01, rng=rng)
    spec = RunSpec(flow="oscillatory", strain_amplitude=g0, angular_frequency=w, cycles=nc,
                   box=tuple(box.lengths))
    run = write_run(tmp_path / "big", spec, cols, frames)
    analyze_run(run, max_frames=2)  # warm-up (numba cache)
    t0 = time.perf_counter()
    d = analyze_run(run).to_dict()
    elapsed = time.perf_counter() - t0
    assert d["n_frames_used"] == nf
    assert elapsed < 8.0, f"{elapsed:.1f} s for {nf} frames"


def test_report_steady_shear(ss_run, tmp_path, capsys):
    out = tmp_path / "rep_ss"
    assert main(["report", str(ss_run), "--out", str(out), "--discard", "5"]) == 0
    names = sorted(p.stem for p in out.glob("*.png"))
    assert names == ["budget", "gap_histogram", "hydroclusters", "stress_signal"]
    d = json.loads((out / "summary.json").read_text())
    assert d["discarded_strain"] == pytest.approx(5.0)
