"""``rheodem sweep``, ``rheodem collect`` and ``rheodem figure``: thin command wrappers.

- ``rheodem sweep SWEEP.toml [--out DIR] [--scheduler ADDRESS [--tls-ca-file PEM --tls-cert PEM
  --tls-key PEM]] [--slurm [--walltime T] [--cores C] [--memory M] [--partition P] [--account A]]
  [--local] [--workers N] [--retry-failed] [--dry-run] [--quiet]`` runs the cases
  (:func:`rheodem.sweep.execute.run_sweep`; ``--slurm``: :mod:`rheodem.sweep.cluster`); exit 0
  when every case finished, 1 when some failed, 2 for a bad sweep file or cluster setting.
- ``rheodem collect SWEEP_DIR [--window N] [--max-frames F] [--refresh] [--no-cycles]`` writes
  ``SWEEP_DIR/results.csv`` and ``results.parquet``, and the per-cycle table ``cycles.csv``
  and ``cycles.parquet`` (:mod:`rheodem.sweep.collect`).
- ``rheodem figure {viscosity,budget,gaps,median-gap,clusters,viscosity-n,slope-n,transient,flow-curve} SOURCE...
  [--out FILE]`` draws a figure from sweep directories, results CSV files and cycle tables
  (:mod:`rheodem.figures.sweep`).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

__all__ = ["register", "sweep_main", "collect_main", "figure_main"]

FIGURE_NAMES = ("viscosity", "budget", "gaps", "median-gap", "clusters", "viscosity-n", "slope-n", "transient",
                "flow-curve", "relaxation-law", "viscosity-law", "threshold", "phase-map")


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
    s.add_argument("--tls-ca-file", metavar="PEM", default=None,
                   help="with a tls:// --scheduler: the CA certificate the scheduler's certificate is signed by")
    s.add_argument("--tls-cert", metavar="PEM", default=None, help="with a tls:// --scheduler: your certificate")
    s.add_argument("--tls-key", metavar="PEM", default=None, help="with a tls:// --scheduler: its private key")
    s.add_argument("--slurm", action="store_true",
                   help="start the workers as SLURM jobs (dask-jobqueue, TLS), with the sweep file's [cluster] "
                        "settings and the options below; the default when the sweep file has a [cluster] table")
    s.add_argument("--local", action="store_true", help="a local cluster even if the sweep file has [cluster]")
    s.add_argument("--walltime", default=None, metavar="T",
                   help="--slurm: time limit of each worker job ([D-]HH:MM:SS); required here or in [cluster]")
    s.add_argument("--cores", type=int, default=None, metavar="C",
                   help="--slurm: cores per job = single-threaded workers per job (default 1)")
    s.add_argument("--memory", default=None, metavar="M", help="--slurm: memory per job, e.g. 4GB (default 2GB)")
    s.add_argument("--partition", default=None, metavar="P", help="--slurm: SLURM partition (#SBATCH -p)")
    s.add_argument("--account", default=None, metavar="A", help="--slurm: SLURM account (#SBATCH -A)")
    s.add_argument("--retry-failed", action="store_true", help="run failed cases again from scratch")
    s.add_argument("--dry-run", action="store_true", help="list the cases, their hashes and states; run nothing")
    s.add_argument("--quiet", action="store_true", help="no live progress")
    s.set_defaults(func=sweep_main)

    c = subparsers.add_parser(
        "collect", help="one table row per case of a sweep (results.csv, results.parquet)",
        description="Write SWEEP_DIR/results.csv and results.parquet: one row per case with the swept parameters "
                    "(dotted keys), the derived groups and the fields of `rheodem analyze --json`; and "
                    "SWEEP_DIR/cycles.csv and cycles.parquet: one row per (case, cycle) of the oscillatory cases, "
                    "finished or incomplete, with eta', eta'', |eta*| and eta' per stress contribution.")
    c.add_argument("sweep_dir", metavar="SWEEP_DIR", help="sweep directory written by `rheodem sweep`")
    c.add_argument("--window", type=int, default=None, metavar="N",
                   help="plateau window as in `rheodem analyze` (OS: last N cycles, default 10)")
    c.add_argument("--max-frames", type=int, default=None, metavar="F",
                   help="analyse at most F trajectory frames per case")
    c.add_argument("--refresh", action="store_true",
                   help="recompute every analysis and per-cycle table (ignore the analysis.json, cycles.npz caches)")
    c.add_argument("--no-cycles", action="store_true", help="do not write cycles.csv / cycles.parquet")
    c.add_argument("--quiet", action="store_true", help="no per-case progress")
    c.set_defaults(func=collect_main)

    f = subparsers.add_parser(
        "figure", help="the paper's figures (viscosity, budget, gaps, median-gap, clusters), the transient figures "
                       "(viscosity-n, slope-n, transient), the relaxation law (relaxation-law, viscosity-law), the "
                       "reversibility threshold (threshold, phase-map) and flow curves (flow-curve) from sweeps",
        description="Draw a figure from sweep directories, results CSV files and cycle tables: viscosity "
                    "(Fig. 2), budget (Fig. 3), gaps (Fig. 4), median-gap (Fig. 5), clusters (hydrocluster snapshots at three "
                    "Sr_attr and the largest cluster of every adhesive OS case; sweep directories only); viscosity-n (Fig. 2 after n "
                    "cycles, two-regime fits), slope-n (fitted slope vs n), transient (eta*(n) and its collapse). "
                    "flow-curve: eta_r against the shear stress and the shear rate of steady (imposed rate) and "
                    "stress (imposed stress) cases on the same axes. "
                    "relaxation-law (the relaxation of repulsive OS to its absorbing state as a law: n_1/2 and the "
                    "absorbing cycle against Sr, the master curve against n/tau, the activity) and viscosity-law "
                    "(|eta*| against Sr after n = 10 ... 2000 cycles, means and errors over packings): the law sweeps. "
                    "threshold (the stroboscopic activity, its steady value and relaxation time against gamma0, "
                    "gamma_c) and phase-map (absorbing / quiet / relaxing / active runs in (Sr, gamma0)): OS sweeps "
                    "with the stroboscopic record, e.g. examples/threshold/threshold_*.toml. "
                    "viscosity-n, slope-n, transient, relaxation-law, viscosity-law, threshold and phase-map need the per-cycle table: a sweep directory, a cycles.csv, or a results CSV "
                    "with its cycles table next to it (results.csv -> cycles.csv, NAME.csv -> NAME_cycles.csv).")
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
    f.add_argument("--n", default=None, metavar="N,...", dest="cycle_numbers",
                   help="viscosity-n: cycle numbers (default 40,400, plus the longest common n and the end of "
                        "the runs); slope-n: cycle numbers (default 12 log-spaced up to the longest common n)")
    f.add_argument("--window", type=int, default=10, metavar="W",
                   help="viscosity-n, slope-n, transient: cycles averaged for the value after n cycles and the "
                        "plateau window of each transient (default 10)")
    f.add_argument("--gamma0", type=float, default=None, metavar="G",
                   help="clusters: strain amplitude of the three snapshots (default: the middle one present)")
    f.add_argument("--gap-threshold", type=float, default=0.05, metavar="H",
                   help="clusters: two particles are adjacent below this surface gap [a] (default 0.05)")
    f.add_argument("--normalise", choices=("first", "amplitude", "none"), default="first",
                   help="transient: collapse (eta-eta_inf)/(eta_1-eta_inf) (first), /fitted amplitude, or raw eta")
    f.set_defaults(func=figure_main)


def _list_cases(spec, sweep_dir: Path) -> None:
    from rheodem.sweep.cases import inspect_case
    from rheodem.sweep.identity import find_case_dir

    print(f"sweep {spec.name}: {len(spec.cases)} cases -> {sweep_dir}")
    for case in spec.cases:
        d = find_case_dir(sweep_dir, case)
        state = inspect_case(d, case.config, identity=case.identity) if d.exists() else "new"
        older = f"  (in {d.name}, named by an older rheodem: renamed when the sweep runs)" if d.name != case.hash \
            else ""
        print(f"  {case.hash}  {state:<9s} {case.label()}{older}")


def _warning_printer(original):
    """``warnings.showwarning`` that prints the unencrypted-scheduler warning as one line of ours."""
    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if category.__name__ == "UnencryptedSchedulerWarning":
            print(f"rheodem sweep: warning: {message}", file=sys.stderr)
        else:
            original(message, category, filename, lineno, file, line)
    return show


def _execution(args: argparse.Namespace, spec):
    """(SLURM settings or None, Security or None) from the options and ``[cluster]``, checked
    before anything starts: raises SweepError naming the bad key."""
    from rheodem.sweep.spec import SweepError

    tls = {"tls_ca_file": args.tls_ca_file, "tls_cert": args.tls_cert, "tls_key": args.tls_key}
    cli = {"walltime": args.walltime, "cores": args.cores, "memory": args.memory, "partition": args.partition,
           "account": args.account}
    use_slurm = args.slurm or (bool(spec.cluster) and not args.local and not args.scheduler)
    if args.slurm and (args.scheduler or args.local):
        raise SweepError("--slurm starts its own cluster: not with --scheduler or --local")
    if not use_slurm:
        given = [f"--{k}" for k, v in cli.items() if v is not None]
        if given:
            raise SweepError(f"{', '.join(given)}: only with --slurm (or a [cluster] table in the sweep file)")
    security = None
    if any(v is not None for v in tls.values()):
        if not (args.scheduler or "").startswith("tls://"):
            raise SweepError("--tls-ca-file/--tls-cert/--tls-key: only with a tls:// --scheduler address")
        missing = [f"--{k.replace('_', '-')}" for k, v in tls.items() if v is None]
        if missing:
            raise SweepError(f"{missing[0]}: a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key")
        for k, v in tls.items():
            if not Path(v).is_file():
                raise SweepError(f"--{k.replace('_', '-')}: {v} is not a file")
        from distributed.security import Security

        security = Security(tls_ca_file=tls["tls_ca_file"], tls_client_cert=tls["tls_cert"],
                            tls_client_key=tls["tls_key"], require_encryption=True)
    if not use_slurm:
        return None, security
    from rheodem.sweep.cluster import slurm_settings, with_workers

    settings = slurm_settings(spec.cluster, **cli)
    return with_workers(settings, args.workers), security


class SweepStopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP to ``rheodem sweep``: raised in the main thread, so that the sweep's
    clean-up runs as on Ctrl-C (a KeyboardInterrupt, which no ``except Exception`` swallows)."""

    def __init__(self, signal_name: str):
        super().__init__(signal_name)
        self.signal_name = signal_name


@contextlib.contextmanager
def _signals_stop_the_sweep(names: tuple[str, ...] = ("SIGTERM", "SIGHUP")):
    """SIGTERM and SIGHUP end the sweep the way Ctrl-C does: :class:`SweepStopped` in the main
    thread, so ``run_sweep`` closes its cluster, whose workers ask their running cases to
    checkpoint and wait for them (:mod:`rheodem.sweep.worker_signals`). Python's default for
    these signals ends the process at once, and the local cluster's workers with it, losing
    every running case's work since its last periodic checkpoint. The first signal resets the
    handlers of SIGTERM, SIGHUP and SIGINT to the default: a second one ends the process at
    once. A signal ignored on entry (``nohup``) stays ignored. Off the main thread: nothing."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    nums = [getattr(signal, n) for n in names if hasattr(signal, n)]
    before = {n: signal.getsignal(n) for n in nums}

    def handler(signum, frame):
        for n in nums + [signal.SIGINT]:
            signal.signal(n, signal.SIG_DFL)
        raise SweepStopped(signal.Signals(signum).name)

    for n in nums:
        if before[n] is not signal.SIG_IGN:
            signal.signal(n, handler)
    try:
        yield
    finally:
        for n, h in before.items():
            signal.signal(n, h if h is not None else signal.SIG_DFL)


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
    try:
        slurm, security = _execution(args, spec)
    except SweepError as exc:
        print(f"rheodem sweep: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"rheodem sweep: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        _list_cases(spec, sweep_dir)
        if slurm is not None:
            print(f"on SLURM: {slurm.jobs} job(s) of {slurm.cores} worker(s), {slurm.memory_bytes / 1e9:.3g} GB, "
                  f"{slurm.walltime} each, partition {slurm.partition or '(default)'}, account "
                  f"{slurm.account or '(none)'}; SIGTERM {slurm.signal_seconds} s before the time limit; TLS")
        return 0
    try:
        import warnings

        from rheodem.sweep.execute import run_sweep

        with warnings.catch_warnings(), _signals_stop_the_sweep():
            warnings.showwarning = _warning_printer(warnings.showwarning)
            result = run_sweep(spec, sweep_dir, scheduler=args.scheduler, workers=args.workers,
                               retry_failed=args.retry_failed, quiet=args.quiet, slurm=slurm, security=security)
    except SweepStopped as exc:
        from rheodem.storage.interrupt import exit_code

        print(f"rheodem sweep: stopped by {exc.signal_name}: the running cases were asked to checkpoint; "
              f"the same command resumes the sweep ({sweep_dir})", file=sys.stderr)
        return exit_code(exc.signal_name)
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
    from rheodem.sweep.collect import ParquetUnavailable, collect_tables, write_cycle_tables, write_tables

    try:
        rows, cycles = collect_tables(args.sweep_dir, window=args.window, max_frames=args.max_frames,
                                      refresh=args.refresh, progress=not args.quiet)
    except (FileNotFoundError, ValueError) as exc:
        print(f"rheodem collect: {exc}", file=sys.stderr)
        return 1
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    summary = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "no cases"
    status = 0
    try:
        csv_path, pq_path = write_tables(rows, args.sweep_dir)
        print(f"wrote {csv_path} and {pq_path.name} ({len(rows)} rows: {summary})")
    except ParquetUnavailable as exc:
        print(f"wrote {Path(args.sweep_dir) / 'results.csv'} ({len(rows)} rows: {summary})")
        print(f"rheodem collect: {exc}", file=sys.stderr)
        status = 1
    if not args.no_cycles:
        n_cases = len(cycles.cases())
        try:
            csv_path, pq_path = write_cycle_tables(cycles, args.sweep_dir)
            print(f"wrote {csv_path} and {pq_path.name} ({len(cycles)} rows: {n_cases} oscillatory cases)")
        except ParquetUnavailable as exc:
            print(f"wrote {Path(args.sweep_dir) / 'cycles.csv'} ({len(cycles)} rows: {n_cases} oscillatory cases)")
            if status == 0:
                print(f"rheodem collect: {exc}", file=sys.stderr)
            status = 1
    for r in rows:
        if r.get("analysis_error"):
            print(f"rheodem collect: warning: case {r['case']}: analysis failed: {r['analysis_error']}",
                  file=sys.stderr)
        if r.get("cycles_error"):
            print(f"rheodem collect: warning: case {r['case']}: per-cycle table failed: {r['cycles_error']}",
                  file=sys.stderr)
    return status


def figure_main(args: argparse.Namespace) -> int:
    """Entry of ``rheodem figure``."""
    from rheodem.figures.sweep import CYCLE_FIGURES, FIGURES, FigureError
    from rheodem.sweep.series import load_rows, load_tables

    try:
        first = Path(args.sources[0])
        out = Path(args.out) if args.out else (first if first.is_dir() else first.parent) / "figures" / \
            f"{args.name}.png"
        kwargs: dict = {}
        if args.name == "clusters":  # reads the cases' trajectories, not a results table
            from rheodem.figures.clusters import figure_clusters

            path = figure_clusters(args.sources, out, gamma0=args.gamma0, gap_threshold=args.gap_threshold)
            print(f"wrote {path}")
            return 0
        if args.name in ("relaxation-law", "viscosity-law"):  # the law sweeps (repulsive OS, exact limit)
            from rheodem.figures.relaxation import figure_relaxation_law, figure_viscosity_law

            rows, cycles = load_tables(args.sources)
            fn = figure_relaxation_law if args.name == "relaxation-law" else figure_viscosity_law
            kw = {}
            if args.name == "viscosity-law" and args.cycle_numbers:
                try:
                    kw["ns"] = [int(v) for v in args.cycle_numbers.split(",") if v.strip()]
                except ValueError:
                    raise FigureError(f"--n: not a list of integers: {args.cycle_numbers!r}") from None
            print(f"wrote {fn(rows, out, cycles, **kw)}")
            return 0
        if args.name in ("threshold", "phase-map"):  # OS sweeps with the stroboscopic record
            from rheodem.figures.threshold import figure_phase_map, figure_threshold
            from rheodem.sweep.threshold_study import estimate_threshold, phase_points, threshold_cases

            rows, cycles = load_tables(args.sources)
            if cycles is None:
                raise FigureError(f"{args.name}: needs the per-cycle table (a sweep directory or its cycles.csv)")
            cases = threshold_cases(rows, cycles, window=args.window)
            est = {k: (e.to_dict() if e is not None else None)
                   for k, e in ((k, estimate_threshold(cases, k)) for k in ("repulsive", "none"))}
            path = figure_threshold(cases, out, est) if args.name == "threshold" else \
                figure_phase_map(phase_points(cases), out, est)
            print(f"wrote {path}")
            return 0
        if args.name in CYCLE_FIGURES:
            rows, cycles = load_tables(args.sources)
            kwargs = {"cycles": cycles, "window": args.window}
            if args.cycle_numbers:
                try:
                    ns = [int(v) for v in args.cycle_numbers.split(",") if v.strip()]
                except ValueError:
                    raise FigureError(f"--n: not a list of integers: {args.cycle_numbers!r}") from None
                if args.name in ("viscosity-n", "slope-n"):
                    kwargs["ns"] = ns
            if args.name == "transient":
                kwargs["normalise"] = args.normalise
        else:
            rows = load_rows(args.sources)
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
