"""Joint position and velocity limits and motor velocity limits, applied by scaling.

A commanded joint velocity vector is scaled as a whole (its direction kept, so the tool keeps to its
path, only slower) by the smallest factor any limit demands:

- joint position: towards a limit an axis may move at most ``approach_gain x distance`` (an
  exponential approach that stops at the limit plus ``position_tolerance``; there, motion further
  out is scaled to 0);
- joint velocity: ``|qdot_i| <= velocity_max_i``;
- motor velocity: ``|(dm/dq qdot)_i| <= motor velocity_max_i``.

The limit that set the factor is reported with its axis. This is the robot model's own guard; the
safety pipeline still checks every command before a driver sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from irb6_hil.robot.config import RobotConfig

FloatArray = npt.NDArray[np.float64]

JOINT_POSITION: Final = "joint_position"
JOINT_VELOCITY: Final = "joint_velocity"
MOTOR_VELOCITY: Final = "motor_velocity"


@dataclass(slots=True)
class LimitOutcome:
    """What the limiter did in one cycle. ``limit`` is None when nothing was scaled."""

    scale: float = 1.0
    limit: str | None = None
    axis: int = -1  # zero-based axis index of the limit that acted, -1 for none


class JointLimits:
    """The IRb 6 limits, resolved once from config."""

    def __init__(self, robot: RobotConfig) -> None:
        joints, motors = robot.joints, robot.motors
        self.position_min = np.radians(np.array(joints.position_min_deg, dtype=float))
        self.position_max = np.radians(np.array(joints.position_max_deg, dtype=float))
        self.velocity_max = np.array(joints.velocity_max_rad_s, dtype=float)
        self.motor_velocity_max = np.array(motors.velocity_max_rad_s, dtype=float)
        self.approach_gain = joints.approach_gain_per_s
        self.tolerance = math.radians(joints.position_tolerance_deg)
        self._qmin = tuple(float(v) - self.tolerance for v in self.position_min)
        self._qmax = tuple(float(v) + self.tolerance for v in self.position_max)
        self._vmax = tuple(float(v) for v in self.velocity_max)
        self._mmax = tuple(float(v) for v in self.motor_velocity_max)

    def within_limits(self, q: FloatArray, margin_rad: float = 0.0) -> npt.NDArray[np.bool_]:
        """Vectorised: True where every joint of ``q`` (..., 5) is in its range (less a margin)."""
        q = np.asarray(q, dtype=float)
        inside = (q >= self.position_min + margin_rad) & (q <= self.position_max - margin_rad)
        result: npt.NDArray[np.bool_] = np.all(inside, axis=-1)
        return result

    def sample(self, rng: np.random.Generator, n: int, margin_rad: float = 0.0) -> FloatArray:
        """``n`` joint vectors drawn uniformly inside the ranges (less a margin), shape (n, 5)."""
        low, high = self.position_min + margin_rad, self.position_max - margin_rad
        result: FloatArray = rng.uniform(low, high, size=(n, 5))
        return result

    def apply_into(
        self, q: FloatArray, qdot: FloatArray, mdot: FloatArray, outcome: LimitOutcome
    ) -> None:
        """Per cycle, real-time: scale ``qdot`` and ``mdot`` (5,) in place and fill ``outcome``.

        ``mdot`` must already be the motor velocity of ``qdot`` (the map is linear in the velocity,
        so one factor scales both).
        """
        scale, limit, axis = 1.0, None, -1
        gain = self.approach_gain
        qs, vs, ms = q.tolist(), qdot.tolist(), mdot.tolist()
        for i in range(5):
            v = vs[i]
            if v != 0.0:
                room = self._qmax[i] - qs[i] if v > 0.0 else qs[i] - self._qmin[i]
                ratio = max(0.0, gain * room) / abs(v)
                if ratio < scale:
                    scale, limit, axis = ratio, JOINT_POSITION, i
                ratio = self._vmax[i] / abs(v)
                if ratio < scale:
                    scale, limit, axis = ratio, JOINT_VELOCITY, i
            m = abs(ms[i])
            if m != 0.0:
                ratio = self._mmax[i] / m
                if ratio < scale:
                    scale, limit, axis = ratio, MOTOR_VELOCITY, i
        if limit is not None:
            qdot *= scale
            mdot *= scale
        outcome.scale, outcome.limit, outcome.axis = scale, limit, axis
