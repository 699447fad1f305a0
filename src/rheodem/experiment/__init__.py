"""Rheometer data: readers, time-sweep plateaus, master curve, Cox–Merz and overlay on simulations.

Modules:
    units: unit spellings and conversion to SI.
    readers: canonical CSV layout, column maps (TA TRIOS, Anton Paar), TimeSweep, FlowCurve.
    timesweep: relative viscosities vs accumulated strain and their plateaus (shared statistics).
    mastercurve: regimes, master-curve power law, flow-curve summary, Cox–Merz.
    overlay: sweep tables, shift factors, experiment-on-simulation overlay.
    plots: figures (PNG).
    workflow: the ``experiment fit`` / ``experiment overlay`` pipelines.
    commands: the CLI.

See ``docs/EXPERIMENT.md``.
"""

from rheodem.experiment.mastercurve import (
    CoxMerz,
    FlowCurveSummary,
    MasterCurve,
    Regimes,
    classify_regimes,
    cox_merz,
    fit_master_curve,
    summarise_flow_curve,
)
from rheodem.experiment.overlay import (
    ExperimentTable,
    Overlay,
    ShiftFactors,
    SweepTable,
    overlay,
    read_experiment_table,
    read_sweep_table,
    shift_factors,
)
from rheodem.experiment.readers import (
    FORMATS,
    ExperimentFileError,
    FlowCurve,
    InstrumentFormat,
    TimeSweep,
    load_format,
    read_flow_curve,
    read_time_sweep,
)
from rheodem.experiment.timesweep import RelativeSweep, SweepPlateau, analyse_time_sweep, relative
from rheodem.experiment.units import UnknownUnitError, to_si

__all__ = [
    "CoxMerz", "FlowCurveSummary", "MasterCurve", "Regimes", "classify_regimes", "cox_merz",
    "fit_master_curve", "summarise_flow_curve", "ExperimentTable", "Overlay", "ShiftFactors",
    "SweepTable", "overlay", "read_experiment_table", "read_sweep_table", "shift_factors", "FORMATS",
    "ExperimentFileError", "FlowCurve", "InstrumentFormat", "TimeSweep", "load_format",
    "read_flow_curve", "read_time_sweep", "RelativeSweep", "SweepPlateau", "analyse_time_sweep",
    "relative", "UnknownUnitError", "to_si",
]
