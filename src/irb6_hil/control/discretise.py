"""Exact (zero-order hold) discretisation of the small linear systems the controller runs."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

FloatArray = npt.NDArray[np.float64]


def zoh(a: FloatArray, b: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """Return (Ad, Bd) of x' = A x + B u with u held over ``dt_s``, via one matrix exponential."""
    n, m = a.shape[0], b.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    exp_block = expm(block * dt_s)
    return exp_block[:n, :n].copy(), exp_block[:n, n:].copy()


def impedance_matrices(
    mass: float, damping: float, stiffness: float
) -> tuple[FloatArray, FloatArray]:
    """Continuous (A, B) of eq (3) for one axis; state [d, d'], inputs [E, xR - xP]."""
    a = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
    b = np.array([[0.0, 0.0], [1.0 / mass, stiffness / mass]])
    return a, b


def reference_model_matrix(zeta: float, omega: float) -> FloatArray:
    """Continuous A of eq (11): em'' + 2 zeta omega em' + omega^2 em = 0; state [em, em']."""
    return np.array([[0.0, 1.0], [-(omega**2), -2.0 * zeta * omega]])
