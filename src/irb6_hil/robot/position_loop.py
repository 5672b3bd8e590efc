"""The world-coordinate position loop (paper section 4): tool position command -> motor velocities.

Each cycle, from the measured joints ``q``:

    x, J      = forward kinematics and task Jacobian at q        (x: tool tip, pitch, roll)
    v         = [x'C + Kx (xC - x);  Ko (pitch_d - pitch);  Ko (roll_d - roll)]
    qdot      = damped least-squares inverse of J applied to v
    mdot      = dm/dq (q) qdot                         (gears, ball screws, wrist coupling)
    qdot, mdot scaled together by the joint position/velocity and motor velocity limits

The desired hand orientation is held (tool pointing down by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from irb6_hil.errors import ControlInputError
from irb6_hil.robot.config import RobotConfig
from irb6_hil.robot.kinematics import Kinematics
from irb6_hil.robot.limits import JointLimits, LimitOutcome
from irb6_hil.robot.motors import MotorMap

FloatArray = npt.NDArray[np.float64]


def _zeros(n: int) -> FloatArray:
    return np.zeros(n)


@dataclass(slots=True)
class PositionLoopResult:
    """One cycle's output. The loop reuses this object and its arrays: copy what you keep."""

    motor_velocity_rad_s: FloatArray = field(default_factory=lambda: _zeros(5))
    joint_velocity_rad_s: FloatArray = field(default_factory=lambda: _zeros(5))
    tool_position_m: FloatArray = field(default_factory=lambda: _zeros(3))  # FK of the measured q
    limit: str | None = None  # which limit scaled the command (limits.JOINT_POSITION, ...) or None
    limit_axis: int = -1  # zero-based axis of that limit, -1 for none
    scale: float = 1.0  # factor the limits applied to the whole velocity vector
    manipulability: float = 0.0  # |det J| in m^2
    damping_squared: float = 0.0  # lambda^2 the damped inverse used


class PositionLoop:
    """Cartesian position loop with a damped inverse Jacobian, resolved at construction."""

    def __init__(self, robot: RobotConfig) -> None:
        self.kinematics = Kinematics(robot)
        self.motor_map = MotorMap(robot)
        self.limits = JointLimits(robot)
        loop = robot.position_loop
        self.position_gain = loop.position_gain_per_s
        self.orientation_gain = loop.orientation_gain_per_s
        self.hand_pitch_rad = math.radians(loop.hand_pitch_deg)
        self.roll_rad = math.radians(loop.roll_deg)
        self._task = np.zeros(5)
        self._v = np.zeros(5)
        self._jac = self.kinematics.new_jacobian_buffer()
        self._motor_jac = self.motor_map.new_jacobian_buffer()
        self._outcome = LimitOutcome()
        self.result = PositionLoopResult()

    def set_orientation(self, hand_pitch_rad: float, roll_rad: float) -> None:
        """Change the held hand orientation (task pitch and roll, see ``kinematics``)."""
        self.hand_pitch_rad = float(hand_pitch_rad)
        self.roll_rad = float(roll_rad)

    def update(
        self,
        joint_position_rad: FloatArray,
        position_cmd_m: FloatArray,
        velocity_cmd_m_per_s: FloatArray,
    ) -> PositionLoopResult:
        """Per cycle, real-time: motor velocity setpoints for the commanded tool position.

        ``joint_position_rad`` (5,) measured joints, ``position_cmd_m`` xC (3,) and
        ``velocity_cmd_m_per_s`` x'C (3,) in the base frame. Raises ControlInputError on a
        non-finite input. Returns the loop's reused result object.
        """
        q = joint_position_rad
        xc0, xc1, xc2 = position_cmd_m.tolist()
        vc0, vc1, vc2 = velocity_cmd_m_per_s.tolist()
        if not math.isfinite(sum(q.tolist()) + xc0 + xc1 + xc2 + vc0 + vc1 + vc2):
            raise ControlInputError("position loop: non-finite joint position or command")
        res, task, v, jac = self.result, self._task, self._v, self._jac
        w = self.kinematics.evaluate_into(q, task, jac)
        kx, ko = self.position_gain, self.orientation_gain
        x0, x1, x2, pitch, roll = task.tolist()
        v[0] = vc0 + kx * (xc0 - x0)
        v[1] = vc1 + kx * (xc1 - x1)
        v[2] = vc2 + kx * (xc2 - x2)
        v[3] = ko * (self.hand_pitch_rad - pitch)
        v[4] = ko * (self.roll_rad - roll)
        qdot, mdot = res.joint_velocity_rad_s, res.motor_velocity_rad_s
        res.damping_squared = self.kinematics.inverse_solver.solve_into(jac, v, w, qdot)
        self.motor_map.jacobian_into(q, self._motor_jac)
        np.matmul(self._motor_jac, qdot, out=mdot)
        outcome = self._outcome
        self.limits.apply_into(q, qdot, mdot, outcome)
        res.tool_position_m[:] = task[:3]
        res.limit, res.limit_axis, res.scale = outcome.limit, outcome.axis, outcome.scale
        res.manipulability = w
        return res
