"""Command line: ``rheodem <command> ...``.

Thin by design: each subcommand lives in its own module that exposes
``register(subparsers)``; the module is imported only when its command runs,
so ``rheodem --help`` stays fast. Every command returns an exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command name -> module providing ``register(subparsers)``; the registered
# parser must set ``func`` (callable taking the parsed args, returning int).
COMMANDS: dict[str, str] = {
    "run": "rheodem.cli.run",
    "info": "rheodem.cli.info",
    "schema": "rheodem.cli.schema",
    "analyze": "rheodem.cli.analyze",
    "report": "rheodem.cli.analyze",
    "experiment": "rheodem.cli.experiment",
    "sweep": "rheodem.cli.sweep",
    "collect": "rheodem.cli.sweep",
    "figure": "rheodem.cli.sweep",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Build the top-level parser; with ``only`` import just that command's module."""
    from rheodem import __version__

    parser = argparse.ArgumentParser(
        prog="rheodem",
        description="Simulate and analyse the rheology of dense non-Brownian suspensions.",
    )
    parser.add_argument("--version", action="version", version=f"rheodem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    done: set[str] = set()
    for name, module in COMMANDS.items():
        if only is not None and name != only:
            continue
        if module in done:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:  # a feature not installed in this tree
            if exc.name and exc.name.startswith("rheodem"):
                continue
            raise
        mod.register(sub)
        done.add(module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
