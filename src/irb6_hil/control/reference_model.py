"""The reference model of eq (11), excited only by its initial condition at impact.

The controller steps it in :mod:`irb6_hil.control.kernels`; here is its exact discretisation.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ReferenceModelConfig
from irb6_hil.control.discretise import reference_model_matrix, zoh

FloatArray = npt.NDArray[np.float64]


def reference_step_matrix(config: ReferenceModelConfig, step_s: float) -> FloatArray:
    """(2, 2) matrix of one exact step of em'' + 2 zeta omega em' + omega^2 em = 0, state
    (em, em')."""
    a = reference_model_matrix(config.zeta, config.omega_rad_per_s)
    matrix, _ = zoh(a, np.zeros((2, 1)), step_s)
    return matrix
