"""rheodem: hybrid lubrication / granular dynamics (HLGD) of dense non-Brownian suspensions.

Conventions (see ``docs/MODEL.md`` in the shared specification): flow along x,
gradient along y, vorticity along z; forces are on i by j; ``r_ij = r_j - r_i``.
Code units: small-particle radius a = 1, fluid viscosity mu_f = 1.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("rheodem")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.1.0"

__all__ = ["__version__"]
