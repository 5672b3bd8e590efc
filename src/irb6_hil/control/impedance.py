"""The impedance filter of eq (3), discretised exactly (zero-order hold), for x, y, z at once.

State d = xC - xP (the commanded position relative to the path) and its rate; inputs the force
error E and u = xR - xP. See controller.py for why the filter runs relative to the path.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ImpedanceConfig
from irb6_hil.control.discretise import impedance_matrices, zoh

FloatArray = npt.NDArray[np.float64]


class ImpedanceFilter:
    """M d'' + B d' + K (d - u) = E per axis; ``step`` runs every cycle."""

    def __init__(self, config: ImpedanceConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.state = np.zeros((2, 3))  # rows: d, d'
        self._coefficients: dict[int, FloatArray] = {}
        self._active = self._for_periods(1)

    def _for_periods(self, periods: int) -> FloatArray:
        """(4, 2, 3) coefficients multiplying d, d', E, u for a step of ``periods`` periods."""
        cached = self._coefficients.get(periods)
        if cached is None:
            cached = np.zeros((4, 2, 3))
            for axis in range(3):
                a, b = impedance_matrices(
                    self.config.mass_n_s2_per_m[axis],
                    self.config.damping_n_s_per_m[axis],
                    self.config.stiffness_n_per_m[axis],
                )
                ad, bd = zoh(a, b, periods * self.dt_s)
                cached[0, :, axis] = ad[:, 0]
                cached[1, :, axis] = ad[:, 1]
                cached[2, :, axis] = bd[:, 0]
                cached[3, :, axis] = bd[:, 1]
            self._coefficients[periods] = cached
        return cached

    def select_step(self, periods: int) -> None:
        """Use the exact discretisation for ``periods`` nominal periods (after skipped slots)."""
        self._active = self._for_periods(periods)

    def reset(self) -> None:
        """Back to rest on the path."""
        self.state[:] = 0.0

    def step(self, force_error: FloatArray, u: FloatArray) -> FloatArray:
        """Advance one step; returns the new state rows (d, d'). Per cycle."""
        c = self._active
        state = self.state
        # In place: callers hold views of the rows.
        state[:] = c[0] * state[0] + c[1] * state[1] + c[2] * force_error + c[3] * u
        return state
