"""The adaptation laws (12)-(15): f, kp and kd per axis, with trapezoid integrals and projection.

Stacked as rows so that one array operation serves all three parameters on all three axes:
row 0 is f (driven by q), row 1 kp (driven by q e), row 2 kd (driven by q e'). Each parameter is

    p = p(0) + g_int * integral(driver) + g_prop * driver

with f's gains carrying the sign of the f law (docs/f-law-sign.md). Projection: each integral is
held so that its term keeps the parameter inside its bounds, and the sum is clipped, so neither an
integral nor the parameter winds up while a bound is active.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import BoundsConfig
from irb6_hil.control.gains import AdaptiveGains

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

F, KP, KD = 0, 1, 2


class Adaptation:
    """Adaptive parameters of the three axes. ``step`` runs every cycle while adapting."""

    def __init__(self, gains: AdaptiveGains, bounds: BoundsConfig) -> None:
        sign = gains.f_sign
        self.gain_int = np.vstack([sign * gains.a1, gains.b1, gains.c1])
        self.gain_prop = np.vstack([sign * gains.a2, gains.b2, gains.c2])
        self._f_offset = bounds.f_offset_m
        kp0 = min(max(0.0, bounds.kp_min_m_per_n), bounds.kp_max_m_per_n)
        kd0 = min(max(0.0, bounds.kd_min_m_s_per_n), bounds.kd_max_m_s_per_n)
        self.base = np.vstack([np.zeros(3), np.full(3, kp0), np.full(3, kd0)])
        self.lo = np.vstack(
            [-np.full(3, bounds.f_offset_m), np.full(3, bounds.kp_min_m_per_n),
             np.full(3, bounds.kd_min_m_s_per_n)]
        )  # fmt: skip
        self.hi = np.vstack(
            [np.full(3, bounds.f_offset_m), np.full(3, bounds.kp_max_m_per_n),
             np.full(3, bounds.kd_max_m_s_per_n)]
        )  # fmt: skip
        self.int_lo = np.zeros((3, 3))
        self.int_hi = np.zeros((3, 3))
        self.integrals = np.zeros((3, 3))
        self.previous = np.zeros((3, 3))  # last driver values, for the trapezoid rule
        self.params = self.base.copy()  # rows: f, kp, kd
        # Rows: 1, e, e'. The controller writes the error rows in place every cycle; q times this
        # gives the drivers q, q e, q e' in one multiplication.
        self.signals = np.ones((3, 3))
        self.at_bound = np.zeros(3, dtype=bool)  # any parameter of the axis held at a bound
        self.f_at_bound = np.zeros(3, dtype=bool)  # f itself held at a bound
        self._update_integral_bounds()

    def _update_integral_bounds(self) -> None:
        with np.errstate(divide="ignore", invalid="ignore"):
            low = (self.lo - self.base) / self.gain_int
            high = (self.hi - self.base) / self.gain_int
        usable = self.gain_int != 0.0
        self.int_lo = np.where(usable, np.minimum(low, high), 0.0)
        self.int_hi = np.where(usable, np.maximum(low, high), 0.0)

    def engage(self, axes: BoolArray, f0: FloatArray) -> None:
        """Start adapting on ``axes`` from f(0) = ``f0``, kp(0), kd(0), zero integrals."""
        self.base[F, axes] = f0[axes]
        self.lo[F, axes] = f0[axes] - self._f_offset
        self.hi[F, axes] = f0[axes] + self._f_offset
        self._update_integral_bounds()
        self.integrals[:, axes] = 0.0
        self.previous[:, axes] = 0.0
        self.params[:, axes] = self.base[:, axes]

    def step(self, q: FloatArray, active: BoolArray, dt_s: float) -> None:
        """One cycle of eqs (12)-(14) on the ``active`` axes; the others hold their values."""
        drivers = q * self.signals
        integrals = self.integrals + (0.5 * dt_s) * (drivers + self.previous)
        np.minimum(integrals, self.int_hi, out=integrals)
        np.maximum(integrals, self.int_lo, out=integrals)
        raw = self.base + self.gain_int * integrals + self.gain_prop * drivers
        clamped = np.minimum(raw, self.hi)
        np.maximum(clamped, self.lo, out=clamped)
        np.copyto(self.integrals, integrals, where=active)
        np.copyto(self.previous, drivers, where=active)
        np.copyto(self.params, clamped, where=active)
        held = raw != clamped
        np.logical_and(held.any(axis=0), active, out=self.at_bound)
        np.logical_and(held[F], active, out=self.f_at_bound)
