"""The reference model of eq (11), excited only by its initial condition at impact."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ReferenceModelConfig
from irb6_hil.control.discretise import reference_model_matrix, zoh

FloatArray = npt.NDArray[np.float64]


class ReferenceModel:
    """em'' + 2 zeta omega em' + omega^2 em = 0 per axis, exact discretisation."""

    def __init__(self, config: ReferenceModelConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.state = np.zeros((2, 3))  # rows: em, em'
        self._matrices: dict[int, FloatArray] = {}
        self._active = self._for_periods(1)

    def _for_periods(self, periods: int) -> FloatArray:
        cached = self._matrices.get(periods)
        if cached is None:
            a = reference_model_matrix(self.config.zeta, self.config.omega_rad_per_s)
            cached, _ = zoh(a, np.zeros((2, 1)), periods * self.dt_s)
            # Column layout for broadcasting: (2 rows of the matrix, 2 columns, 1) over axes.
            cached = cached[:, :, None].copy()
            self._matrices[periods] = cached
        return cached

    def select_step(self, periods: int) -> None:
        """Use the discretisation for ``periods`` nominal periods."""
        self._active = self._for_periods(periods)

    def start(self, axes: npt.NDArray[np.bool_], initial_error: FloatArray) -> None:
        """em(0) = e(0), em'(0) = 0 on ``axes`` (at impact)."""
        self.state[0, axes] = initial_error[axes]
        self.state[1, axes] = 0.0

    def step(self) -> FloatArray:
        """Advance one step; returns rows (em, em'). Per cycle."""
        m = self._active
        state = self.state
        state[:] = m[:, 0] * state[0] + m[:, 1] * state[1]  # in place: callers hold row views
        return state
