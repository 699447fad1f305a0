"""``rheodem run CONFIG.toml [--out DIR] [--resume] [--quiet]``.

Exit status (see docs/OUTPUTS.md):

- 0: the run finished (the summary is printed);
- 1: the run failed, or cannot resume (damaged or foreign files: the message names the
  file and what to do);
- 2: bad configuration or arguments, or a fresh run into a directory that holds one;
- 74: an output cannot be written (disk full, read-only, permissions): the message names
  the path; the run resumes from its last checkpoint with ``--resume``;
- 75: the run directory is in use by a live process (its lock is held); nothing done;
- 128 + signal number (143 SIGTERM, 130 SIGINT, 129 SIGHUP): stopped by that signal after
  the current chunk, checkpointed, ``run.json`` says ``"interrupted"``; continue with
  ``--resume``. A second signal ends the process at once (it resumes from the previous
  checkpoint).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

#: Exit status: an output could not be written (``EX_IOERR`` of sysexits.h).
EXIT_OUTPUT = 74
#: Exit status: the run directory is in use by a live process (``EX_TEMPFAIL``: try again later).
EXIT_BUSY = 75


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a simulation from a TOML configuration",
                       description="Run a simulation from a TOML configuration file. Output goes to "
                                   "--out (default runs/<config name>); see docs/OUTPUTS.md. SIGTERM, "
                                   "SIGINT (Ctrl-C) or SIGHUP stop the run after the current chunk with a "
                                   "checkpoint (exit status 128 + signal number); --resume continues it.")
    p.add_argument("config", help="TOML configuration file")
    p.add_argument("--out", help="run directory (default: runs/<config stem>)")
    p.add_argument("--resume", action="store_true", help="continue from the run directory's checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=main)


def _announce(name: str) -> None:
    """From the signal handler: say that the stop is under way (os.write: no buffered I/O here)."""
    try:
        os.write(2, f"\nrheodem run: {name} received: stopping after the current chunk with a checkpoint "
                    f"(send it again to stop at once)\n".encode())
    except OSError:
        pass


def main(args: argparse.Namespace) -> int:
    import warnings

    from rheodem.storage.checkpoint import CheckpointStore
    from rheodem.config import ConfigError, load_config
    from rheodem.storage.interrupt import StopSignals
    from rheodem.storage.runlock import RunLock, RunLockError, RunLockWarning
    from rheodem.storage.safeio import OutputError, check_writable
    from rheodem.simulation import Simulation, SimulationError

    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    try:
        cfg = load_config(args.config)
        sim = Simulation(cfg, out, config_path=str(Path(args.config).resolve()), quiet=args.quiet)
    except (ConfigError, SimulationError, ValueError) as exc:
        print(f"rheodem run: {exc}", file=sys.stderr)
        return 2
    stop = StopSignals(on_signal=_announce)
    try:
        with warnings.catch_warnings():
            # the driver reports a take-over of a stale lock (and a lost lock) in its own words
            warnings.simplefilter("ignore", RunLockWarning)
            check_writable(out)
            with RunLock(out, owner="rheodem run") as lock:  # under the lock: no other process starts meanwhile
                if not args.resume and CheckpointStore(out).exists():
                    print(f"rheodem run: {out} already holds a run; use --resume to continue it or choose "
                          "another --out", file=sys.stderr)
                    return 2
                with stop:
                    sim.run(resume=args.resume, stop=stop, lock=lock)
    except RunLockError as exc:
        print(f"rheodem run: {exc}", file=sys.stderr)
        return EXIT_BUSY
    except OutputError as exc:
        print(f"rheodem run: {exc}", file=sys.stderr)
        return EXIT_OUTPUT
    except SimulationError as exc:
        print(f"rheodem run: {exc}", file=sys.stderr)
        return 1
    status = getattr(sim, "status", "finished")
    if status != "finished":
        st = sim.state
        why = stop.signal or stop.requested or status
        again = shlex.join(["rheodem", "run", args.config, "--out", str(out), "--resume"])
        print(f"rheodem run: {status} ({why}) at step {st.step}, t = {st.time:.6g}: checkpoint written; "
              f"continue with: {again}", file=sys.stderr)
        return stop.exit_code if stop.signal else 1
    from rheodem.cli.summary import print_summary
    print_summary(out, quiet=args.quiet)
    return 0
