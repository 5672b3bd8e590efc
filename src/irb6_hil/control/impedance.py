"""The impedance filter of eq (3), discretised exactly (zero-order hold), for x, y, z at once.

State d = xC - xP (the commanded position relative to the path) and its rate; inputs the force
error E and u = xR - xP. See controller.py for why the filter runs relative to the path. The step
itself is :func:`irb6_hil.control.kernels.impedance_update`, the same code the controller runs.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ImpedanceConfig
from irb6_hil.control.discretise import impedance_matrices, zoh
from irb6_hil.control.kernels import impedance_update

FloatArray = npt.NDArray[np.float64]


def impedance_coefficients(config: ImpedanceConfig, step_s: float) -> FloatArray:
    """(8, 3) coefficients of one exact step of ``step_s``: row 2 k + r multiplies input k
    (d, d', E, u) into state r (d, d'), column = axis (the layout of kernels.IMPEDANCE)."""
    coefficients = np.zeros((4, 2, 3))
    for axis in range(3):
        a, b = impedance_matrices(
            config.mass_n_s2_per_m[axis],
            config.damping_n_s_per_m[axis],
            config.stiffness_n_per_m[axis],
        )
        ad, bd = zoh(a, b, step_s)
        coefficients[0, :, axis] = ad[:, 0]
        coefficients[1, :, axis] = ad[:, 1]
        coefficients[2, :, axis] = bd[:, 0]
        coefficients[3, :, axis] = bd[:, 1]
    return coefficients.reshape(8, 3)


class ImpedanceFilter:
    """M d'' + B d' + K (d - u) = E per axis on its own, at the nominal period; ``step`` per cycle.

    The controller runs the same step on its stacked state; this class serves analyses and tests.
    """

    def __init__(self, config: ImpedanceConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.state = np.zeros((2, 3))  # rows: d, d'
        self._coefficients = impedance_coefficients(config, dt_s)

    def reset(self) -> None:
        """Back to rest on the path."""
        self.state[:] = 0.0

    def step(self, force_error: FloatArray, u: FloatArray) -> FloatArray:
        """Advance one step; returns the state rows (d, d'), updated in place. Per cycle."""
        impedance_update(self._coefficients, self.state, force_error, u)
        return self.state
