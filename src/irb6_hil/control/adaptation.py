"""The adaptation laws (12)-(15): f, kp and kd per axis, with trapezoid integrals and projection.

Stacked as rows so that one table serves all three parameters on all three axes: row 0 is f
(driven by q), row 1 kp (driven by q e), row 2 kd (driven by q e'). Each parameter is

    p = p(0) + g_int * integral(driver) + g_prop * driver

with f's gains carrying the sign of the f law (docs/f-law-sign.md). Projection: each integral is
held so that its term keeps the parameter inside its bounds, and the sum is clipped, so neither an
integral nor the parameter winds up while a bound is active. The per-cycle step is in
:mod:`irb6_hil.control.kernels`; this module builds its tables at construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import BoundsConfig
from irb6_hil.control.gains import AdaptiveGains

FloatArray = npt.NDArray[np.float64]

F, KP, KD = 0, 1, 2


@dataclass(frozen=True, slots=True)
class AdaptationTables:
    """(3 parameters, 3 axes) tables; f's base and bounds are re-centred on f(0) at each contact."""

    gain_int: FloatArray
    gain_prop: FloatArray
    base: FloatArray  # f(0) (here 0), kp(0), kd(0)
    lo: FloatArray
    hi: FloatArray


def adaptation_tables(gains: AdaptiveGains, bounds: BoundsConfig) -> AdaptationTables:
    """The gains and projection bounds of eqs (12)-(14); kp(0), kd(0) are 0 clipped to bounds."""
    sign = gains.f_sign
    kp0 = min(max(0.0, bounds.kp_min_m_per_n), bounds.kp_max_m_per_n)
    kd0 = min(max(0.0, bounds.kd_min_m_s_per_n), bounds.kd_max_m_s_per_n)
    ones = np.ones(3)
    return AdaptationTables(
        gain_int=np.vstack([sign * gains.a1, gains.b1, gains.c1]),
        gain_prop=np.vstack([sign * gains.a2, gains.b2, gains.c2]),
        base=np.outer([0.0, kp0, kd0], ones),
        lo=np.outer([-bounds.f_offset_m, bounds.kp_min_m_per_n, bounds.kd_min_m_s_per_n], ones),
        hi=np.outer([bounds.f_offset_m, bounds.kp_max_m_per_n, bounds.kd_max_m_s_per_n], ones),
    )
