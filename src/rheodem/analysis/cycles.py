"""Per-cycle viscosities of an oscillatory run, read fast from a long ``stress.csv``.

- :func:`read_stress_columns` -- only the requested columns of a ``stress.csv``
  (pyarrow's multi-threaded CSV reader when installed, numpy's otherwise); a torn last
  line (a row being written) is ignored, so a running or interrupted run can be read.
- :class:`CycleViscosity` -- for every whole cycle n (1-based) of gamma(t) = g0 sin wt:
  eta'_n, eta''_n, |eta*|_n and the eta' part of each stress contribution, with the
  same integrals as :class:`~rheodem.analysis.rheology.OscillatoryShearRheology`
  (trapezoid on the actual sample times, :func:`~rheodem.analysis.statistics.cycle_integrals`),
  but only the first harmonic, so a log of 10^6 samples costs ~0.1 s and little memory.
- :func:`dense_cycle_integrals` -- with dense output (``[output] sample_times =
  "interpolated"``: the rows carry the exact integrals of Sxy cos/sin over every step,
  ``int_cos_sxy_<c>``, ``int_sin_sxy_<c>``) the per-cycle integrals are their sums, exact
  to the time integration; both classes use them when the log has them.

Contributions (``sxy_<c>`` columns of ``stress.csv``, each the symmetrised xy part, so
they add up to ``sxy``): ``stokes``, ``lubrication``, ``contact`` (= ``contact_normal`` +
``contact_tangential``), ``repulsion``, ``attraction``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from rheodem.analysis.base import Compute, computed_property
from rheodem.analysis.statistics import cycle_integrals, interval_sums

__all__ = ["read_stress_columns", "CycleViscosity", "CYCLE_CONTRIBUTIONS", "STRESS_COLUMNS_NEEDED",
           "dense_cycle_integrals"]

#: Contribution -> the ``stress.csv`` columns that add up to it.
CYCLE_CONTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "stokes": ("sxy_stokes",),
    "lubrication": ("sxy_lubrication",),
    "contact": ("sxy_contact_normal", "sxy_contact_tangential"),
    "repulsion": ("sxy_repulsion",),
    "attraction": ("sxy_attraction",),
}
#: The raw contributions of the dense output's integral columns.
DENSE_CONTRIBUTIONS = ("stokes", "lubrication", "contact_normal", "contact_tangential", "repulsion", "attraction")
#: Columns :class:`CycleViscosity` reads (the dense output's when the log has them).
STRESS_COLUMNS_NEEDED: tuple[str, ...] = ("t", "sxy") + tuple(c for cols in CYCLE_CONTRIBUTIONS.values()
                                                             for c in cols) \
    + tuple(f"int_{f}_sxy_{c}" for f in ("cos", "sin") for c in DENSE_CONTRIBUTIONS)


def dense_cycle_integrals(stress: Mapping[str, np.ndarray], edges: np.ndarray
                          ) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Per raw contribution ``c`` (``sxy_<c>``), the integrals over ``[edges[m], edges[m+1]]``
    of ``Sxy_c cos(omega t)`` and ``Sxy_c sin(omega t)`` from the dense output's columns, and
    under ``"total"`` their sums; None when the log has no such columns or an edge is not a
    row time (:func:`~rheodem.analysis.statistics.interval_sums`)."""
    names = [f"int_{f}_sxy_{c}" for f in ("cos", "sin") for c in DENSE_CONTRIBUTIONS]
    if "t" not in stress or not all(k in stress for k in names):
        return None
    g = np.column_stack([np.asarray(stress[k], dtype=np.float64) for k in names])
    sums = interval_sums(stress["t"], g, edges)
    if sums is None:
        return None
    nc = len(DENSE_CONTRIBUTIONS)
    out = {c: (sums[:, m], sums[:, nc + m]) for m, c in enumerate(DENSE_CONTRIBUTIONS)}
    out["total"] = (sums[:, :nc].sum(axis=1), sums[:, nc:].sum(axis=1))
    return out


def _complete_length(path: Path) -> tuple[int, int, list[str]]:
    """(bytes up to the end of the last complete line, bytes of the header line, header names)."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        header = fh.readline()
        if not header.endswith(b"\n"):
            return 0, 0, []
        names = [c.strip() for c in header.decode().split(",")]
        fh.seek(max(len(header), size - 65536))
        tail = fh.read()
    start = size - len(tail)
    k = tail.rfind(b"\n")
    end = start + k + 1 if k >= 0 else len(header)
    return max(end, len(header)), len(header), names


def read_stress_columns(path: str | Path, columns: Sequence[str] = STRESS_COLUMNS_NEEDED,
                        engine: str = "auto") -> dict[str, np.ndarray]:
    """Columns of a ``stress.csv`` (header + numeric rows) as float64 arrays.

    Only ``columns`` that the header has are read (missing ones are absent from the
    result). A last line without its newline (being written) is ignored.

    Args:
        path: the CSV file.
        columns: names to read.
        engine: ``"pyarrow"``, ``"numpy"`` or ``"auto"`` (pyarrow when installed).

    Raises:
        FileNotFoundError: no such file. ValueError: a row that is not numeric.
    """
    p = Path(path)
    if engine not in ("auto", "pyarrow", "numpy"):
        raise ValueError(f"engine must be 'auto', 'pyarrow' or 'numpy', got {engine!r}")
    end, header_len, names = _complete_length(p)
    want = [c for c in columns if c in names]
    if not names or not want:
        return {}
    if end <= header_len:
        return {c: np.empty(0) for c in want}
    if engine in ("auto", "pyarrow"):
        try:
            import pyarrow as pa
            import pyarrow.csv as pcsv
        except ImportError:
            if engine == "pyarrow":
                raise
        else:
            try:
                with pa.memory_map(str(p)) as mm:  # zero copy; only the complete lines
                    table = pcsv.read_csv(pa.BufferReader(mm.read_buffer(end)), convert_options=pcsv.ConvertOptions(
                        include_columns=want, column_types={c: pa.float64() for c in want}))
            except pa.ArrowInvalid as exc:
                raise ValueError(f"{p}: not a numeric CSV ({exc})") from exc
            return {c: np.ascontiguousarray(table.column(c).to_numpy(zero_copy_only=False), dtype=np.float64)
                    for c in want}
    import io

    with p.open("rb") as fh:
        text = fh.read(end).decode()
    idx = [names.index(c) for c in want]
    try:
        data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, usecols=idx, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{p}: not a numeric CSV ({exc})") from exc
    return {c: np.ascontiguousarray(data[:, k]) for k, c in enumerate(want)}


class CycleViscosity(Compute):
    """eta', eta'', |eta*| and per-contribution eta' of every whole cycle of an OS stress log.

    For cycle n (1-based), ``[(n-1)T, nT]`` with ``T = 2 pi / omega`` (cycles are counted
    from ``t = 0``; a log starting later begins with the first whole cycle):

    .. math::

        \\eta'_n = \\frac{2}{T\\gamma_0\\omega\\mu}\\int \\Sigma_{xy}\\cos\\omega t\\,dt,\\qquad
        \\eta''_n = \\frac{2}{T\\gamma_0\\omega\\mu}\\int \\Sigma_{xy}\\sin\\omega t\\,dt

    (relative viscosities; the same numbers as
    :class:`~rheodem.analysis.rheology.OscillatoryShearRheology`), and ``eta'_c`` from the
    ``sxy_<c>`` columns: trapezoid on the rows, or with dense output the sums of the rows'
    exact integrals (:func:`dense_cycle_integrals`). The accumulated strain at the end of cycle n is ``4 g0 n``.

    Args:
        strain_amplitude: g0.
        angular_frequency: omega [rad/time].
        viscosity: mu_f (1).
    """

    def __init__(self, strain_amplitude: float, angular_frequency: float, viscosity: float = 1.0):
        if not (strain_amplitude > 0 and angular_frequency > 0):
            raise ValueError("strain_amplitude and angular_frequency must be > 0")
        if not viscosity > 0:
            raise ValueError("viscosity must be > 0")
        self.strain_amplitude = float(strain_amplitude)
        self.angular_frequency = float(angular_frequency)
        self.viscosity = float(viscosity)

    def _settings(self):
        return {"strain_amplitude": self.strain_amplitude, "angular_frequency": self.angular_frequency,
                "viscosity": self.viscosity}

    def compute(self, stress: Mapping[str, np.ndarray]) -> "CycleViscosity":
        """Analyse ``stress`` (columns ``t``, ``sxy`` and any ``sxy_<c>``).

        A log without a whole cycle gives zero cycles (not an error): a run that has just
        started simply has no cycle yet.

        Raises:
            KeyError: no ``t`` or ``sxy`` column. ValueError: times not increasing.
        """
        for c in ("t", "sxy"):
            if c not in stress:
                raise KeyError(f"stress log has no column '{c}'")
        t = np.asarray(stress["t"], dtype=np.float64)
        g0, w = self.strain_amplitude, self.angular_frequency
        period = 2.0 * math.pi / w
        self._contribs = {}
        empty = np.empty(0)
        self._n = np.empty(0, dtype=np.int64)
        self._e1 = self._e2 = empty
        ok = t.size >= 2
        if ok and np.any(np.diff(t) <= 0):
            raise ValueError("stress log: sample times are not increasing")
        if ok:
            tol = 1e-9
            n_first = int(math.ceil(t[0] / period - tol))
            n_last = int(math.floor(t[-1] / period + tol))
            ok = n_last - n_first >= 1
        if not ok:
            for c in CYCLE_CONTRIBUTIONS:
                self._contribs[c] = None
            self._mark_computed()
            return self
        edges = np.clip(np.arange(n_first, n_last + 1) * period, t[0], t[-1])
        cs, sn = np.cos(w * t), np.sin(w * t)
        scale = 2.0 / (period * g0 * w * self.viscosity)
        self._n = np.arange(n_first, n_last, dtype=np.int64) + 1
        dense = dense_cycle_integrals(stress, edges)
        if dense is not None:  # exact integrals over every step (dense output)
            self._e1, self._e2 = scale * dense["total"][0], scale * dense["total"][1]
            for c, cols in CYCLE_CONTRIBUTIONS.items():
                self._contribs[c] = scale * sum(dense[k[4:]][0] for k in cols)
            self._mark_computed()
            return self
        sxy = np.asarray(stress["sxy"], dtype=np.float64)
        both = cycle_integrals(t, np.column_stack([sxy * cs, sxy * sn]), edges)
        self._e1, self._e2 = scale * both[:, 0], scale * both[:, 1]
        for c, cols in CYCLE_CONTRIBUTIONS.items():
            if all(k in stress for k in cols):
                f = np.asarray(stress[cols[0]], dtype=np.float64)
                for k in cols[1:]:
                    f = f + np.asarray(stress[k], dtype=np.float64)
                self._contribs[c] = scale * cycle_integrals(t, f * cs, edges)
            else:
                self._contribs[c] = None
        self._mark_computed()
        return self

    @computed_property
    def n(self) -> np.ndarray:
        """Cycle numbers (1-based, int64)."""
        return self._n

    @computed_property
    def n_cycles(self) -> int:
        """Number of whole cycles."""
        return int(self._n.size)

    @computed_property
    def gamma_tot(self) -> np.ndarray:
        """Accumulated strain 4 g0 n at the end of each cycle."""
        return 4.0 * self.strain_amplitude * self._n

    @computed_property
    def eta_prime(self) -> np.ndarray:
        """eta' of each cycle (relative)."""
        return self._e1

    @computed_property
    def eta_double_prime(self) -> np.ndarray:
        """eta'' of each cycle (relative)."""
        return self._e2

    @computed_property
    def eta_star(self) -> np.ndarray:
        """|eta*| of each cycle (relative)."""
        return np.hypot(self._e1, self._e2)

    @computed_property
    def eta_prime_contributions(self) -> dict[str, np.ndarray | None]:
        """Contribution -> eta'_c per cycle (None when the log lacks its columns)."""
        return dict(self._contribs)
