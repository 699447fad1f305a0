"""Units of rheometer exports and their conversion to SI.

Every quantity read by :mod:`rheodem.experiment.readers` has a *kind*
(``time``, ``angular_frequency``, ``strain``, ``stress``, ``viscosity``,
``shear_rate``); each kind has a table of accepted unit spellings and the
factor that converts a value in that unit to the SI unit of the kind:

========================  ==========  =============================================
kind                      SI unit     accepted spellings (after normalisation)
========================  ==========  =============================================
``time``                  s           s, ms, min, h
``angular_frequency``     rad/s       rad/s, rad.s^-1; **Hz** (multiplied by 2 pi)
``strain``                1 (-)       %, -, 1, mm/mm, strain units are fractions
``stress`` (moduli, N1)   Pa          Pa, mPa, kPa, MPa, dyn/cm^2
``viscosity``             Pa.s        Pa.s, mPa.s, kPa.s, cP, P
``shear_rate``            1/s         1/s, s^-1, 1/min
========================  ==========  =============================================

Spellings are normalised before lookup: the middle dot (``·``, ``⋅``), ``*``
and blanks between unit symbols become ``.``; superscript minus-one (``⁻¹``)
becomes ``^-1``; ``²`` becomes ``^2``; ``Pas`` is accepted for ``Pa.s``.
Unit symbols are case-sensitive (``mPa`` is not ``MPa``).
"""

from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["UNITS", "UnknownUnitError", "normalise_unit", "to_si", "si_factor", "known_units"]

_TWO_PI = 2.0 * math.pi

#: kind -> {normalised unit spelling -> factor to the SI unit of the kind}
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0},
    "angular_frequency": {
        "rad/s": 1.0,
        "rad.s^-1": 1.0,
        "rad/sec": 1.0,
        "Hz": _TWO_PI,
    },
    "strain": {"%": 1e-2, "-": 1.0, "1": 1.0, "mm/mm": 1.0, "fraction": 1.0},
    "stress": {
        "Pa": 1.0,
        "mPa": 1e-3,
        "kPa": 1e3,
        "MPa": 1e6,
        "dyn/cm^2": 0.1,
    },
    "viscosity": {
        "Pa.s": 1.0,
        "mPa.s": 1e-3,
        "kPa.s": 1e3,
        "cP": 1e-3,
        "P": 0.1,
    },
    "shear_rate": {"1/s": 1.0, "s^-1": 1.0, "1/min": 1.0 / 60.0},
}


class UnknownUnitError(ValueError):
    """A unit spelling not in :data:`UNITS` for the quantity's kind."""

    def __init__(self, unit: str, kind: str) -> None:
        self.unit = unit
        self.kind = kind
        super().__init__(
            f"unknown unit {unit!r} for {kind.replace('_', ' ')}; "
            f"known: {', '.join(known_units(kind))}"
        )


def normalise_unit(unit: str) -> str:
    """Return the canonical spelling of ``unit`` used as key of :data:`UNITS`.

    Strips surrounding brackets and blanks, maps ``·``/``⋅``/``∙``/``*``/blanks
    between symbols to ``.``, ``⁻¹``/``-1`` exponents to ``^-1`` and ``²`` to
    ``^2``; ``Pas``/``mPas`` become ``Pa.s``/``mPa.s``.
    """
    u = unit.strip()
    if len(u) >= 2 and u[0] in "[(" and u[-1] in "])":
        u = u[1:-1].strip()
    u = u.replace("⁻¹", "^-1").replace("²", "^2").replace("μ", "u").replace("µ", "u")
    u = re.sub(r"\s*[·⋅∙*]\s*", ".", u)
    u = re.sub(r"\s+", ".", u)
    u = re.sub(r"(?<=[A-Za-z])-1$", "^-1", u)  # "s-1" -> "s^-1"
    u = re.sub(r"\^\(-1\)", "^-1", u)
    if u in ("Pas", "mPas", "kPas"):
        u = u[:-1] + ".s"
    return u


def known_units(kind: str) -> list[str]:
    """Accepted (normalised) unit spellings for ``kind``."""
    return list(UNITS[kind])


def si_factor(unit: str, kind: str) -> float:
    """Factor converting a value in ``unit`` to the SI unit of ``kind``.

    Raises :class:`UnknownUnitError` when the unit is not known for the kind
    (an empty unit is unknown for every kind: strain must say ``%`` or ``-``).
    """
    if kind not in UNITS:
        raise KeyError(f"unknown quantity kind {kind!r}")
    key = normalise_unit(unit)
    try:
        return UNITS[kind][key]
    except KeyError:
        raise UnknownUnitError(unit, kind) from None


def to_si(values: np.ndarray | float, unit: str, kind: str) -> np.ndarray:
    """Convert ``values`` given in ``unit`` to the SI unit of ``kind``.

    Example: ``to_si([50.0], "%", "strain")`` -> ``array([0.5])``;
    ``to_si([1.0], "Hz", "angular_frequency")`` -> ``array([6.283...])`` [rad/s].
    """
    return np.asarray(values, dtype=float) * si_factor(unit, kind)
