"""A finished (or running) run as Python objects: :func:`open_run` and :class:`RunResults`.

    >>> run = open_run("runs/quick")                       # doctest: +SKIP
    >>> run.stress_frame().head()                          # stress.csv as a DataFrame
    >>> run.cycles_frame()[["cycle", "eta_prime", "eta_double_prime"]]   # OS, per cycle
    >>> run.rheology().eta_prime_plateau.mean              # the analysis compute object
    >>> run.analysis().to_dict()                           # what `rheodem analyze --json` prints

Tables are pandas DataFrames; units are those of the run (a = 1, mu_f = 1, time in the unit
of the configured rate), so ``sxy / rate`` and ``eta_prime`` are relative viscosities.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rheodem.analysis.rundir import RunDir

__all__ = ["RunResults", "open_run"]


class RunResults(RunDir):
    """A run directory with DataFrame accessors and the analyses one call away.

    Args:
        path: the run directory (``rheodem run ... --out PATH``).

    Attributes:
        path, meta (run.json), stress (stress.csv columns as arrays): as
        :class:`~rheodem.analysis.rundir.RunDir`.
    """

    @property
    def status(self) -> str:
        """``running``, ``finished``, ``interrupted``, ``stopped`` or ``failed`` (run.json)."""
        return str(self.meta.get("status"))

    @property
    def stop(self) -> dict[str, Any] | None:
        """Why the run ended (``reason``: ``end``, ``steady``, ``cap``, ...), from run.json."""
        return self.meta.get("stop")

    def info(self) -> dict[str, Any]:
        """What ``rheodem info --json`` prints."""
        from rheodem.cli.info import describe

        return describe(self.path)

    def stress_frame(self):
        """``stress.csv`` as a :class:`pandas.DataFrame` (one row per sample)."""
        import pandas as pd

        return pd.DataFrame(self.stress)

    def rheology(self, window: int | None = None):
        """The computed :class:`~rheodem.analysis.rheology.OscillatoryShearRheology` (OS) or
        :class:`~rheodem.analysis.rheology.SteadyShearRheology` (SS) of the stress log;
        ``window``: plateau cycles (OS; default the run's ``[analysis] window``)."""
        from rheodem.analysis.rheology import OscillatoryShearRheology, SteadyShearRheology

        if self.oscillatory:
            w = window or self.config.get("analysis", {}).get("window", 10)
            return OscillatoryShearRheology(self.strain_amplitude, self.angular_frequency, window=w).compute(self.stress)
        if self.flow in ("reversal", "sequence"):
            from rheodem.analysis.protocol import SegmentStatistics

            return SegmentStatistics(self.segment_meta).compute(self.budget_stress())
        return SteadyShearRheology().compute(self.stress)

    def segments_frame(self):
        """Stress, reversal and sequence runs: one row per segment (``index``, ``label``,
        ``control``, the imposed ``shear_rate`` or ``shear_stress``, ``t0``, ``t1``, strains,
        ``mean_rate``, ``mean_stress``, ``eta_r``, ``eta_r_err``, ``rate``, ``rate_err``)."""
        import pandas as pd

        from rheodem.analysis.protocol import SegmentStatistics

        if not self.segmented:
            raise ValueError(f"{self.path}: a {self.flow} run has no segments")
        stats = SegmentStatistics(self.segment_meta).compute(self.budget_stress())
        return pd.DataFrame([r.to_dict() for r in stats.results])

    def cycles_frame(self):
        """Per-cycle rheology of an OS run as a DataFrame: ``cycle`` (1-based), ``gamma_tot``
        (= 4 gamma0 n), ``eta_prime``, ``eta_double_prime``, ``eta_star``, ``i3_i1`` and the
        eta' part of each stress contribution (``eta_prime_<c>``)."""
        import pandas as pd

        if not self.oscillatory:
            raise ValueError(f"{self.path}: a steady-shear run has no cycles")
        o = self.rheology()
        out = {"cycle": o.cycles + 1, "gamma_tot": o.gamma_tot, "eta_prime": o.eta_prime,
               "eta_double_prime": o.eta_double_prime, "eta_star": o.eta_star, "i3_i1": o.i3_i1}
        out.update({f"eta_prime_{c}": v for c, v in o.eta_prime_contributions.items()})
        return pd.DataFrame(out)

    def analysis(self, **settings: Any):
        """The whole-run analysis (:class:`~rheodem.analysis.summary.RunAnalysis`: viscosity,
        budget, gaps, fabric, clusters, MSD); ``settings`` as its constructor."""
        from rheodem.analysis.summary import RunAnalysis

        return RunAnalysis(**settings).compute(self)

    def positions(self, frame: int = -1) -> np.ndarray:
        """Float64 positions [a] of a trajectory frame (default: the last)."""
        return self.snapshot(frame if frame >= 0 else self.n_frames + frame).positions


def open_run(path: str | Path) -> RunResults:
    """Open a run directory (``run.json`` and ``stress.csv`` must exist)."""
    return RunResults(path)
