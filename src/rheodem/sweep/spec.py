"""Sweep files: expansion of a base case over a grid of parameters, and case identity.

A sweep file is TOML::

    base = "case.toml"                  # path relative to the sweep file
    description = "optional free text"

    [grid]                              # Cartesian product, in file order
    "repulsion.sr" = [0.01, 0.1, 1, 10, 100]
    "system.seed" = [1, 2, 3]

    [zip]                               # varied together (equal lengths)
    "flow.strain_amplitude" = [0.05, 0.1]
    "flow.angular_frequency" = [0.2, 0.1]

    [cluster]                           # optional: `rheodem sweep --slurm` (rheodem.sweep.cluster)
    walltime = "04:00:00"

Keys are ``section.key`` of :data:`rheodem.config.SCHEMA` (``repulsion.sr = [...]``
without quotes, a nested TOML table, is accepted too). The cases are every grid
combination times every zip row (grid keys vary slowest, the zip row fastest); with
neither table the sweep is the base case alone.

Each case is validated with :func:`rheodem.config.resolve_config` when the sweep is
loaded, so a bad value stops the sweep before any work starts. Its identity
(``Case.hash``, the directory ``SWEEP_DIR/cases/<hash>/``) is what the user set -- the
base file with the sweep's values, normalised -- not the installed version's defaults
(:mod:`rheodem.sweep.identity`): a release that adds a key with a default changes no
identity, and directories named by 0.2.0 (the hash of the resolved configuration,
:func:`config_hash`, kept as ``Case.legacy_hash``) are recognised. Two cases that resolve
to the same configuration are refused.
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rheodem.config import SCHEMA, ConfigError, read_toml, resolve_config, with_overrides
from rheodem.sweep.identity import HASH_LENGTH, canonical_json, identity_hash, user_config

__all__ = ["SweepError", "Case", "SweepSpec", "load_sweep", "expand", "config_hash", "canonical_json",
           "default_sweep_dir", "HASH_LENGTH"]

_TOP_KEYS = ("base", "description", "grid", "zip", "cluster")


class SweepError(ValueError):
    """A sweep file is malformed, or one of its cases is not a valid configuration."""


def config_hash(cfg: dict[str, Any]) -> str:
    """rheodem 0.2.0's case identity: SHA-256 of the :func:`canonical_json` of the *resolved*
    configuration, first 12 hex digits (``Case.legacy_hash``; see :mod:`rheodem.sweep.identity`)."""
    return hashlib.sha256(canonical_json(cfg).encode("ascii")).hexdigest()[:HASH_LENGTH]


@dataclass(frozen=True)
class Case:
    """One case of a sweep.

    Attributes:
        index: position in the sweep's expansion order (0-based).
        params: the swept values, ``{"section.key": value}`` in sweep-file order.
        config: the resolved configuration (nested dict, as in ``run.json``).
        hash: the case identity, :func:`rheodem.sweep.identity.identity_hash` of ``identity``;
            the case directory's name.
        identity: what the user set (base file and sweep values, normalised:
            :func:`rheodem.sweep.identity.user_config`).
        legacy_hash: :func:`config_hash` of ``config``, the name rheodem 0.2.0 gave the
            directory.
    """

    index: int
    params: dict[str, Any]
    config: dict[str, Any]
    hash: str
    identity: dict[str, Any] = field(default_factory=dict)
    legacy_hash: str = ""

    def label(self) -> str:
        """Short human-readable description: ``key=value`` of the swept parameters."""
        if not self.params:
            return "(base case)"
        return " ".join(f"{k}={v}" for k, v in self.params.items())


@dataclass
class SweepSpec:
    """A loaded sweep file.

    Attributes:
        path: the sweep file (absolute).
        base_path: the base case file (absolute).
        base_raw: the base case as read from TOML (unresolved).
        grid, zip: the swept dotted keys and their values.
        description: free text from the file ('' if none).
        cases: the expanded, validated cases.
        cluster: the ``[cluster]`` table as written (the SLURM cluster a ``--slurm`` sweep
            starts; validated by :func:`rheodem.sweep.cluster.slurm_settings`, not here).
    """

    path: Path
    base_path: Path
    base_raw: dict[str, Any]
    grid: dict[str, list[Any]]
    zip: dict[str, list[Any]]
    description: str = ""
    cases: list[Case] = field(default_factory=list)
    cluster: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The sweep file's stem (``quick_os_adhesive`` for ``quick_os_adhesive.toml``)."""
        return self.path.stem

    @property
    def swept_keys(self) -> list[str]:
        """Dotted keys varied by the sweep, grid keys first."""
        return list(self.grid) + list(self.zip)

    def default_dir(self) -> Path:
        """Default sweep directory: next to the sweep file, named after it."""
        return default_sweep_dir(self.path)


def default_sweep_dir(sweep_file: str | Path) -> Path:
    """``dir/name.toml`` -> ``dir/name`` (the default sweep directory)."""
    p = Path(sweep_file).resolve()
    return p.with_suffix("") if p.suffix else p.with_name(p.name + "_sweep")


def _flatten_table(table: dict[str, Any], where: str) -> dict[str, list[Any]]:
    """``{"a.b": [..]}`` or ``{"a": {"b": [..]}}`` -> ``{"a.b": [..]}``, checked against the schema."""
    out: dict[str, list[Any]] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, dict):
                    raise SweepError(f"[{where}] {key}.{sub}: keys are 'section.key' (two levels)")
                out[f"{key}.{sub}"] = v
        else:
            out[key] = value
    for dotted, values in out.items():
        section, dot, key = dotted.partition(".")
        if not dot or not key or "." in key:
            raise SweepError(f"[{where}] '{dotted}': keys must be 'section.key', e.g. 'repulsion.sr'")
        if section not in SCHEMA:
            raise SweepError(f"[{where}] '{dotted}': unknown section '{section}'; allowed: {', '.join(SCHEMA)}")
        if key not in SCHEMA[section]:
            raise SweepError(f"[{where}] '{dotted}': unknown key '{key}' in [{section}]; allowed: "
                             f"{', '.join(SCHEMA[section])}")
        if not isinstance(values, list):
            raise SweepError(f"[{where}] '{dotted}': must be a list of values, got {values!r}")
        if not values:
            raise SweepError(f"[{where}] '{dotted}': empty list")
        if any(isinstance(v, (dict, list)) for v in values):
            raise SweepError(f"[{where}] '{dotted}': values must be numbers, strings or booleans")
    return out


def expand(base_raw: dict[str, Any], grid: dict[str, list[Any]], zip_: dict[str, list[Any]],
           base_dir: Path | None = None) -> list[Case]:
    """All cases of a sweep, validated and hashed.

    Args:
        base_raw: the base configuration as read from TOML (unresolved).
        grid: dotted key -> values (Cartesian product, first key slowest).
        zip_: dotted key -> values of equal length (varied together, fastest).
        base_dir: directory relative paths of the base case resolve against.

    Raises:
        SweepError: unequal zip lengths, a key in both tables, an invalid case
            configuration (the message names the case), or two cases that resolve to
            the same configuration.
    """
    both = sorted(set(grid) & set(zip_))
    if both:
        raise SweepError(f"{', '.join(both)}: in both [grid] and [zip]")
    lengths = {k: len(v) for k, v in zip_.items()}
    if len(set(lengths.values())) > 1:
        raise SweepError("[zip] lists must have equal lengths, got " +
                         ", ".join(f"{k}: {n}" for k, n in lengths.items()))
    n_zip = next(iter(lengths.values())) if lengths else 1
    zip_rows = [{k: v[i] for k, v in zip_.items()} for i in range(n_zip)]
    grid_keys = list(grid)
    cases: list[Case] = []
    seen: dict[str, Case] = {}
    for combo in itertools.product(*(grid[k] for k in grid_keys)):
        for zrow in zip_rows:
            params = dict(zip(grid_keys, combo))
            params.update(zrow)
            raw = with_overrides(base_raw, params)
            try:
                cfg = resolve_config(raw, base_dir=base_dir)
            except ConfigError as exc:
                label = " ".join(f"{k}={v}" for k, v in params.items()) or "base case"
                raise SweepError(f"case {len(cases)} ({label}): {exc}") from exc
            user = user_config(base_raw, params, base_dir)
            legacy = config_hash(cfg)
            case = Case(index=len(cases), params=params, config=cfg, hash=identity_hash(user), identity=user,
                        legacy_hash=legacy)
            if legacy in seen:
                raise SweepError(f"cases {seen[legacy].index} ({seen[legacy].label()}) and {case.index} "
                                 f"({case.label()}) resolve to the same configuration (hash {legacy})")
            seen[legacy] = case
            cases.append(case)
    return cases


def load_sweep(path: str | Path) -> SweepSpec:
    """Read, expand and validate a sweep file (see the module docstring for the format).

    Raises:
        SweepError: the file is missing, not TOML, has unknown keys, its base case is
            missing, or a case is invalid.
    """
    path = Path(path).resolve()
    try:
        doc = read_toml(path, "sweep file")
    except ConfigError as exc:
        raise SweepError(str(exc)) from exc
    unknown = [k for k in doc if k not in _TOP_KEYS]
    if unknown:
        raise SweepError(f"{path}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(_TOP_KEYS)}")
    base = doc.get("base")
    if not isinstance(base, str) or not base:
        raise SweepError(f"{path}: 'base' (path of the base case TOML, relative to the sweep file) is required")
    base_path = (path.parent / base).resolve()
    try:
        base_raw = read_toml(base_path, f"{path}: base case")
    except ConfigError as exc:
        raise SweepError(str(exc)) from exc
    for name in ("grid", "zip", "cluster"):
        if name in doc and not isinstance(doc[name], dict):
            raise SweepError(f"{path}: [{name}] must be a table")
    grid = _flatten_table(doc.get("grid", {}), "grid")
    zip_ = _flatten_table(doc.get("zip", {}), "zip")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{path}: 'description' must be a string")
    try:
        cases = expand(base_raw, grid, zip_, base_dir=base_path.parent)
    except SweepError as exc:
        raise SweepError(f"{path}: {exc}") from exc
    return SweepSpec(path=path, base_path=base_path, base_raw=base_raw, grid=grid, zip=zip_,
                     description=description, cases=cases, cluster=dict(doc.get("cluster", {})))
