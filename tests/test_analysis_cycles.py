"""Per-cycle viscosities of a long OS log and the fast column reader of stress.csv."""

from __future__ import annotations

import math

import numpy as np
import pytest
from analysis_helpers import os_stress_rows, write_stress_csv

from rheodem.analysis.cycles import CycleViscosity, read_stress_columns
from rheodem.analysis.rheology import OscillatoryShearRheology


def test_same_numbers_as_the_run_analysis_with_uneven_samples():
    rng = np.random.default_rng(0)
    cols = os_stress_rows(0.05, 0.5, 12, 6.0, 0.4, samples_per_cycle=64, noise=1e-4, jitter=0.3, i3=0.002,
                          shares={"stokes": 0.2, "lubrication": 0.5, "contact_normal": 0.2,
                                  "contact_tangential": 0.1}, rng=rng)
    cv = CycleViscosity(0.05, 0.5).compute(cols)
    ref = OscillatoryShearRheology(0.05, 0.5).compute(cols)
    assert cv.n.tolist() == list(range(1, 13)) and cv.n_cycles == 12
    assert np.allclose(cv.eta_prime, ref.eta_prime, rtol=1e-13, atol=1e-13)
    assert np.allclose(cv.eta_double_prime, ref.eta_double_prime, rtol=1e-13, atol=1e-13)
    assert np.allclose(cv.eta_star, ref.eta_star, rtol=1e-13)
    assert np.allclose(cv.gamma_tot, ref.gamma_tot)
    assert np.allclose(cv.eta_prime, 6.0, atol=0.01) and np.allclose(cv.eta_double_prime, 0.4, atol=0.01)
    parts = cv.eta_prime_contributions
    assert parts["repulsion"] is not None and np.allclose(parts["repulsion"], 0.0)
    assert np.allclose(parts["contact"], 0.3 * 6.0, atol=0.01)  # normal + tangential
    assert np.allclose(sum(parts.values()), cv.eta_prime, rtol=1e-12)


def test_logs_without_whole_cycles_or_starting_late():
    cols = os_stress_rows(0.1, 1.0, 3, 5.0, 0.0, samples_per_cycle=50)
    part = {k: v[:40] for k, v in cols.items()}
    cv = CycleViscosity(0.1, 1.0).compute(part)
    assert cv.n_cycles == 0 and cv.eta_star.size == 0 and cv.eta_prime_contributions["stokes"] is None
    late = {k: v[30:] for k, v in cols.items()}  # starts inside cycle 1: cycles 2 and 3 only
    cv = CycleViscosity(0.1, 1.0).compute(late)
    assert cv.n.tolist() == [2, 3] and np.allclose(cv.eta_prime, 5.0, atol=1e-3)
    no_parts = {k: cols[k] for k in ("t", "sxy")}
    assert all(v is None for v in CycleViscosity(0.1, 1.0).compute(no_parts).eta_prime_contributions.values())


def test_bad_input():
    cols = os_stress_rows(0.1, 1.0, 2, 5.0, 0.0)
    with pytest.raises(KeyError, match="'sxy'"):
        CycleViscosity(0.1, 1.0).compute({"t": cols["t"]})
    back = dict(cols)
    back["t"] = cols["t"][::-1].copy()
    with pytest.raises(ValueError, match="not increasing"):
        CycleViscosity(0.1, 1.0).compute(back)
    with pytest.raises(ValueError, match="> 0"):
        CycleViscosity(0.0, 1.0)
    with pytest.raises(AttributeError, match="compute"):
        _ = CycleViscosity(0.1, 1.0).eta_star


def test_reader_engines_agree_and_skip_a_torn_line(tmp_path):
    cols = os_stress_rows(0.1, 1.0, 4, 5.0, 0.3, noise=0.001)
    path = tmp_path / "stress.csv"
    write_stress_csv(path, cols)
    with path.open("a") as fh:
        fh.write("401,25.1,0.0")  # a row being written
    a = read_stress_columns(path, engine="pyarrow")
    b = read_stress_columns(path, engine="numpy")
    assert set(a) == {"t", "sxy", "sxy_stokes", "sxy_lubrication", "sxy_contact_normal", "sxy_contact_tangential",
                      "sxy_repulsion", "sxy_attraction"}
    for k in a:
        assert np.array_equal(a[k], b[k]) and np.array_equal(a[k], cols[k]), k
    assert read_stress_columns(path, ["t", "missing"]).keys() == {"t"}
    empty = tmp_path / "empty.csv"
    empty.write_text("t,sxy\n")
    assert read_stress_columns(empty)["t"].size == 0
    bad = tmp_path / "bad.csv"
    bad.write_text("t,sxy\n1.0,abc\n")
    for engine in ("pyarrow", "numpy"):
        with pytest.raises(ValueError, match="not a numeric CSV"):
            read_stress_columns(bad, engine=engine)
    with pytest.raises(ValueError, match="engine"):
        read_stress_columns(path, engine="pandas")
    with pytest.raises(FileNotFoundError):
        read_stress_columns(tmp_path / "nope.csv")
    assert math.isclose(CycleViscosity(0.1, 1.0).compute(a).eta_prime.mean(), 5.0, abs_tol=0.02)
