"""The clusters a sweep starts on a batch system, and the TLS that guards every non-local one.

``rheodem sweep SWEEP.toml --slurm`` (or :func:`rheodem.sweep.execute.run_sweep` with
``slurm=``) starts a ``dask_jobqueue.SLURMCluster`` from a few settings -- the ``[cluster]``
table of the sweep file, overridden by the command line -- keeps its worker jobs, and shuts
it down at the end (its jobs are cancelled). What it sets up:

- **Jobs.** ``cores`` single-threaded dask workers per job (``--nthreads 1``, one case each,
  ``NUMBA_NUM_THREADS=1``), ``memory`` per job, ``walltime`` per job, in ``partition`` under
  ``account``; ``ceil(workers / cores)`` jobs. A job that ends (time limit, ``scancel``,
  node failure) is replaced while cases remain (:func:`replace_ended_jobs`, polled by the
  sweep's loop).
- **Pre-emption warning.** ``#SBATCH --signal=B:TERM@<signal_seconds>``: SLURM sends SIGTERM
  to the job's shell that long before the time limit; the job's last line is ``exec
  python -m distributed.cli.dask_worker ...`` so that the shell *is* the worker command, which
  closes its workers; each running case checkpoints and returns ``"interrupted"`` and the
  sweep resubmits it to another worker, where it resumes
  (:mod:`rheodem.sweep.worker_signals`). ``scancel`` sends SIGTERM to every process of the
  job: the same path. A case killed without warning resumes from its last periodic
  checkpoint (``[output] checkpoint_interval``).
- **Security.** TLS between the client, the scheduler and the workers, always
  (``require_encryption``): the user's certificate files (``tls_ca_file``, ``tls_cert``,
  ``tls_key``) or temporary self-signed ones made for this sweep
  (``distributed.security.Security.temporary()``), which the worker jobs read from
  ``SWEEP_DIR/.cluster/`` (a directory only the user can read, on the shared file system).
  Anyone who can reach an unencrypted dask scheduler can run code as its owner; with TLS
  the scheduler refuses a peer without a certificate signed by the sweep's CA. The
  dashboard listens on 127.0.0.1 only (``ssh -L`` to see it).
- **A lost scheduler.** The scheduler lives in the sweep process. If that process dies,
  the workers lose it and exit after ``death_timeout`` seconds (their cases checkpoint on
  the way out), the jobs end, and nothing is lost: ``outcome.json``/``run.json`` say
  ``interrupted`` or the last checkpoint is there, and running the same command again
  resumes every unfinished case (the case's ``run.lock`` of a dead process is taken over).

Every setting is checked by :func:`slurm_settings` before anything is submitted; a bad one
raises :class:`~rheodem.sweep.spec.SweepError` naming its key and the allowed values.
"""

from __future__ import annotations

import math
import os
import re
import shlex
import subprocess
import sys
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rheodem.sweep.spec import SweepError

__all__ = ["ALLOWED_FAILURES", "CLUSTER_KEYS", "SlurmSettings", "slurm_settings", "parse_walltime", "format_walltime",
           "parse_memory", "make_security", "start_slurm_cluster", "replace_ended_jobs",
           "check_scheduler_address", "UnencryptedSchedulerWarning", "WORKER_ENV_LINES", "with_workers"]

#: Keys of the ``[cluster]`` table and their meaning (the units are in :class:`SlurmSettings`).
CLUSTER_KEYS: dict[str, str] = {
    "type": 'the batch system: "slurm"',
    "walltime": "time limit of each worker job, SLURM format ([D-]HH:MM:SS, MM, MM:SS, D-HH, D-HH:MM); required",
    "cores": "cores per job = single-threaded dask workers per job, integer >= 1 (default 1)",
    "memory": 'memory per job, e.g. "4GB", "500MiB" (default "2GB")',
    "workers": "dask workers in all (jobs = ceil(workers / cores)), integer >= 1 (default: cores)",
    "partition": "SLURM partition (#SBATCH -p); default: the cluster's default partition",
    "account": "SLURM account (#SBATCH -A); default: none",
    "signal_seconds": "seconds before the time limit at which SLURM sends the pre-emption SIGTERM, "
                      "integer 0..65535, less than the walltime (0: none; default 120)",
    "death_timeout": "seconds a worker outlives a lost scheduler before it exits, > 0 (default 120)",
    "prologue": "shell lines run by each job before the worker starts (list of strings)",
    "job_directives": 'extra #SBATCH options, e.g. ["--qos=short"] (list of strings)',
    "python": "the Python of the workers (default: this one)",
    "log_directory": "directory of the jobs' output (default: SWEEP_DIR/slurm-logs)",
    "scheduler_host": "address the scheduler binds to, which the compute nodes reach (default: dask's choice)",
    "tls_ca_file": "your CA certificate (PEM); with tls_cert and tls_key instead of temporary certificates",
    "tls_cert": "your certificate (PEM), signed by tls_ca_file",
    "tls_key": "the private key of tls_cert (PEM)",
}

#: Worker losses a case survives on a SLURM cluster before dask gives up on it (``KilledWorker``;
#: dask's default is 3). A job ended by its time limit, its pre-emption signal or ``scancel``
#: closes its workers through their nanny, which the scheduler counts as a loss of the cases
#: not yet returned (one that had checkpointed and returned ``interrupted`` is not counted);
#: every rerun resumes from the checkpoint, so a case that spans several jobs needs several.
ALLOWED_FAILURES = 50

#: Environment of every worker job: one thread per case.
WORKER_ENV_LINES = ("export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1",)

_WALLTIME = re.compile(r"^(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?$")


class UnencryptedSchedulerWarning(UserWarning):
    """A sweep was pointed at a dask scheduler over plain TCP on another host."""


@dataclass(frozen=True)
class SlurmSettings:
    """A SLURM cluster for a sweep (see :data:`CLUSTER_KEYS`).

    Attributes:
        walltime_seconds: time limit of each worker job [s].
        cores: cores per job = workers per job (each single-threaded).
        memory_bytes: memory per job [bytes].
        workers: dask workers in all.
        partition, account: SLURM partition and account (None: the site's default / none).
        signal_seconds: the pre-emption SIGTERM this long before the time limit [s] (0: none).
        death_timeout: a worker without its scheduler exits after this long [s].
        prologue: shell lines run before the worker (after :data:`WORKER_ENV_LINES`).
        job_directives: extra ``#SBATCH`` options.
        python: the workers' Python executable.
        log_directory: where the jobs' output goes (None: ``SWEEP_DIR/slurm-logs``).
        scheduler_host: address the scheduler binds to (None: dask's default).
        tls_ca_file, tls_cert, tls_key: the user's certificates (None: temporary ones).
    """

    walltime_seconds: int
    cores: int = 1
    memory_bytes: int = 2_000_000_000
    workers: int = 1
    partition: str | None = None
    account: str | None = None
    signal_seconds: int = 120
    death_timeout: float = 120.0
    prologue: tuple[str, ...] = ()
    job_directives: tuple[str, ...] = ()
    python: str = field(default_factory=lambda: sys.executable)
    log_directory: str | None = None
    scheduler_host: str | None = None
    tls_ca_file: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None

    @property
    def jobs(self) -> int:
        """Worker jobs to keep: ``ceil(workers / cores)``."""
        return max(1, math.ceil(self.workers / self.cores))

    @property
    def walltime(self) -> str:
        """The time limit as ``#SBATCH -t`` takes it (``HH:MM:SS``)."""
        return format_walltime(self.walltime_seconds)


def parse_walltime(value: Any, key: str = "cluster.walltime") -> int:
    """Seconds of a SLURM time limit: ``MM``, ``MM:SS``, ``HH:MM:SS``, ``D-HH``, ``D-HH:MM``,
    ``D-HH:MM:SS`` (a bare integer is minutes, as in ``sbatch -t``).

    Raises:
        SweepError: not one of these forms, or not positive (the message names ``key``).
    """
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise SweepError(f"{key}: expected a SLURM time limit such as \"04:00:00\" or \"1-12:00:00\", "
                         f"got {value!r}")
    text = str(value).strip()
    m = _WALLTIME.match(text)
    if m is None:
        raise SweepError(f"{key}: {value!r} is not a SLURM time limit; allowed: MM, MM:SS, HH:MM:SS, D-HH, "
                         f"D-HH:MM, D-HH:MM:SS (e.g. \"04:00:00\")")
    days, a, b, c = m.groups()
    parts = [int(a)] + [int(x) for x in (b, c) if x is not None]
    if days is not None:  # D-HH[:MM[:SS]]
        h, mi, s = (parts + [0, 0])[:3]
        seconds = int(days) * 86400 + h * 3600 + mi * 60 + s
    elif len(parts) == 1:  # MM
        seconds = parts[0] * 60
    elif len(parts) == 2:  # MM:SS
        seconds = parts[0] * 60 + parts[1]
    else:  # HH:MM:SS
        seconds = parts[0] * 3600 + parts[1] * 60 + parts[2]
    if seconds <= 0:
        raise SweepError(f"{key}: {value!r} is not a positive time limit")
    return seconds


def format_walltime(seconds: int) -> str:
    """``HH:MM:SS`` of a time limit in seconds (SLURM rounds it up to whole minutes)."""
    seconds = int(seconds)
    return f"{seconds // 3600:02d}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def parse_memory(value: Any, key: str = "cluster.memory") -> int:
    """Bytes of a memory size (``"4GB"``, ``"500MiB"``, an integer of bytes).

    Raises:
        SweepError: unparsable or not positive (the message names ``key``).
    """
    from dask.utils import parse_bytes

    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise SweepError(f"{key}: expected a memory size such as \"4GB\", got {value!r}")
    try:
        n = int(parse_bytes(value))
    except (ValueError, TypeError):
        raise SweepError(f"{key}: {value!r} is not a memory size; allowed: a positive number with a unit "
                         f"(B, kB, MB, GB, TB, KiB, MiB, GiB, ...), e.g. \"4GB\"") from None
    if n <= 0:
        raise SweepError(f"{key}: {value!r} must be positive")
    return n


def _positive_int(value: Any, key: str, low: int = 1, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        span = f"{low}..{high}" if high is not None else f">= {low}"
        raise SweepError(f"{key}: {value!r} is not allowed; expected an integer {span}")
    return value


def _text(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SweepError(f"{key}: expected a non-empty string, got {value!r}")
    return value


def _lines(value: Any, key: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SweepError(f"{key}: expected a list of strings, got {value!r}")
    return tuple(value)


def slurm_settings(table: dict[str, Any] | None = None, **overrides: Any) -> SlurmSettings:
    """Check and convert the ``[cluster]`` table (``overrides``: the command line's values,
    None = not given) into :class:`SlurmSettings`; nothing is submitted.

    Raises:
        SweepError: an unknown key, a missing walltime, or an impossible request (cores or
            workers < 1, an unparsable memory or walltime, a signal not before the time
            limit, certificate files missing or given in part), naming the key.
    """
    raw = dict(table or {})
    unknown = sorted(k for k in raw if k not in CLUSTER_KEYS)
    if unknown:
        raise SweepError(f"[cluster]: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(CLUSTER_KEYS)}")
    for k, v in overrides.items():
        if k not in CLUSTER_KEYS:
            raise TypeError(f"slurm_settings: unknown setting {k!r}")
        if v is not None:
            raw[k] = v
    kind = raw.get("type", "slurm")
    if kind != "slurm":
        raise SweepError(f"cluster.type: {kind!r} is not supported; allowed: \"slurm\"")
    if "walltime" not in raw:
        raise SweepError("cluster.walltime: a SLURM sweep needs the time limit of its worker jobs "
                         "([cluster] walltime = \"04:00:00\" in the sweep file, or --walltime)")
    walltime = parse_walltime(raw["walltime"])
    cores = _positive_int(raw.get("cores", 1), "cluster.cores")
    memory = parse_memory(raw.get("memory", "2GB"))
    workers = _positive_int(raw.get("workers", cores), "cluster.workers")
    signal_seconds = _positive_int(raw.get("signal_seconds", min(120, walltime // 2)), "cluster.signal_seconds",
                                   0, 65535)
    if signal_seconds >= walltime:
        raise SweepError(f"cluster.signal_seconds: {signal_seconds} s is not before the end of a "
                         f"{format_walltime(walltime)} job; allowed: 0 .. {walltime - 1}")
    death_timeout = raw.get("death_timeout", 120.0)
    if isinstance(death_timeout, bool) or not isinstance(death_timeout, (int, float)) or not death_timeout > 0:
        raise SweepError(f"cluster.death_timeout: {death_timeout!r} is not allowed; expected seconds > 0")
    tls = {k: raw.get(k) for k in ("tls_ca_file", "tls_cert", "tls_key")}
    given = [k for k, v in tls.items() if v is not None]
    if given and len(given) != 3:
        missing = [k for k in tls if tls[k] is None]
        raise SweepError(f"cluster.{missing[0]}: your own certificates need all of tls_ca_file, tls_cert and "
                         f"tls_key (or none of them: temporary certificates)")
    for k in given:
        path = Path(os.path.expanduser(_text(tls[k], f"cluster.{k}")))
        if not path.is_file():
            raise SweepError(f"cluster.{k}: {path} is not a file")
        tls[k] = str(path.resolve())
    opt = {k: (None if raw.get(k) is None else _text(raw[k], f"cluster.{k}"))
           for k in ("partition", "account", "log_directory", "scheduler_host")}
    python = _text(raw.get("python", sys.executable), "cluster.python")
    return SlurmSettings(walltime_seconds=walltime, cores=cores, memory_bytes=memory, workers=workers,
                         signal_seconds=signal_seconds, death_timeout=float(death_timeout),
                         prologue=_lines(raw.get("prologue", []), "cluster.prologue"),
                         job_directives=_lines(raw.get("job_directives", []), "cluster.job_directives"),
                         python=python, **opt, **tls)


def make_security(settings: SlurmSettings | None = None) -> Any:
    """The TLS of a cluster: the user's certificates when ``settings`` names them, else
    temporary self-signed ones (``Security.temporary()``); encryption required either way."""
    from distributed.security import Security

    if settings is not None and settings.tls_cert is not None:
        return Security(tls_ca_file=settings.tls_ca_file, tls_client_cert=settings.tls_cert,
                        tls_client_key=settings.tls_key, tls_scheduler_cert=settings.tls_cert,
                        tls_scheduler_key=settings.tls_key, tls_worker_cert=settings.tls_cert,
                        tls_worker_key=settings.tls_key, require_encryption=True)
    return Security.temporary()


def _private_dir(path: Path) -> Path:
    """``path`` created readable by its owner only (it holds the workers' private key)."""
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    return path


def start_slurm_cluster(settings: SlurmSettings, sweep_dir: str | Path, *, name: str = "rheodem") -> Any:
    """A ``dask_jobqueue.SLURMCluster`` for ``settings``, its scheduler started here with TLS
    (no job is submitted: call ``cluster.scale(jobs=settings.jobs)``).

    The temporary certificates, if any, are written for the jobs to
    ``SWEEP_DIR/.cluster/`` (mode 0700); the jobs' output goes to ``settings.log_directory``
    (default ``SWEEP_DIR/slurm-logs``).

    Raises:
        ImportError: dask-jobqueue is not installed (``pip install 'rheodem[cluster]'``).
    """
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError as exc:
        raise ImportError(f"{exc}: `--slurm` needs dask-jobqueue: pip install 'rheodem[cluster]'") from exc

    sweep_dir = Path(sweep_dir).resolve()
    security = make_security(settings)
    shared = _private_dir(sweep_dir / ".cluster")
    logs = Path(settings.log_directory) if settings.log_directory else sweep_dir / "slurm-logs"
    logs.mkdir(parents=True, exist_ok=True)
    directives = list(settings.job_directives)
    if settings.signal_seconds > 0:
        directives.append(f"--signal=B:TERM@{settings.signal_seconds}")
    scheduler_options: dict[str, Any] = {"dashboard_address": "127.0.0.1:0"}
    if settings.scheduler_host:
        scheduler_options["host"] = settings.scheduler_host
    import dask

    with warnings.catch_warnings(), dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        warnings.simplefilter("ignore", FutureWarning)
        cluster = SLURMCluster(
            name=name, queue=settings.partition, account=settings.account,
            cores=settings.cores, processes=settings.cores, memory=f"{settings.memory_bytes}B",
            walltime=settings.walltime,
            # `exec`: the job's shell becomes the worker command, so that SLURM's --signal=B:TERM reaches it
            python=f"exec {shlex.quote(settings.python)}",
            job_script_prologue=[*WORKER_ENV_LINES, *settings.prologue],
            job_extra_directives=directives,
            death_timeout=settings.death_timeout,
            log_directory=str(logs), shared_temp_directory=str(shared),
            security=security, protocol="tls://", scheduler_options=scheduler_options,
        )
    return cluster


def _queued_job_ids() -> set[str] | None:
    """Ids of the jobs SLURM still holds for this user (None: squeue failed)."""
    try:
        out = subprocess.run(["squeue", "-h", "-o", "%i", "-u", str(os.getuid())], capture_output=True, text=True,
                             timeout=30, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {line.strip() for line in out.split() if line.strip()}


def replace_ended_jobs(cluster: Any, jobs: int) -> int:
    """Submit new worker jobs for those that SLURM no longer holds (ended at their time
    limit, cancelled, failed), up to ``jobs`` of them; returns how many ended.

    dask-jobqueue keeps a job that has ended in its plan, so without this a sweep would
    wait for workers that never come back. Never shrinks the cluster (a job retired now
    would interrupt the cases it runs): with fewer cases left than workers, ended jobs are
    simply not replaced.
    """
    queued = _queued_job_ids()
    if queued is None:
        return 0
    seen: set = cluster.__dict__.setdefault("_rheodem_seen_jobs", set())
    seen.update(cluster.workers)
    ended = [name for name, job in list(cluster.workers.items())
             if getattr(job, "job_id", None) and str(job.job_id) not in queued]
    # jobs whose worker left and that dask-jobqueue already dropped (still planned, never reopened)
    ended += [name for name in cluster.worker_spec if name in seen and name not in cluster.workers]
    for name in ended:
        cluster.worker_spec.pop(name, None)
    if len(cluster.worker_spec) < jobs:
        cluster.scale(jobs=jobs)
    return len(ended)


def check_scheduler_address(address: str) -> str:
    """Warn (:class:`UnencryptedSchedulerWarning`) when a scheduler on another host is
    reached over unencrypted TCP; returns the address unchanged."""
    scheme, _, rest = address.partition("://")
    if not rest:
        scheme, rest = "tcp", address
    host = rest.rsplit(":", 1)[0].strip("[]") if ":" in rest else rest
    if scheme.lower() in ("tcp", "ws") and host not in ("127.0.0.1", "localhost", "::1"):
        warnings.warn(
            f"the dask scheduler {address} is reached over unencrypted {scheme}://: anyone who can connect "
            f"to it can run code as you, and see the sweep's data; use a tls:// address with certificates "
            f"(--tls-ca-file, --tls-cert, --tls-key) or --slurm (TLS by default)",
            UnencryptedSchedulerWarning, stacklevel=2)
    return address


def with_workers(settings: SlurmSettings, workers: int | None) -> SlurmSettings:
    """``settings`` with another worker count (None: unchanged)."""
    return settings if workers is None else replace(settings, workers=workers)
