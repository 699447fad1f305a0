"""Steady-state monitor: the per-cycle rheology as the run goes, and ``until_steady``.

OS: every stress sample adds its trapezoid piece to the current cycle's integrals
``int Sxy cos(wt) dt`` and ``int Sxy sin(wt) dt`` (samples fall on the cycle boundaries),
so at each cycle end eta' and eta'' of that cycle are known, as ``rheodem analyze``
computes them. The run is steady when :func:`~rheodem.analysis.rheology.oscillatory_plateaus`
finds no drift of eta' nor eta'' over the trailing ``window`` cycles **and** the slow-drift
test (:func:`rheodem.analysis.drift.slow_drift`: the last window against the window ending
at about n/2) finds none either, so a relaxation much slower than the window is not taken
for a plateau; the verdict (drift per cycle, its error, the implied lower bound on the
relaxation time) is kept in :attr:`SteadyStateMonitor.verdict` for run.json.

SS: eta_r = Sxy / gamma_dot of every sample; steady when
:func:`~rheodem.analysis.statistics.plateau` finds no drift over the trailing ``window``
units of strain and the slow-drift test none against the window ending at half the strain
(tested at every unit of strain).

The monitor's arrays go into the checkpoint, so a resumed run takes the same decision.
"""

from __future__ import annotations

import math

import numpy as np

from rheodem.analysis.drift import slow_drift
from rheodem.integrators.samples import D_COS, D_SIN, N_HEAD
from rheodem.protocol.schedule import Schedule


def shear_stress(rows: np.ndarray) -> np.ndarray:
    """Symmetrised total Sxy of sample rows (the ``sxy`` column of stress.csv)."""
    tens = rows[:, N_HEAD:N_HEAD + 54].reshape(-1, 6, 3, 3).sum(axis=1)
    return 0.5 * (tens[:, 0, 1] + tens[:, 1, 0])


class SteadyStateMonitor:
    """Per-cycle eta', eta'' (OS) or the eta_r series (SS), and the steady-state test.

    Args:
        schedule: the run's schedule (cycle length, sample spacing).
        strain_amplitude, angular_frequency: gamma0, omega (OS; ignored in SS).
        window: trailing cycles (OS) or units of strain (SS) of the drift test.
    """

    def __init__(self, schedule: Schedule, strain_amplitude: float | None, angular_frequency: float | None,
                 window: int, floor: float = 1.0):
        self.schedule = schedule
        self.floor = float(floor)
        #: The slow-drift verdict of the last test (:meth:`rheodem.analysis.drift.SlowDrift.as_dict`
        #: for eta' in OS, eta_r in SS), or None before the first test.
        self.verdict: dict | None = None
        self.window = int(window)
        self.oscillatory = schedule.oscillatory
        self.g0 = float(strain_amplitude or 0.0)
        self.omega = float(angular_frequency or 0.0)
        self.eta1: list[float] = []
        self.eta2: list[float] = []
        self._acc = np.zeros(2)  # running integrals of the current cycle
        self._last = np.array([math.nan, math.nan])  # (t, sxy) of the previous sample
        #: The rows carry the dense output's integrals (set by the driver with the stress log's
        #: columns): the per-cycle values are their sums instead of the trapezoid on the rows.
        self.dense = False
        self.ss_strain: list[float] = []
        self.ss_eta: list[float] = []

    # ------------------------------------------------------------------ updates
    def add(self, rows: np.ndarray) -> None:
        """Take the stress samples of a chunk (in time order)."""
        if len(rows) == 0:
            return
        sxy = shear_stress(rows)
        if not self.oscillatory:
            self.ss_strain.extend(rows[:, 3].tolist())
            self.ss_eta.extend((sxy / rows[:, 4]).tolist())
            return
        T = self.schedule.unit_time
        scale = 2.0 / (T * self.g0 * self.omega)
        if self.dense:  # the rows' exact integrals over every step (dense output)
            ic = rows[:, D_COS:D_COS + 6].sum(axis=1)
            isn = rows[:, D_SIN:D_SIN + 6].sum(axis=1)
        for k, (t, s) in enumerate(zip(rows[:, 1], sxy)):
            if self.dense:
                self._acc[0] += ic[k]
                self._acc[1] += isn[k]
            else:  # the trapezoid from the previous row
                t0, s0 = self._last
                if math.isfinite(t0):
                    h = 0.5 * (t - t0)
                    self._acc[0] += h * (s0 * math.cos(self.omega * t0) + s * math.cos(self.omega * t))
                    self._acc[1] += h * (s0 * math.sin(self.omega * t0) + s * math.sin(self.omega * t))
                self._last[:] = (t, s)
            if t > 0.0 and Schedule.on_grid(t, T):
                self.eta1.append(scale * self._acc[0])
                self.eta2.append(scale * self._acc[1])
                self._acc[:] = 0.0

    # ------------------------------------------------------------------ test
    @property
    def units_done(self) -> float:
        """Whole cycles (OS) or the accumulated strain (SS) seen so far."""
        if self.oscillatory:
            return float(len(self.eta1))
        return self.ss_strain[-1] if self.ss_strain else 0.0

    def is_steady(self) -> bool:
        """The drift test of ``rheodem analyze`` over the trailing window."""
        if self.oscillatory:
            from rheodem.analysis.statistics import oscillatory_plateaus

            n = len(self.eta1)
            if n < self.window:
                return False
            gamma_tot = 4.0 * self.g0 * np.arange(1, n + 1)
            e1, e2 = np.array(self.eta1), np.array(self.eta2)
            p1, p2 = oscillatory_plateaus(e1, e2, gamma_tot, self.window)
            cyc = np.arange(1, n + 1, dtype=np.float64)
            d1 = slow_drift(e1, cyc, self.window, self.floor, level=0.975)
            d2 = slow_drift(e2, cyc, self.window, 0.0, level=0.975)
            self.verdict = {**d1.as_dict(), "unit": "cycle", "window_trend_steady": bool(p1.steady and p2.steady),
                            "eta2_steady": d2.steady}
            return bool(p1.steady and p2.steady and d1.steady and d2.steady)
        from rheodem.analysis.statistics import plateau

        if self.units_done < self.window * (1.0 - 1e-9):
            return False
        strain = np.array(self.ss_strain)
        eta = np.array(self.ss_eta)
        k = int(np.searchsorted(strain, strain[-1] - self.window, side="left"))
        trend = plateau(eta[k:], x=strain[k:], window=eta.size - k).steady
        d = slow_drift(eta, strain, self.window, self.floor)
        self.verdict = {**d.as_dict(), "unit": "strain", "window_trend_steady": bool(trend)}
        return bool(trend and d.steady)

    # ------------------------------------------------------------------ checkpoint
    def checkpoint(self) -> dict[str, np.ndarray]:
        return {"eta1": np.array(self.eta1), "eta2": np.array(self.eta2), "acc": self._acc.copy(),
                "last": self._last.copy(), "ss_strain": np.array(self.ss_strain), "ss_eta": np.array(self.ss_eta)}

    def restore(self, fields: dict[str, np.ndarray]) -> None:
        self.eta1 = [float(v) for v in fields["eta1"]]
        self.eta2 = [float(v) for v in fields["eta2"]]
        self._acc[:] = fields["acc"]
        self._last[:] = fields["last"]
        self.ss_strain = [float(v) for v in fields["ss_strain"]]
        self.ss_eta = [float(v) for v in fields["ss_eta"]]
