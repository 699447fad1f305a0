"""Analysis of run outputs: rheology, microstructure, clusters (small compute objects).

Modules (imported lazily, so ``from rheodem.analysis import X`` loads only what X needs):

- :mod:`~rheodem.analysis.statistics` -- block averages, transients, plateaus, power laws.
- :mod:`~rheodem.analysis.rundir` -- reading a run directory (:class:`RunDir`).
- :mod:`~rheodem.analysis.rheology` -- :class:`SteadyShearRheology`, :class:`OscillatoryShearRheology`.
- :mod:`~rheodem.analysis.microstructure` -- :class:`GapDistribution`, :class:`Fabric`,
  :class:`ContactStatistics`, :class:`MeanSquareDisplacement`, F_a and Sr.
- :mod:`~rheodem.analysis.clusters` -- :class:`Hydroclusters` (Lees–Edwards spanning).
- :mod:`~rheodem.analysis.summary` -- :class:`RunAnalysis`, :func:`analyze_run` (whole run),
  :func:`summarize_run` (its one line).
- :mod:`~rheodem.analysis.cycles` -- :class:`CycleViscosity` (per-cycle eta', eta'' of a long
  log), :func:`read_stress_columns` (fast column reader).
- :mod:`~rheodem.analysis.transient` -- :func:`relaxation` of eta*(n), :class:`TransientCollapse`
  (master curve of n Sr^alpha gamma0^beta).
- :mod:`~rheodem.analysis.regimes` -- :class:`TwoRegimeFit` (power law below Sr_crit, plateau above).

Each compute object takes its settings in the constructor; ``compute(...)`` returns
``self``; results are properties that raise ``AttributeError`` before ``compute``.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "block_average": "statistics", "detect_transient": "statistics", "plateau": "statistics",
    "power_law_fit": "statistics", "statistical_inefficiency": "statistics",
    "BlockAverage": "statistics", "Plateau": "statistics", "PowerLawFit": "statistics",
    "RunDir": "rundir", "RunDirError": "rundir", "Snapshot": "rundir",
    "SteadyShearRheology": "rheology", "OscillatoryShearRheology": "rheology", "summarize_run": "summary",
    "GapDistribution": "microstructure", "Fabric": "microstructure", "ContactStatistics": "microstructure",
    "MeanSquareDisplacement": "microstructure", "Pairs": "microstructure", "pairs_of": "microstructure",
    "adhesive_force_scale": "microstructure", "relative_shear_rate": "microstructure",
    "Hydroclusters": "clusters",
    "RunAnalysis": "summary", "analyze_run": "summary",
    "CycleViscosity": "cycles", "read_stress_columns": "cycles",
    "TransientCollapse": "transient", "Relaxation": "transient", "StretchedExponential": "transient",
    "relaxation": "transient",
    "TwoRegimeFit": "regimes", "SlopeEstimate": "regimes",
    "SegmentStatistics": "protocol", "SegmentResult": "protocol", "ReversalTransient": "protocol",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'rheodem.analysis' has no attribute {name!r}")
    return getattr(importlib.import_module(f"rheodem.analysis.{mod}"), name)
