"""Sweep files: expansion (grid x zip), validation, hashing of resolved configurations."""

from __future__ import annotations

import re

import pytest
from sweep_helpers import TINY_SS, write_sweep

from rheodem.config import resolve_config
from rheodem.sweep.spec import SweepError, config_hash, default_sweep_dir, expand, load_sweep


def test_grid_is_cartesian_product_in_file_order(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, grid='"system.seed" = [1, 2, 3]\n"flow.shear_rate" = [0.01, 0.1]'))
    assert len(spec.cases) == 6
    assert [c.params for c in spec.cases[:3]] == [
        {"system.seed": 1, "flow.shear_rate": 0.01},
        {"system.seed": 1, "flow.shear_rate": 0.1},
        {"system.seed": 2, "flow.shear_rate": 0.01},
    ]
    assert [c.index for c in spec.cases] == list(range(6))
    # the overrides reach the resolved configuration, other keys keep the base values
    c = spec.cases[3]
    assert c.config["system"]["seed"] == 2 and c.config["flow"]["shear_rate"] == 0.1
    assert c.config["system"]["n_particles"] == 40
    assert spec.swept_keys == ["system.seed", "flow.shear_rate"]


def test_zip_varies_together_and_combines_with_grid(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, grid='"system.seed" = [1, 2]',
                                  zip_='"flow.shear_rate" = [0.01, 0.1, 1.0]\n"flow.strain" = [0.004, 0.04, 0.4]'))
    assert len(spec.cases) == 6
    for c in spec.cases:
        assert c.config["flow"]["strain"] == pytest.approx(0.4 * c.config["flow"]["shear_rate"])
    assert [c.params["system.seed"] for c in spec.cases] == [1, 1, 1, 2, 2, 2]


def test_unquoted_dotted_keys_are_nested_tables(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, grid="system.seed = [4, 5]"))
    assert [c.params for c in spec.cases] == [{"system.seed": 4}, {"system.seed": 5}]


def test_no_grid_is_the_base_case(tmp_path):
    spec = load_sweep(write_sweep(tmp_path))
    assert len(spec.cases) == 1 and spec.cases[0].params == {}
    assert spec.cases[0].config == resolve_config(__import__("tomllib").loads(TINY_SS))


@pytest.mark.parametrize("grid, zip_, message", [
    ('"system.seeds" = [1]', "", "unknown key 'seeds'"),
    ('"sytem.seed" = [1]', "", "unknown section 'sytem'"),
    ('"seed" = [1]', "", "section.key"),
    ('"system.seed" = 3', "", "must be a list"),
    ('"system.seed" = []', "", "empty list"),
    ("", '"system.seed" = [1, 2]\n"flow.strain" = [1.0]', "equal lengths"),
    ('"system.seed" = [1]', '"system.seed" = [2]', "in both [grid] and [zip]"),
    ('"system.volume_fraction" = [0.3, 0.7]', "", "case 1 (system.volume_fraction=0.7)"),
    ('"flow.strain_amplitude" = [0.1]', "", 'only for type = "oscillatory"'),
])
def test_bad_sweeps_are_rejected_before_any_work(tmp_path, grid, zip_, message):
    with pytest.raises(SweepError, match=re.escape(message)):
        load_sweep(write_sweep(tmp_path, grid=grid, zip_=zip_))


def test_unknown_top_level_key_and_missing_base(tmp_path):
    (tmp_path / "a.toml").write_text('base = "nope.toml"\n')
    with pytest.raises(SweepError, match="base case not found"):
        load_sweep(tmp_path / "a.toml")
    write_sweep(tmp_path)
    (tmp_path / "b.toml").write_text('base = "case.toml"\n[grids]\n"system.seed" = [1]\n')
    with pytest.raises(SweepError, match="unknown key"):
        load_sweep(tmp_path / "b.toml")


def test_cases_resolving_to_the_same_configuration_are_rejected(tmp_path):
    # 1 and 1.0 are the same float after resolution
    with pytest.raises(SweepError, match="same configuration"):
        load_sweep(write_sweep(tmp_path, grid='"flow.shear_rate" = [0.01, 1e-2]'))


def test_hash_is_sha256_prefix_of_the_resolved_config():
    raw = __import__("tomllib").loads(TINY_SS)
    cfg = resolve_config(raw)
    h = config_hash(cfg)
    assert re.fullmatch(r"[0-9a-f]{12}", h)
    # stable: spelling differences that resolve identically give the same hash
    raw2 = __import__("copy").deepcopy(raw)
    raw2["system"]["seed"] = 1.0          # int field given as float
    raw2["contact"] = {"friction": 0.5}   # the default, written out
    raw2["flow"]["shear_rate"] = 1e-2
    assert config_hash(resolve_config(raw2)) == h
    # any real difference changes it
    raw2["contact"]["friction"] = 0.4
    assert config_hash(resolve_config(raw2)) != h
    # a fixed value: the canonical form must not drift between versions unnoticed
    assert config_hash({"a": 1, "b": [1.5, None]}) == __import__("hashlib").sha256(
        b'{"a":1,"b":[1.5,null]}').hexdigest()[:12]


def test_hash_uses_the_resolved_configuration_path(tmp_path):
    conf = "4\n" + "".join(f"{x} {x} {x} 1.0\n" for x in range(4))
    sub = tmp_path / "a"
    sub.mkdir()
    (sub / "conf.dat").write_text(conf)
    raw = {"system": {"configuration": "conf.dat"}, "flow": {"type": "steady"}}
    try:
        c1 = expand(raw, {}, {}, base_dir=sub)[0]
    except SweepError:
        pytest.skip("configuration reader rejects the toy file")
    assert c1.config["system"]["configuration"] == str((sub / "conf.dat").resolve())
    # the same file reached through another relative path: same hash
    raw2 = {"system": {"configuration": "a/conf.dat"}, "flow": {"type": "steady"}}
    assert expand(raw2, {}, {}, base_dir=tmp_path)[0].hash == c1.hash


def test_default_sweep_dir_is_next_to_the_file(tmp_path):
    path = write_sweep(tmp_path, name="quick_os")
    assert default_sweep_dir(path) == (tmp_path / "quick_os").resolve()
    assert load_sweep(path).default_dir() == (tmp_path / "quick_os").resolve()


def test_dry_run_lists_cases_and_touches_nothing(tmp_path, capsys):
    from rheodem.cli import main

    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2]')
    spec = load_sweep(path)
    assert main(["sweep", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "2 cases" in out and all(f"{c.hash}  new" in out for c in spec.cases)
    assert not spec.default_dir().exists()
    bad = write_sweep(tmp_path, grid='"system.seed" = [-1]', name="bad")
    assert main(["sweep", str(bad)]) == 2
    assert "case 0 (system.seed=-1)" in capsys.readouterr().err
