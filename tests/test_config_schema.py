"""The typed configuration sections and the JSON Schema, both made from the one SCHEMA."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest

from rheodem.config import OPTIONAL_SECTIONS, SCHEMA, ConfigError, load_config, resolve_config
from rheodem.sections import SECTION_TYPES, Config, FlowSegment, as_config, json_schema

jsonschema = pytest.importorskip("jsonschema")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _case_configs() -> list[Path]:
    """Every example TOML that is a case configuration (a sweep file has a top-level ``base``)."""
    out = []
    for path in sorted(EXAMPLES.rglob("*.toml")):
        if "results" in path.parts:
            continue
        if "base" not in tomllib.loads(path.read_text()):
            out.append(path)
    return out


CASES = _case_configs()


def test_there_are_example_configurations():
    names = {p.name for p in CASES}
    assert {"quick.toml", "reference_hlgd.toml", "case_os.toml", "case_ss.toml", "sequence.toml"} <= names


def test_the_schema_is_valid_draft_07():
    jsonschema.Draft7Validator.check_schema(json_schema())


@pytest.mark.parametrize("path", CASES, ids=lambda p: str(p.relative_to(EXAMPLES)))
def test_every_example_configuration_validates(path):
    jsonschema.Draft7Validator(json_schema()).validate(tomllib.loads(path.read_text()))


def test_the_schema_has_every_key_and_rejects_what_the_loader_rejects():
    schema = json_schema()
    assert list(schema["properties"]) == list(SCHEMA)
    for section, fields in SCHEMA.items():
        assert list(schema["properties"][section]["properties"]) == list(fields)
    validator = jsonschema.Draft7Validator(schema)
    for bad in ({"sytem": {}}, {"system": {"n_particle": 5}}, {"system": {"volume_fraction": 0.7}},
                {"flow": {"type": "oscillatory", "cycles": 2}}, {"integrator": {"scheme": "rk4"}},
                {"attraction": {}}, {"flow": {"type": "sequence", "segments": [{"strain": 1.0}]}}):
        assert not validator.is_valid(bad), bad
        with pytest.raises(ConfigError):
            resolve_config(bad)
    assert validator.is_valid({"flow": {"type": "oscillatory", "strain_amplitude": 0.1, "angular_frequency": 1.0}})


def test_rheodem_schema_prints_it(capsys, tmp_path):
    from rheodem.cli import main

    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == json_schema()
    assert main(["schema", "--out", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text()) == json_schema()


def test_sections_are_the_schema_frozen_and_typed():
    assert list(SECTION_TYPES) == list(SCHEMA)
    for name, cls in SECTION_TYPES.items():
        assert [f.name for f in dataclasses.fields(cls)] == list(SCHEMA[name])
        assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    assert [f.name for f in dataclasses.fields(Config)] == list(SCHEMA)
    hints = {f.name: f.type for f in dataclasses.fields(SECTION_TYPES["flow"])}
    assert hints["strain_amplitude"] == (float | None) and hints["until_steady"] is bool


@pytest.mark.parametrize("path", CASES, ids=lambda p: str(p.relative_to(EXAMPLES)))
def test_typed_view_gives_the_resolved_dict_back(path):
    try:
        cfg = load_config(path)
    except ConfigError as exc:  # a partial base case (its sweep completes it)
        pytest.skip(str(exc))
    config = as_config(cfg)
    assert config.to_dict() == cfg
    assert json.dumps(config.to_dict()) == json.dumps(cfg)  # key order too (run.json)
    for section in OPTIONAL_SECTIONS:
        assert (getattr(config, section) is None) == (section not in cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.flow.type = "steady"
    assert as_config(config) is config


def test_segments_are_typed():
    cfg = resolve_config({"flow": {"type": "sequence", "segments": [{"shear_rate": 0.01, "strain": 1},
                                                                     {"shear_stress": 0.1, "duration": 5}]},
                          "integrator": {"scheme": "euler"}})
    segs = as_config(cfg).flow.segments
    assert isinstance(segs, tuple) and all(isinstance(s, FlowSegment) for s in segs)
    assert segs[1].shear_stress == 0.1 and segs[0].strain == 1.0


def test_an_older_dict_gets_the_defaults_of_new_keys_and_unknown_keys_are_refused():
    cfg = resolve_config({})
    del cfg["contact"]["normal_damping"]
    assert as_config(cfg).contact.normal_damping == SCHEMA["contact"]["normal_damping"].default
    cfg["contact"]["bogus"] = 1
    with pytest.raises(ValueError, match="bogus"):
        as_config(cfg)
