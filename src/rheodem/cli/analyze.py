"""``rheodem analyze`` and ``rheodem report``: thin command wrappers.

``rheodem analyze DIR [--json] [--window N]`` prints the summary of
:func:`rheodem.analysis.summary.analyze_run` (readable text, or one JSON object).
``rheodem report DIR [--out OUT]`` writes ``report.html`` (figures embedded) and the
PNGs via :func:`rheodem.figures.report.write_report`. Errors (missing directory, no
``stress.csv``, no complete cycle, ...) print one line on stderr and exit with 1.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["register", "analyze_main", "report_main"]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("directory", metavar="DIR", help="run directory written by `rheodem run`")
    p.add_argument("--window", type=int, default=None, metavar="N",
                   help="plateau window: last N cycles (OS, default 10) or last N stress samples "
                        "(SS; default: after the automatically detected transient)")
    p.add_argument("--discard", type=float, default=None, metavar="STRAIN",
                   help="SS: accumulated strain to discard as transient (overrides the automatic choice)")
    p.add_argument("--cluster-gap", type=float, default=0.05, metavar="H",
                   help="hydrocluster adjacency threshold on the surface gap [a] (default 0.05)")
    p.add_argument("--min-cluster-size", type=int, default=2, metavar="K",
                   help="smallest hydrocluster; smaller ones are noise (default 2)")
    p.add_argument("--max-frames", type=int, default=None, metavar="F",
                   help="analyse at most F trajectory frames of the window (default all)")


def register(subparsers) -> None:
    """Add the ``analyze`` and ``report`` subcommands to the ``rheodem`` parser."""
    a = subparsers.add_parser("analyze", help="rheology and microstructure summary of a run",
                              description="Viscosity (SS) or eta', eta'' (OS) with error bars, steadiness, "
                                          "stress budget and microstructure of a run directory.")
    _common(a)
    a.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    a.set_defaults(func=analyze_main)
    r = subparsers.add_parser("report", help="HTML report with figures of a run",
                              description="Write report.html (figures embedded) and PNG figures of a run.")
    _common(r)
    r.add_argument("--out", default=None, metavar="OUT",
                   help="output directory (default DIR/report)")
    r.set_defaults(func=report_main)


def _settings(args) -> dict:
    return {"window": args.window, "discard_strain": args.discard, "cluster_gap": args.cluster_gap,
            "min_cluster_size": args.min_cluster_size, "max_frames": args.max_frames}


def _run_guarded(fn, args) -> int:
    from rheodem.analysis.rundir import RunDirError

    try:
        return fn(args)
    except (RunDirError, ValueError, KeyError, OSError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"rheodem {args.command}: error: {msg}", file=sys.stderr)
        return 1


def analyze_main(args) -> int:
    """Entry of ``rheodem analyze``."""

    def run(a) -> int:
        from rheodem.analysis.summary import analyze_run

        res = analyze_run(a.directory, **_settings(a))
        if a.json:
            print(json.dumps(res.to_dict(), allow_nan=False))
        else:
            print(res.format())
        return 0

    return _run_guarded(run, args)


def report_main(args) -> int:
    """Entry of ``rheodem report``."""

    def run(a) -> int:
        from rheodem.figures.report import write_report

        out = write_report(a.directory, a.out, **_settings(a))
        print(f"wrote {out}")
        return 0

    return _run_guarded(run, args)
