"""``rheodem schema [--out FILE]``: the configuration's JSON Schema, for editors.

Taplo / Even Better TOML validate and complete configuration files against it, e.g. with a
first line ``#:schema ./rheodem.schema.json`` in the TOML file, or a ``[[rule]]`` of
``.taplo.toml``. Made from :data:`rheodem.config.SCHEMA` (:func:`rheodem.sections.json_schema`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schema", help="print the configuration's JSON Schema (for editors)",
                       description="Print the JSON Schema (draft-07) of a configuration file: every key with its "
                                   "kind, range, choices, default and meaning. Editors (taplo / Even Better TOML) "
                                   "use it to validate and complete config files; the cross-key rules are checked "
                                   "by `rheodem run`.")
    p.add_argument("--out", help="write it to this file instead of standard output")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rheodem.sections import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.out:
        try:
            Path(args.out).write_text(text)
        except OSError as exc:
            print(f"rheodem schema: {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 74
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
