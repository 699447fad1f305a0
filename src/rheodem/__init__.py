"""rheodem: hybrid lubrication / granular dynamics (HLGD) of dense non-Brownian suspensions.

Conventions (see ``docs/MODEL.md`` in the shared specification): flow along x,
gradient along y, vorticity along z; forces are on i by j; ``r_ij = r_j - r_i``.
Code units: small-particle radius a = 1, fluid viscosity mu_f = 1.

The public API (docs/API.md), imported lazily so that ``import rheodem`` stays cheap::

    from rheodem import Simulation, load_config, open_run

    sim = Simulation("examples/quick.toml", "runs/quick")     # or a dict of TOML tables
    sim.run(progress=lambda r: print(f"{r.label} {r.value:.2f}/{r.end_value:g}"))
    run = open_run("runs/quick")
    run.cycles_frame()                                         # per-cycle eta', eta'' (pandas)
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("rheodem")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.2.0"

#: public name -> module that defines it
_EXPORTS = {
    # configuration and running
    "load_config": "rheodem.config", "resolve_config": "rheodem.config", "ConfigError": "rheodem.config",
    "Simulation": "rheodem.simulation", "SimulationError": "rheodem.errors",
    "ProgressReport": "rheodem.observers.progress",
    # results
    "open_run": "rheodem.results", "RunResults": "rheodem.results",
    # analyses (compute objects: settings in the constructor, compute(...) returns self)
    "SteadyShearRheology": "rheodem.analysis.rheology", "OscillatoryShearRheology": "rheodem.analysis.rheology",
    "GapDistribution": "rheodem.analysis.microstructure", "Fabric": "rheodem.analysis.microstructure",
    "ContactStatistics": "rheodem.analysis.microstructure",
    "MeanSquareDisplacement": "rheodem.analysis.microstructure", "Hydroclusters": "rheodem.analysis.clusters",
    "RunAnalysis": "rheodem.analysis.summary", "analyze_run": "rheodem.analysis.summary",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rheodem' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return __all__
