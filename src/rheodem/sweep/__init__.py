"""Parameter sweeps: sweep files, execution on dask.distributed, collection and paper figures.

- :mod:`rheodem.sweep.spec` -- sweep files (``base``, ``[grid]``, ``[zip]``), expansion, case hashes;
- :mod:`rheodem.sweep.execute` -- running the cases (skip / resume / record failures) on dask;
- :mod:`rheodem.sweep.collect` -- one table row per case (``results.csv``, ``results.parquet``);
- :mod:`rheodem.figures.sweep` -- the paper's Figs. 2-5 from collected sweeps;
- :mod:`rheodem.cli.sweep` -- ``rheodem sweep``, ``rheodem collect``, ``rheodem figure``.

dask, distributed and pyarrow are imported only where needed (``pip install 'rheodem[sweep]'``).
"""

from rheodem.sweep.spec import Case, SweepError, SweepSpec, config_hash, expand, load_sweep

__all__ = ["Case", "SweepError", "SweepSpec", "config_hash", "expand", "load_sweep"]
