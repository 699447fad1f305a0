"""Stable case identities: what the user set, not the installed version's defaults; sweep
directories written by rheodem 0.2.0 are picked up and their finished cases never run again."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from rheodem.config import SCHEMA, Field
from rheodem.sweep.execute import inspect_case, run_sweep
from rheodem.sweep.identity import find_case_dir, identity_hash, recorded_matches, user_config
from rheodem.sweep.spec import load_sweep

from sweep_helpers import TINY_OS, TINY_SS, write_sweep

FIXTURE = Path(__file__).parent / "data" / "sweep_0_2_0"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "configurations"
#: The case directories rheodem 0.2.0 wrote for tests/data/sweep_0_2_0/tiny.toml.
V020_HASHES = {"19de234e4972", "1c0a6bf934db", "b849bfb2898b", "c7ca9e9a2c7c"}


def _hashes(path: Path) -> list[str]:
    return [c.hash for c in load_sweep(path).cases]


@pytest.fixture
def new_key(monkeypatch):
    """A later release's key with a default (behaviour unchanged at its default)."""
    monkeypatch.setitem(SCHEMA["contact"], "rolling_friction", Field("float", 0.0, "rolling friction", 0.0, 1.0))


def _fixture_copy(tmp_path: Path) -> Path:
    dst = tmp_path / "sweep_0_2_0"
    shutil.copytree(FIXTURE, dst)
    return dst


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_adding_a_key_with_a_default_changes_no_hash(tmp_path, monkeypatch):
    path = write_sweep(tmp_path, grid='"system.seed" = [1, 2]\n"contact.friction" = [0.5, 1.0]')
    before = load_sweep(path).cases
    monkeypatch.setitem(SCHEMA["contact"], "rolling_friction", Field("float", 0.0, "rolling friction", 0.0, 1.0))
    after = load_sweep(path).cases
    assert [c.hash for c in after] == [c.hash for c in before]
    # the identity of 0.2.0 (the resolved configuration) would have changed for every case
    assert all(a.legacy_hash != b.legacy_hash for a, b in zip(after, before))
    assert "rolling_friction" in after[0].config["contact"]


def test_identity_is_what_the_user_set_normalised(tmp_path):
    a = write_sweep(tmp_path / "a", zip_='"flow.cycles" = [2, 3]', base=TINY_OS.replace("cycles = 3\n", ""))
    b = write_sweep(tmp_path / "b", zip_='"flow.cycles" = [2.0, 3.0]', base=TINY_OS.replace("cycles = 3\n", ""))
    c = write_sweep(tmp_path / "c", zip_="flow.cycles = [2, 3]", base=TINY_OS.replace("cycles = 3\n", ""))
    assert _hashes(a) == _hashes(b) == _hashes(c)
    case = load_sweep(a).cases[0]
    assert case.identity["flow"]["cycles"] == 2.0
    assert "lubrication" not in case.identity  # defaults are not part of the identity
    # a value given explicitly is what the user set, even when it equals today's default
    d = write_sweep(tmp_path / "d", zip_='"flow.cycles" = [2, 3]',
                    base=TINY_OS.replace("cycles = 3\n", "").replace("[integrator]", "[lubrication]\n"
                                                                       "inner_cutoff = 0.001\n\n[integrator]"))
    assert _hashes(d) != _hashes(a)


def test_a_configuration_file_is_identified_by_its_content(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "study").mkdir()
    (tmp_path / "data" / "c.dat").write_text("4\n0 0 0 1\n")
    u1 = user_config({"system": {"configuration": "../data/c.dat"}}, {}, tmp_path / "study")
    u2 = user_config({"system": {"configuration": str(tmp_path / "data" / "c.dat")}}, {}, tmp_path / "study")
    (tmp_path / "moved").mkdir()
    shutil.copy(tmp_path / "data" / "c.dat", tmp_path / "moved" / "c.dat")
    u3 = user_config({"system": {"configuration": "c.dat"}}, {}, tmp_path / "moved")
    assert u1 == u2 == u3 and u1["system"]["configuration"].startswith("sha256:")
    (tmp_path / "moved" / "c.dat").write_text("4\n0 0 0 2\n")
    assert user_config({"system": {"configuration": "c.dat"}}, {}, tmp_path / "moved") != u1


def test_two_cases_that_resolve_alike_are_refused(tmp_path):
    from rheodem.sweep.spec import SweepError

    # "auto" is "euler" in steady shear: two identities (what the user set), one configuration
    path = write_sweep(tmp_path, grid='"integrator.scheme" = ["auto", "euler"]')
    with pytest.raises(SweepError, match="same configuration"):
        load_sweep(path)


def test_recorded_matches_allows_only_new_unset_keys():
    old = {"contact": {"kn": 1.0, "friction": 0.5}}
    new = {"contact": {"kn": 1.0, "friction": 0.5, "rolling": 0.0}}
    assert recorded_matches(old, new, {"contact": {"friction": 0.5}})
    assert not recorded_matches(old, new, {"contact": {"rolling": 0.0}})  # set by the user: not in the old run
    assert not recorded_matches(old, new, None)
    assert not recorded_matches({"contact": {"kn": 2.0, "friction": 0.5}}, new, {})  # a changed default
    assert not recorded_matches({"contact": {"kn": 1.0, "friction": 0.5, "gone": 1}}, new, {})  # a removed key


def test_fixture_is_what_0_2_0_wrote():
    names = {p.name for p in (FIXTURE / "tiny" / "cases").iterdir()}
    assert names == V020_HASHES
    for d in (FIXTURE / "tiny" / "cases").iterdir():
        assert json.loads((d / "run.json").read_text())["status"] == "finished"
        assert "identity" not in json.loads((d / "case.json").read_text())
    # 0.2.0 named a case by the hash of its resolved configuration; keys added since 0.2.0
    # ([flow] absorbing_stop, [analysis] activity_threshold) change that hash, so the legacy
    # directories are found by their case.json (the same swept parameters, a recorded
    # configuration that differs only by keys added since and not set by the user)
    cases = load_sweep(FIXTURE / "tiny.toml").cases
    assert {find_case_dir(FIXTURE / "tiny", c).name for c in cases} == V020_HASHES


@pytest.mark.parametrize("upgrade", [False, True], ids=["this version", "with a key added later"])
def test_a_0_2_0_sweep_directory_is_picked_up_as_finished(tmp_path, request, upgrade):
    if upgrade:
        request.getfixturevalue("new_key")
    root = _fixture_copy(tmp_path)
    spec = load_sweep(root / "tiny.toml")
    sweep_dir = root / "tiny"
    stress = {d.name: _digest(d / "stress.csv") for d in (sweep_dir / "cases").iterdir()}
    # before anything is renamed (--dry-run): every case found, finished
    for case in spec.cases:
        d = find_case_dir(sweep_dir, case)
        assert d.name in V020_HASHES
        assert inspect_case(d, case.config, identity=case.identity) == "finished"
    lines: list[str] = []
    result = run_sweep(spec, sweep_dir, quiet=True, on_update=lines.append)
    assert result.ok
    assert result.count(action="skipped") == 4
    assert result.n_workers == 0  # nothing submitted: no cluster started
    names = {p.name for p in (sweep_dir / "cases").iterdir()}
    assert names == {c.hash for c in spec.cases}  # renamed to the identities
    for case in spec.cases:
        d = sweep_dir / "cases" / case.hash
        doc = json.loads((d / "case.json").read_text())
        assert doc["identity"] == case.identity and doc["legacy_hash"] in V020_HASHES
        assert _digest(d / "stress.csv") == stress[doc["legacy_hash"]]  # the run untouched
        assert not (d / "checkpoint.npz").exists()  # and not run again
    status = json.loads((sweep_dir / "sweep.json").read_text())
    assert {c["hash"] for c in status["cases"]} == names
    # a second sweep finds them under their new names
    again = run_sweep(load_sweep(root / "tiny.toml"), sweep_dir, quiet=True)
    assert again.count(action="skipped") == 4


def test_a_legacy_directory_of_another_case_is_not_taken(tmp_path):
    root = _fixture_copy(tmp_path)
    sweep_file = root / "tiny.toml"
    sweep_file.write_text(sweep_file.read_text().replace("[0.5, 1.0]", "[0.5, 2.0]"))
    spec = load_sweep(sweep_file)
    taken = {find_case_dir(root / "tiny", c).name for c in spec.cases}
    assert len(taken & V020_HASHES) == 2  # the friction = 0.5 cases only
    assert {find_case_dir(root / "tiny", c).name for c in spec.cases if c.params["contact.friction"] == 2.0} == \
        {c.hash for c in spec.cases if c.params["contact.friction"] == 2.0}


def test_collect_reads_a_0_2_0_directory(tmp_path):
    from rheodem.sweep.collect import collect

    rows = collect(_fixture_copy(tmp_path) / "tiny")
    assert len(rows) == 4 and all(r["status"] == "finished" for r in rows)
    assert {r["size_ratio"] for r in rows} == {1.0}
    assert {r["n_particles"] for r in rows} == {40}


@pytest.mark.skipif(not SHARED.exists(), reason="shared configurations not beside the checkout")
def test_collect_takes_n_phi_and_size_ratio_of_a_configuration_file(tmp_path):
    from rheodem.sweep.collect import collect
    from rheodem.sweep.execute import prepare_case

    conf = SHARED / "D3N500VF0.4Bidi1.4_0.5Cubic_1_.dat"
    base = TINY_SS.replace("n_particles = 40\nvolume_fraction = 0.30\nseed = 1\n",
                           f'configuration = "{conf}"\nconfiguration_axes = "hlgd"\n')
    path = write_sweep(tmp_path, grid='"contact.friction" = [0.5, 1.0]', base=base)
    spec = load_sweep(path)
    for case in spec.cases:
        prepare_case(tmp_path / "s", case, spec)
    rows = collect(tmp_path / "s")
    assert [r["status"] for r in rows] == ["pending", "pending"]
    for r in rows:  # from the file, not the defaults (N = 500, phi = 0.40, radius ratio 1.4)
        assert r["n_particles"] == 500
        assert r["volume_fraction"] == pytest.approx(0.40, abs=1e-9)
        assert r["size_ratio"] == pytest.approx(1.4)
