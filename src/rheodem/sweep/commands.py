"""``rheodem sweep``, ``rheodem collect`` and ``rheodem figure``: thin command wrappers.

- ``rheodem sweep SWEEP.toml [--out DIR] [--scheduler ADDRESS] [--workers N] [--retry-failed]
  [--dry-run] [--quiet]`` runs the cases (:func:`rheodem.sweep.execute.run_sweep`); exit 0
  when every case finished, 1 when some failed, 2 for a bad sweep file.
- ``rheodem collect SWEEP_DIR [--window N] [--max-frames F] [--refresh]`` writes
  ``SWEEP_DIR/results.csv`` and ``results.parquet`` (:mod:`rheodem.sweep.collect`).
- ``rheodem figure {viscosity,budget,gaps,median-gap} SOURCE... [--out FILE]`` draws a
  paper figure from sweep directories or results CSV files (:mod:`rheodem.sweep.figures`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register", "sweep_main", "collect_main", "figure_main"]

FIGURE_NAMES = ("viscosity", "budget", "gaps", "median-gap")


def register(subparsers) -> None:
    """Add ``sweep``, ``collect`` and ``figure`` to the ``rheodem`` parser."""
    s = subparsers.add_parser(
        "sweep", help="run a parameter sweep on dask.distributed",
        description="Run every case of a sweep file (base case x [grid] x [zip]) on a dask cluster: a local "
                    "one by default (one single-threaded worker per core), or an existing one with --scheduler. "
                    "Finished cases are skipped, interrupted ones resumed from their checkpoint; a failing case "
                    "is recorded and does not stop the others. See docs/SWEEPS.md.")
    s.add_argument("sweep_file", metavar="SWEEP.toml", help="sweep file")
    s.add_argument("--out", metavar="DIR", default=None,
                   help="sweep directory (default: next to the sweep file, named after it)")
    s.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="submit to a running dask scheduler (e.g. tcp://10.0.0.5:8786) instead of a local cluster")
    s.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: number of workers (default: number of cores); with --scheduler: wait "
                        "until N workers are connected")
    s.add_argument("--retry-failed", action="store_true", help="run failed cases again from scratch")
    s.add_argument("--dry-run", action="store_true", help="list the cases, their hashes and states; run nothing")
    s.add_argument("--quiet", action="store_true", help="no live progress")
    s.set_defaults(func=sweep_main)

    c = subparsers.add_parser(
        "collect", help="one table row per case of a sweep (results.csv, results.parquet)",
        description="Write SWEEP_DIR/results.csv and results.parquet: one row per case with the swept parameters "
                    "(dotted keys), the derived groups and the fields of `rheodem analyze --json`.")
    c.add_argument("sweep_dir", metavar="SWEEP_DIR", help="sweep directory written by `rheodem sweep`")
    c.add_argument("--window", type=int, default=None, metavar="N",
                   help="plateau window as in `rheodem analyze` (OS: last N cycles, default 10)")
    c.add_argument("--max-frames", type=int, default=None, metavar="F",
                   help="analyse at most F trajectory frames per case")
    c.add_argument("--refresh", action="store_true", help="recompute every analysis (ignore analysis.json caches)")
    c.add_argument("--quiet", action="store_true", help="no per-case progress")
    c.set_defaults(func=collect_main)

    f = subparsers.add_parser(
        "figure", help="the paper's figures (viscosity, budget, gaps, median-gap) from sweeps",
        description="Draw a figure of the paper from sweep directories and/or results CSV files: viscosity "
                    "(Fig. 2), budget (Fig. 3), gaps (Fig. 4), median-gap (Fig. 5).")
    f.add_argument("name", choices=FIGURE_NAMES, help="which figure")
    f.add_argument("sources", nargs="+", metavar="SOURCE", help="sweep directories or results CSV files")
    f.add_argument("--out", metavar="FILE", default=None,
                   help="output image (default: <first source>/figures/<name>.png; .png, .pdf or .svg)")
    f.add_argument("--kind", choices=("adhesive", "repulsive"), default="adhesive",
                   help="gaps: which suspensions (default adhesive, as in the paper)")
    f.add_argument("--max-columns", type=int, default=4, metavar="K",
                   help="gaps: at most K Sr columns per strain amplitude (default 4)")
    f.add_argument("--cases", default=None, metavar="HASH,...",
                   help="budget: these case hashes instead of the automatic representatives")
    f.set_defaults(func=figure_main)


def _list_cases(spec, sweep_dir: Path) -> None:
    from rheodem.sweep.execute import case_directory, inspect_case

    print(f"sweep {spec.name}: {len(spec.cases)} cases -> {sweep_dir}")
    for case in spec.cases:
        d = case_directory(sweep_dir, case.hash)
        state = inspect_case(d, case.config) if d.exists() else "new"
        print(f"  {case.hash}  {state:<9s} {case.label()}")


def sweep_main(args: argparse.Namespace) -> int:
    """Entry of ``rheodem sweep``."""
    from rheodem.sweep.spec import SweepError, load_sweep

    try:
        spec = load_sweep(args.sweep_file)
    except SweepError as exc:
        print(f"rheodem sweep: {exc}", file=sys.stderr)
        return 2
    sweep_dir = Path(args.out) if args.out else spec.default_dir()
    if args.workers is not None and args.workers < 1:
        print("rheodem sweep: --workers must be >= 1", file=sys.stderr)
        return 2
    if args.dry_run:
        _list_cases(spec, sweep_dir)
        return 0
    try:
        from rheodem.sweep.execute import run_sweep

        result = run_sweep(spec, sweep_dir, scheduler=args.scheduler, workers=args.workers,
                           retry_failed=args.retry_failed, quiet=args.quiet)
    except ImportError as exc:
        print(f"rheodem sweep: {exc}; install the sweep extra: pip install 'rheodem[sweep]'", file=sys.stderr)
        return 2
    except (SweepError, OSError) as exc:
        print(f"rheodem sweep: {exc}", file=sys.stderr)
        return 2
    n = len(result.outcomes)
    print(f"sweep {spec.name}: {result.count('finished')}/{n} finished "
          f"({result.count(action='skipped')} skipped, {result.count(action='resumed')} resumed), "
          f"{len(result.failed)} failed; {result.wall_seconds:.1f} s on {result.n_workers} workers -> {result.sweep_dir}")
    for h in result.failed[:10]:
        print(f"  failed {h}: {result.outcomes[h].get('error')}")
    if len(result.failed) > 10:
        print(f"  ... and {len(result.failed) - 10} more (see {result.sweep_dir / 'sweep.json'})")
    print(f"tables: rheodem collect {result.sweep_dir}")
    return 0 if result.ok else 1


def collect_main(args: argparse.Namespace) -> int:
    """Entry of ``rheodem collect``."""
    from rheodem.sweep.collect import ParquetUnavailable, collect, write_tables

    try:
        rows = collect(args.sweep_dir, window=args.window, max_frames=args.max_frames, refresh=args.refresh,
                       progress=not args.quiet)
    except (FileNotFoundError, ValueError) as exc:
        print(f"rheodem collect: {exc}", file=sys.stderr)
        return 1
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    summary = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "no cases"
    try:
        csv_path, pq_path = write_tables(rows, args.sweep_dir)
    except ParquetUnavailable as exc:
        print(f"wrote {Path(args.sweep_dir) / 'results.csv'} ({len(rows)} rows: {summary})")
        print(f"rheodem collect: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {csv_path} and {pq_path.name} ({len(rows)} rows: {summary})")
    bad = [r for r in rows if r.get("analysis_error")]
    for r in bad:
        print(f"rheodem collect: warning: case {r['case']}: analysis failed: {r['analysis_error']}", file=sys.stderr)
    return 0


def figure_main(args: argparse.Namespace) -> int:
    """Entry of ``rheodem figure``."""
    from rheodem.sweep.figures import FIGURES, FigureError, load_rows

    try:
        rows = load_rows(args.sources)
        first = Path(args.sources[0])
        out = Path(args.out) if args.out else (first if first.is_dir() else first.parent) / "figures" / \
            f"{args.name}.png"
        kwargs: dict = {}
        if args.name == "gaps":
            kwargs = {"kind": args.kind, "max_columns": args.max_columns}
        elif args.name == "budget" and args.cases:
            kwargs = {"cases": [c.strip() for c in args.cases.split(",") if c.strip()]}
        path = FIGURES[args.name](rows, out, **kwargs)
    except (FigureError, FileNotFoundError, ValueError) as exc:
        print(f"rheodem figure: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}")
    return 0
