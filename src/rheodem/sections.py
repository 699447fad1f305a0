"""Typed, frozen views of a resolved configuration, and its JSON Schema, both made from
:data:`rheodem.config.SCHEMA` (still the one declaration of every key).

Each ``[section]`` of the schema becomes a frozen dataclass whose fields are the section's
keys, in schema order, typed by their kind (``int``, ``float``, ``str``, ``bool``; ``| None``
where the key may be unset), with the key's meaning and unit in the class docstring.
:class:`Config` holds one of each (``repulsion`` and ``attraction`` are ``None`` when the
file does not switch them on), so that the physics says what it reads::

    config = as_config(load_config("examples/quick.toml"))
    config.flow.strain_amplitude        # not cfg["flow"]["strain_amplitude"]
    config.repulsion is None            # not "repulsion" in cfg

The resolved nested dict stays the serialised form (``run.json``, ``case.json``, sweep
identities): :meth:`Config.to_dict` gives it back key for key. :func:`as_config` accepts
either form, so a function converted to the typed sections still takes a dict.

:func:`json_schema` is the configuration's JSON Schema (draft-07) for editors (taplo, Even
Better TOML): ``rheodem schema > rheodem.schema.json``. It states the keys, kinds, ranges,
choices, defaults and meanings; the cross-key rules (``strain`` only in steady flows, ...)
are checked by :func:`rheodem.config.resolve_config` alone.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from rheodem.config import OPTIONAL_SECTIONS, REQUIRED, SCHEMA, SEGMENT_KEYS, Field

__all__ = ["Config", "FlowSegment", "SECTION_TYPES", "as_config", "imposed_stress_unit", "json_schema",
           "reference_rate", "section_class_name"]

#: Python type of each field kind.
_KIND_TYPES: dict[str, type] = {"int": int, "float": float, "str": str, "bool": bool}


@dataclasses.dataclass(frozen=True)
class FlowSegment:
    """One entry of ``[flow] segments`` (a sequence flow), every key resolved.

    Attributes:
        shear_rate: imposed rate [1/time], or None under imposed stress.
        shear_stress: imposed stress [``[flow] stress_units``], or None under imposed rate.
        strain: length in accumulated |strain|, or None when given as a duration.
        duration: length [time], or None when given as a strain.
        samples: stress rows over the segment (None: the output section's spacing).
        label: its name (None: ``"segment k"``).
    """

    shear_rate: float | None
    shear_stress: float | None
    strain: float | None
    duration: float | None
    samples: int | None
    label: str | None


assert tuple(f.name for f in dataclasses.fields(FlowSegment)) == SEGMENT_KEYS


def section_class_name(section: str) -> str:
    """``"system"`` -> ``"SystemSection"``."""
    return "".join(part.capitalize() for part in section.split("_")) + "Section"


def _optional(field: Field) -> bool:
    """May the resolved value be None?"""
    return field.default is None or field.default is REQUIRED


def _annotation(field: Field) -> Any:
    if field.kind == "segments":
        return tuple[FlowSegment, ...] | None
    kind = _KIND_TYPES[field.kind]
    return kind | None if _optional(field) else kind


def _section_doc(section: str, fields: Mapping[str, Field]) -> str:
    lines = [f"The ``[{section}]`` table of a resolved configuration (frozen).", "", "Attributes:"]
    lines += [f"    {key}: {field.doc} ({field.describe_range()})." for key, field in fields.items()]
    return "\n".join(lines)


def _make_section(section: str, fields: Mapping[str, Field]) -> type:
    cls = dataclasses.make_dataclass(
        section_class_name(section), [(key, _annotation(field)) for key, field in fields.items()],
        frozen=True, namespace={"__doc__": _section_doc(section, fields), "section": section})
    cls.__module__ = __name__
    return cls


#: section name -> its frozen dataclass, in schema order.
SECTION_TYPES: dict[str, type] = {name: _make_section(name, fields) for name, fields in SCHEMA.items()}
globals().update({cls.__name__: cls for cls in SECTION_TYPES.values()})
__all__ += [cls.__name__ for cls in SECTION_TYPES.values()]


def _default(field: Field) -> Any:
    return None if field.default is REQUIRED else field.default


def _section_from_dict(section: str, table: Mapping[str, Any]) -> Any:
    fields = SCHEMA[section]
    unknown = [k for k in table if k not in fields]
    if unknown:
        raise ValueError(f"[{section}]: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(fields)}")
    values = {}
    for key, field in fields.items():
        v = table.get(key, _default(field))
        if field.kind == "segments" and v is not None:
            v = tuple(s if isinstance(s, FlowSegment) else FlowSegment(**{k: s.get(k) for k in SEGMENT_KEYS})
                      for s in v)
        values[key] = v
    return SECTION_TYPES[section](**values)


def _section_to_dict(obj: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, tuple) and v and isinstance(v[0], FlowSegment):
            v = [dataclasses.asdict(s) for s in v]
        out[f.name] = v
    return out


def _config_doc() -> str:
    lines = ["A resolved configuration as typed, frozen sections (made from the schema).", "",
             "Build it with :func:`as_config` (from the resolved dict of :func:`rheodem.config.load_config` "
             "or :func:`rheodem.config.resolve_config`); :meth:`to_dict` gives the dict back.", "", "Attributes:"]
    for name in SCHEMA:
        extra = " (None: not switched on)" if name in OPTIONAL_SECTIONS else ""
        lines.append(f"    {name}: the ``[{name}]`` table, :class:`{section_class_name(name)}`{extra}.")
    return "\n".join(lines)


def _to_dict(self) -> dict[str, Any]:
    """The resolved nested dict (as in ``run.json``): every section, optional ones only when on."""
    out = {}
    for name in SCHEMA:
        sec = getattr(self, name)
        if sec is not None:
            out[name] = _section_to_dict(sec)
    return out


def _from_dict(cls, cfg: Mapping[str, Any]) -> "Config":
    """The typed view of a resolved configuration dict.

    A key the dict lacks (a run written by an older version) takes its schema default;
    an unknown section or key raises ``ValueError``.
    """
    unknown = [s for s in cfg if s not in SCHEMA]
    if unknown:
        raise ValueError(f"unknown section(s) {', '.join(unknown)}; allowed: {', '.join(SCHEMA)}")
    values = {}
    for name in SCHEMA:
        table = cfg.get(name)
        if table is None and name in OPTIONAL_SECTIONS:
            values[name] = None
        else:
            values[name] = _section_from_dict(name, table or {})
    return cls(**values)


Config = dataclasses.make_dataclass(
    "Config",
    [(name, SECTION_TYPES[name] | None if name in OPTIONAL_SECTIONS else SECTION_TYPES[name]) for name in SCHEMA],
    frozen=True,
    namespace={"__doc__": _config_doc(), "to_dict": _to_dict, "from_dict": classmethod(_from_dict)})
Config.__module__ = __name__


def as_config(cfg: Any) -> Any:
    """A :class:`Config` from a :class:`Config` (returned as is) or a resolved configuration dict."""
    if isinstance(cfg, Config):
        return cfg
    if isinstance(cfg, Mapping):
        return Config.from_dict(cfg)
    raise TypeError(f"expected a resolved configuration (dict or Config), got {type(cfg).__name__}")


# ------------------------------------------------------------------ derived values
def imposed_stress_unit(cfg: Any) -> float:
    """The stress (code units mu_f/time) of one unit of ``[flow] stress_units``: 1 (viscous),
    ``[repulsion] force`` (repulsion) or ``[contact] critical_load`` (critical_load)."""
    config = as_config(cfg)
    units = config.flow.stress_units or "viscous"
    if units == "repulsion":
        return float(config.repulsion.force)
    if units == "critical_load":
        return float(config.contact.critical_load)
    return 1.0


def reference_rate(cfg: Any) -> float:
    """The rate that sets the force scales of a resolved configuration [1/time]: gamma_dot
    (steady, reversal), gamma0 * omega (oscillatory, the largest rate); under imposed stress
    sigma / mu_f (the rate of the solvent alone at that stress, an upper bound of the
    suspension's rate sigma / (mu_f eta_r)); a sequence: the largest |rate| of its rate
    segments, else sigma / mu_f of its largest |stress| (stresses in ``[flow] stress_units``,
    :func:`imposed_stress_unit`)."""
    config = as_config(cfg)
    flow = config.flow
    kind = flow.type
    if kind == "oscillatory":
        return float(flow.strain_amplitude * flow.angular_frequency)
    if kind in ("steady", "reversal") and flow.shear_rate is not None:
        return float(flow.shear_rate)
    unit = imposed_stress_unit(config) if (flow.stress_units or "viscous") != "viscous" else 1.0
    if kind == "sequence":
        rates = [abs(s.shear_rate) for s in flow.segments if s.shear_rate is not None]
        if rates and max(rates) > 0:
            return float(max(rates))
        return float(max(abs(s.shear_stress) for s in flow.segments) * unit)
    return float(flow.shear_stress) * unit


# ------------------------------------------------------------------ JSON Schema
_JSON_TYPES = {"int": "integer", "float": "number", "str": "string", "bool": "boolean"}
#: The ``$id`` of the exported schema (a name, not a download address).
SCHEMA_ID = "urn:rheodem:config"


def _field_schema(field: Field) -> dict[str, Any]:
    if field.kind == "segments":
        seg = {"type": "object", "additionalProperties": False,
               "properties": {"shear_rate": {"type": "number", "description": "imposed rate [1/time]"},
                              "shear_stress": {"type": "number", "description": "imposed stress [stress_units]"},
                              "strain": {"type": "number", "exclusiveMinimum": 0,
                                         "description": "length in accumulated |strain|"},
                              "duration": {"type": "number", "exclusiveMinimum": 0, "description": "length [time]"},
                              "samples": {"type": "integer", "minimum": 1,
                                          "description": "stress rows over the segment"},
                              "label": {"type": "string", "description": "name of the segment"}},
               "oneOf": [{"required": ["shear_rate"]}, {"required": ["shear_stress"]}]}
        return {"type": "array", "items": seg, "minItems": 1, "description": field.doc}
    out: dict[str, Any] = {"type": _JSON_TYPES[field.kind], "description": f"{field.doc} ({field.describe_range()})"}
    if field.choices:
        out["enum"] = list(field.choices)
    if field.lo is not None:
        out["exclusiveMinimum" if field.lo_open else "minimum"] = field.lo
    if field.hi is not None:
        out["exclusiveMaximum" if field.hi_open else "maximum"] = field.hi
    if field.default is not REQUIRED and field.default is not None:
        out["default"] = field.default
    return out


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft-07) of a configuration file, from :data:`rheodem.config.SCHEMA`."""
    sections: dict[str, Any] = {}
    for name, fields in SCHEMA.items():
        sec: dict[str, Any] = {"type": "object", "additionalProperties": False,
                               "properties": {key: _field_schema(f) for key, f in fields.items()}}
        sec["description"] = (f"[{name}] (switched on by being present)" if name in OPTIONAL_SECTIONS
                              else f"[{name}]")
        if name != "flow":
            required = [key for key, f in fields.items() if f.default is REQUIRED]
            if required:
                sec["required"] = required
        else:  # the oscillation keys are required for oscillatory flows only
            required = [key for key, f in fields.items() if f.default is REQUIRED]
            sec["if"] = {"properties": {"type": {"const": "oscillatory"}}, "required": ["type"]}
            sec["then"] = {"required": required}
        sections[name] = sec
    return {"$schema": "http://json-schema.org/draft-07/schema#", "$id": SCHEMA_ID,
            "title": "rheodem configuration",
            "description": "A rheodem run configuration (TOML). Cross-key rules are checked by `rheodem run`.",
            "type": "object", "additionalProperties": False, "properties": sections}
