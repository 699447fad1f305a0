"""Initial packings, the configuration file reader and configuration validation."""

import time
from pathlib import Path

import numpy as np
import pytest

from rheodem.config import ConfigError, load_config, resolve_config
from rheodem.model.neighbors import brute_force_pairs
from rheodem.model.packing import bidisperse_counts, random_packing, read_configuration

SHARED = Path(__file__).resolve().parents[2] / "shared" / "configurations"


@pytest.mark.parametrize("phi,lam", [(0.4, 1.0), (0.55, 1.4), (0.3, 2.0)])
def test_random_packing_non_overlapping_and_exact_phi(phi, lam):
    pk = random_packing(400, phi, lam, 0.5, seed=11)
    assert pk.volume_fraction == pytest.approx(phi, rel=1e-12)
    pi, pj = brute_force_pairs(pk.positions, pk.radii, pk.box.lx, pk.box.ly, pk.box.lz, 0.0, 0.0)
    assert len(pi) == 0
    assert ((pk.positions >= 0) & (pk.positions < pk.box.lengths)).all()


def test_random_packing_reproducible_from_seed():
    a = random_packing(200, 0.5, 1.4, 0.5, seed=5)
    b = random_packing(200, 0.5, 1.4, 0.5, seed=5)
    c = random_packing(200, 0.5, 1.4, 0.5, seed=6)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.radii, b.radii)
    assert not np.array_equal(a.positions, c.positions)


def test_bidisperse_counts_match_authors_seed():
    assert bidisperse_counts(500, 1.4, 0.5) == (366, 134)
    n_s, n_l = bidisperse_counts(10000, 1.4, 0.3)
    share = n_l * 1.4**3 / (n_s + n_l * 1.4**3)
    assert share == pytest.approx(0.3, abs=1e-3)


def test_packing_32000_is_fast():
    t0 = time.perf_counter()
    pk = random_packing(32000, 0.55, 1.4, 0.5, seed=1)
    assert time.perf_counter() - t0 < 60
    assert pk.volume_fraction == pytest.approx(0.55)


@pytest.mark.skipif(not SHARED.exists(), reason="shared configurations not beside the checkout")
def test_read_authors_configuration_with_axis_map():
    path = SHARED / "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat"
    pk = read_configuration(path, "yzx")
    raw = np.loadtxt(path, comments="#")
    assert np.allclose(pk.positions[:, 0], raw[:, 1] % pk.box.lx)
    assert np.allclose(pk.positions[:, 1], raw[:, 2] % pk.box.ly)
    assert np.allclose(pk.positions[:, 2], raw[:, 0] % pk.box.lz)
    assert pk.volume_fraction == pytest.approx(0.4, rel=1e-9)
    assert (pk.radii == 1.4).sum() == 134


def test_defaults_follow_model():
    cfg = resolve_config({})
    assert cfg["contact"]["kn"] == 1e4
    assert cfg["contact"]["kt"] == pytest.approx(1e4 * 2 / 7)
    assert cfg["contact"]["friction"] == 0.5
    assert cfg["lubrication"] == {"inner_cutoff": 0.001, "outer_cutoff": 0.2}
    assert "repulsion" not in cfg and "attraction" not in cfg


@pytest.mark.parametrize("raw,needle", [
    ({"system": {"volume_fraction": 0.64}}, "[system] volume_fraction: must be a float in (0, 0.64)"),
    ({"system": {"volume_fraction": 0.62}}, "up to 0.60"),
    ({"system": {"n_particles": -5}}, "[system] n_particles: must be a int in [2,"),
    ({"system": {"size_ratio": 0.5}}, "[system] size_ratio"),
    ({"contact": {"kN": 1.0}}, "did you mean 'kn'"),
    ({"flw": {}}, "unknown section 'flw'"),
    ({"flow": {"type": "oscillatory", "angular_frequency": 0.1}}, "[flow] strain_amplitude: required"),
    ({"flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 0.1, "shear_rate": 1.0}},
     'only for type = "steady"'),
    ({"flow": {"type": "sinus"}}, '[flow] type: must be one of "steady", "oscillatory"'),
    ({"repulsion": {"debye_length": 0.05}}, "exactly one of 'force'"),
    ({"repulsion": {"force": 1.0, "sr": 1.0}}, "exactly one of 'force'"),
    ({"attraction": {}}, "[attraction] hamaker: required"),
    ({"lubrication": {"inner_cutoff": 0.05, "outer_cutoff": 0.04}}, "must be smaller than"),
    ({"integrator": {"dt": -1.0}}, "[integrator] dt"),
    ({"integrator": {"type": "verlet"}}, "[integrator] type"),
    ({"output": {"stress_samples_per_cycle": 2}}, "[output] stress_samples_per_cycle"),
    ({"system": {"seed": "one"}}, "[system] seed"),
])
def test_bad_config_names_key_and_range(raw, needle):
    with pytest.raises(ConfigError) as err:
        resolve_config(raw)
    assert needle in str(err.value)


def test_config_file_relative_configuration(tmp_path):
    conf = tmp_path / "c.dat"
    conf.write_text("# np1 np2 vf lx ly lz vf1 vf2 disp\n# 2 0 0.01 20 20 20 0.01 0 0\n1 1 1 1\n5 5 5 1\n")
    toml = tmp_path / "case.toml"
    toml.write_text('[system]\nconfiguration = "c.dat"\n')
    cfg = load_config(toml)
    assert cfg["system"]["configuration"] == str(conf)
    toml.write_text('[system]\nconfiguration = "c.dat"\nn_particles = 10\n')
    with pytest.raises(ConfigError, match="not allowed together"):
        load_config(toml)


def test_integrator_type_default_and_inference():
    from rheodem.config import SCHEMA

    cfg = resolve_config({})
    # the scheme defaults to "auto", resolved (and recorded) by the flow: heun_events in
    # (overdamped) steady shear
    assert SCHEMA["integrator"]["scheme"].default == "auto"
    assert cfg["integrator"]["type"] == "overdamped" and cfg["integrator"]["scheme"] == "heun_events"
    # the inertial scheme's parameters without a type mean the inertial scheme
    assert resolve_config({"integrator": {"dt": 2e-4, "density": 1.0}})["integrator"]["type"] == "inertial"
    assert resolve_config({"integrator": {"dt": 1e-2, "adaptive": False}})["integrator"]["type"] == "overdamped"
    assert resolve_config({"integrator": {"type": "overdamped", "density": 1.0}})["integrator"]["type"] == "overdamped"
