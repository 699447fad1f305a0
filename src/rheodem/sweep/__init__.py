"""Parameter sweeps: sweep files, case identities, execution on dask.distributed, collection.

- :mod:`rheodem.sweep.spec` -- sweep files (``base``, ``[grid]``, ``[zip]``), expansion;
- :mod:`rheodem.sweep.identity` -- case identities (what the user set) and 0.2.0 directories;
- :mod:`rheodem.sweep.cases` -- the case directories: ``case.json``, their state;
- :mod:`rheodem.sweep.execute` -- running the cases (skip / resume / record failures) on dask;
- :mod:`rheodem.sweep.cluster` -- SLURM worker jobs for a sweep (dask-jobqueue), TLS, the checks;
- :mod:`rheodem.sweep.collect` -- one table row per case (``results.csv``, ``results.parquet``);
- :mod:`rheodem.sweep.tables` -- the results and per-cycle tables, their files;
- :mod:`rheodem.sweep.series`, :mod:`rheodem.sweep.cycle_series` -- what the figures select and
  fit (the drawing: :mod:`rheodem.figures.sweep`, :mod:`rheodem.figures.paper`).

The commands are in :mod:`rheodem.cli.sweep`. dask, distributed and pyarrow are imported only
where needed (``pip install 'rheodem[sweep]'``).
"""

from rheodem.sweep.spec import Case, SweepError, SweepSpec, config_hash, expand, load_sweep

__all__ = ["Case", "SweepError", "SweepSpec", "config_hash", "expand", "load_sweep"]
