"""Case identities that survive an upgrade, and the recognition of case directories named by
rheodem 0.2.0's identity.

Identity (since 0.3): what the user set, not the installed version's defaults. A case is its
base file with the sweep's values set (:func:`rheodem.config.with_overrides`), *normalised*:
each key given is checked and converted by its schema field (``cycles = 2`` and ``2.0`` are one
value, ``seed = 1.0`` is ``1``), ``[system] configuration`` is the file's content
(``sha256:<hex>``: the same file by another path, or the study moved, is the same case; an edited
file is another), the segments of a sequence keep only their given keys (numbers as
floats, ``samples`` as ints). :func:`identity_hash` is the first 12 hex digits of the SHA-256 of
the canonical JSON of ``{"rheodem_case": 1, "config": <that>}``. A key added later with a default
changes no identity; two cases that differ only in writing a default explicitly are two
identities (what the user set differs) -- :func:`rheodem.sweep.spec.expand` still refuses two
cases that resolve to the same configuration.

Recorded runs. A directory's ``run.json`` holds the resolved configuration it ran with. It is a
run of the case when it agrees with today's resolution (:func:`recorded_matches`): equal, or
equal on every key it has and missing only keys the user did not set (keys added since, whose
defaults are what the older version did). A default that changed is a conflict (kept, never
re-run, never mixed).

0.2.0 directories. rheodem 0.2.0 named a case directory by the hash of its resolved
configuration (:func:`rheodem.sweep.spec.config_hash`) and wrote no identity into ``case.json``.
:func:`adopt_legacy_cases` finds such a directory for each case -- by that hash, or by its
``case.json`` (the same swept parameters and a configuration that matches as above) -- and
renames it to the new identity (``case.json`` then records ``identity`` and ``legacy_hash``).
Finished cases are thus picked up as finished and never run again; the files of the run are
not touched. :func:`find_case_dir` does the same look-up without renaming (``--dry-run``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

from rheodem.config import SCHEMA, ConfigError, _check_value, with_overrides

#: A :class:`rheodem.sweep.spec.Case` (not imported: the spec imports this module).
Case = Any

__all__ = ["IDENTITY_SCHEME", "HASH_LENGTH", "canonical_json", "user_config", "identity_hash", "recorded_matches", "find_case_dir",
           "adopt_legacy_cases", "LegacyCaseError"]

#: Version of the identity document (part of what is hashed).
IDENTITY_SCHEME = 1
#: Hex digits of the SHA-256 kept in a case's directory name.
HASH_LENGTH = 12
_SEGMENT_FLOATS = ("shear_rate", "shear_stress", "strain", "duration")


class LegacyCaseError(ValueError):
    """An older case directory of the sweep cannot be taken over (in use by a live process)."""


def _json_default(o: Any) -> Any:
    if hasattr(o, "item"):  # numpy scalars
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def canonical_json(obj: Any) -> str:
    """Canonical JSON text: sorted keys, no whitespace, non-finite floats as strings."""

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, float) and not math.isfinite(x):
            return repr(x)
        return x

    return json.dumps(clean(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      default=_json_default)


def _segment(seg: Any) -> Any:
    if not isinstance(seg, dict):
        return seg
    out = {}
    for k, v in seg.items():
        if k in _SEGMENT_FLOATS and isinstance(v, (int, float)) and not isinstance(v, bool):
            v = float(v)
        out[k] = v
    return out


def _file_identity(value: str, base_dir: Path | None) -> str:
    """A configuration file by its content (``sha256:<hex>``), so that the same file reached by
    another path, or the study moved elsewhere, is the same case; its absolute path when it
    cannot be read."""
    path = Path(value)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        return "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return os.path.abspath(path)


def user_config(base_raw: dict[str, Any], params: dict[str, Any], base_dir: Path | None = None) -> dict[str, Any]:
    """The normalised configuration the user set: the base file with the sweep's values.

    Only keys given in the file or the sweep appear; values are converted by their schema
    field (checked again, with all the rules, by :func:`rheodem.config.resolve_config`).
    """
    raw = with_overrides(base_raw, params)
    out: dict[str, Any] = {}
    for section in sorted(raw):
        table = raw[section]
        fields = SCHEMA.get(section)
        if fields is None or not isinstance(table, dict):
            raise ConfigError(f"[{section}]: unknown section or not a table")
        sec: dict[str, Any] = {}
        for key in sorted(table):
            field = fields.get(key)
            if field is None:
                raise ConfigError(f"[{section}] {key}: unknown key")
            value = _check_value(section, key, field, table[key])
            if field.kind == "segments":
                value = [_segment(s) for s in value]
            if section == "system" and key == "configuration" and isinstance(value, str):
                value = _file_identity(value, base_dir)
            sec[key] = value
        out[section] = sec
    return out


def identity_hash(user: dict[str, Any]) -> str:
    """The case identity of a normalised user configuration (:func:`user_config`)."""
    doc = {"rheodem_case": IDENTITY_SCHEME, "config": user}
    return hashlib.sha256(canonical_json(doc).encode("ascii")).hexdigest()[:HASH_LENGTH]


def recorded_matches(recorded: dict[str, Any] | None, config: dict[str, Any],
                     user: dict[str, Any] | None) -> bool:
    """Is a run recorded with the resolved configuration ``recorded`` a run of the case whose
    resolved configuration today is ``config`` and whose user-set keys are ``user``?

    Yes when the two are equal; with ``user`` given, also when ``recorded`` has the same
    sections, agrees on every key it has, and lacks only keys the user did not set (keys an
    older version did not have: their defaults are what it did). A key that ``recorded`` has
    and ``config`` lacks (removed since) or a value that differs is no match.
    """
    if recorded is None:
        return False
    if canonical_json(recorded) == canonical_json(config):
        return True
    if user is None or set(recorded) != set(config):
        return False
    for section, table in config.items():
        old = recorded.get(section)
        if not isinstance(old, dict) or not isinstance(table, dict):
            return False
        if set(old) - set(table):
            return False
        given = user.get(section, {})
        for key, value in table.items():
            if key in old:
                if canonical_json(old[key]) != canonical_json(value):
                    return False
            elif key in given:
                return False
    return True


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


class _LegacyIndex:
    """The case directories of a sweep without an identity in their ``case.json`` (0.2.0)."""

    def __init__(self, sweep_dir: Path):
        self.entries: list[tuple[Path, dict[str, Any]]] = []
        cases = sweep_dir / "cases"
        if not cases.is_dir():
            return
        for d in sorted(p for p in cases.iterdir() if p.is_dir()):
            doc = _read_json(d / "case.json")
            if doc is not None and "identity" not in doc:
                self.entries.append((d, doc))

    def find(self, case: Case) -> Path | None:
        if not self.entries:
            return None
        by_name = {d.name: (d, doc) for d, doc in self.entries}
        if case.legacy_hash in by_name:
            d, doc = by_name[case.legacy_hash]
            if recorded_matches(doc.get("config"), case.config, case.identity):
                return d
        params = canonical_json(case.params)
        for d, doc in self.entries:
            if canonical_json(doc.get("params") or {}) == params and \
                    recorded_matches(doc.get("config"), case.config, case.identity):
                return d
        return None

    def take(self, d: Path) -> None:
        self.entries = [(p, doc) for p, doc in self.entries if p != d]


def find_case_dir(sweep_dir: str | Path, case: Case, index: Any = None) -> Path:
    """The directory that holds ``case``: ``cases/<identity>``, or a 0.2.0 directory of it (not
    renamed), or ``cases/<identity>`` when neither exists."""
    root = Path(sweep_dir)
    d = root / "cases" / case.hash
    if d.exists():
        return d
    found = (index if index is not None else _LegacyIndex(root)).find(case)
    return found if found is not None else d


def adopt_legacy_cases(sweep_dir: str | Path, cases: list[Case]) -> dict[str, str]:
    """Rename the 0.2.0 directories of ``cases`` to their identities; returns new -> old name.

    Raises:
        LegacyCaseError: such a directory is in use by a live process (its ``run.lock``).
    """
    from rheodem.storage.runlock import lock_status

    root = Path(sweep_dir)
    index = _LegacyIndex(root)
    renamed: dict[str, str] = {}
    for case in cases:
        new = root / "cases" / case.hash
        if new.exists():
            continue
        old = index.find(case)
        if old is None:
            continue
        if lock_status(old).running:
            raise LegacyCaseError(f"{old}: a case of this sweep written by an older rheodem is in use by a live "
                                  "process; run the sweep again when it has finished")
        os.rename(old, new)
        index.take(old)
        doc = _read_json(new / "case.json") or {}
        doc.update(hash=case.hash, identity=case.identity, legacy_hash=old.name)
        tmp = new / "case.json.tmp"
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
        os.replace(tmp, new / "case.json")
        renamed[case.hash] = old.name
    return renamed
