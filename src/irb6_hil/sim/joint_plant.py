"""The simulator in joint space: five motor velocity servos, encoders, the IRb 6 and the contact.

Each period, every motor follows its velocity setpoint through the identified servo model
(transport delay, first-order lag, velocity and acceleration saturation:
:class:`irb6_hil.sim.servo.LagServo` vectorised over the five motors, tau and delay from
``plant.servo``, the saturations from the robot's motor limits). Motor angles integrate exactly;
the joints follow through the inverse motor map (ball screws, gears, wrist coupling) and the tool
through forward kinematics. Contact and friction come from
:class:`irb6_hil.sim.environment.Environment` at the tool tip. Encoders quantise the motor angles to
whole counts.

With ``plant.servo.model == "ideal"`` each motor runs at its (clipped) setpoint for the whole
period, with no delay or lag.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.errors import ConfigError
from irb6_hil.robot.config import RobotConfig
from irb6_hil.robot.kinematics import Kinematics
from irb6_hil.robot.limits import JointLimits
from irb6_hil.robot.motors import MotorMap
from irb6_hil.sim.config import PlantConfig
from irb6_hil.sim.environment import Environment
from irb6_hil.sim.servo import LagServo

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class _IdealVelocityServo:
    """Each motor runs at its setpoint, clipped to the motor speed limit, with no delay or lag."""

    def __init__(self, dt_s: float, initial_position: FloatArray, max_velocity: FloatArray) -> None:
        self.dt_s = dt_s
        self.position = np.array(initial_position, dtype=np.float64)
        self.velocity = np.zeros_like(self.position)
        self._vmax = max_velocity

    def step(self, velocity_command: FloatArray) -> None:
        self.velocity = np.clip(velocity_command, -self._vmax, self._vmax)
        self.position += self.velocity * self.dt_s


class JointPlant:
    """The IRb 6 driven by motor velocity setpoints, with a contact environment at the tool tip."""

    def __init__(
        self,
        robot: RobotConfig,
        plant: PlantConfig,
        dt_s: float,
        initial_tool_position_m: FloatArray | None = None,
    ) -> None:
        self.dt_s = dt_s
        self.time_s = 0.0
        self.kinematics = Kinematics(robot)
        self.motor_map = MotorMap(robot)
        self.environment = Environment(plant.environment)  # move .offset_m to inject faults
        q0 = self._initial_joints(robot, initial_tool_position_m)
        m0 = self.motor_map.joints_to_motors(q0)
        vmax = np.array(robot.motors.velocity_max_rad_s, dtype=np.float64)
        amax = np.array(robot.motors.acceleration_max_rad_s2, dtype=np.float64)
        self._servo: LagServo | _IdealVelocityServo
        if plant.servo.model == "ideal":
            self._servo = _IdealVelocityServo(dt_s, m0, vmax)
        else:
            self._servo = LagServo(plant.servo, dt_s, m0, max_velocity=vmax, max_acceleration=amax)
        self._q = np.zeros(5)
        self._qdot = np.zeros(5)
        self._task = np.zeros(5)
        self._jac = self.kinematics.new_jacobian_buffer()
        self._tool_velocity = np.zeros(3)
        self._sensor_position = np.zeros(3)
        self._sensor_rotation = np.zeros((3, 3))
        self._update_state()

    def _initial_joints(self, robot: RobotConfig, tool_position: FloatArray | None) -> FloatArray:
        if tool_position is None:
            return np.radians(np.array(robot.reference_pose_deg, dtype=np.float64))
        position = np.asarray(tool_position, dtype=np.float64)
        pitch = math.radians(robot.position_loop.hand_pitch_deg)
        roll = math.radians(robot.position_loop.roll_deg)
        q0 = self.kinematics.inverse(np.array([*position, pitch, roll]))
        limits = JointLimits(robot)
        if not (np.isfinite(q0).all() and limits.within_limits(q0)):
            raise ConfigError(
                f"joint plant: tool position {position.tolist()} m with the tool pointing down is"
                " outside the IRb 6's reach or joint ranges"
            )
        return q0

    def _update_state(self) -> None:
        motors = self._servo
        self.motor_map.motors_to_joints_into(motors.position, self._q)
        self.motor_map.motor_to_joint_velocity_into(self._q, motors.velocity, self._qdot)
        self.kinematics.evaluate_into(self._q, self._task, self._jac)
        np.matmul(self._jac[:3], self._qdot, out=self._tool_velocity)
        self.kinematics.sensor_pose_into(self._q, self._sensor_position, self._sensor_rotation)

    def step(self, motor_velocity_setpoints_rad_s: FloatArray) -> None:
        """Advance one period with these motor velocity setpoints (5,), rad/s."""
        self._servo.step(np.asarray(motor_velocity_setpoints_rad_s, dtype=np.float64))
        self.time_s += self.dt_s
        self._update_state()

    @property
    def motor_position_rad(self) -> FloatArray:
        """True motor angles (5,), rad; 0 at the reference pose."""
        return self._servo.position.copy()

    @property
    def motor_velocity_rad_s(self) -> FloatArray:
        """True motor velocities (5,), rad/s."""
        return np.array(self._servo.velocity, dtype=np.float64)

    def encoder_counts(self) -> IntArray:
        """The motor encoders (5,): motor angles rounded to whole counts."""
        return self.motor_map.motors_to_counts(self._servo.position)

    @property
    def joint_position_rad(self) -> FloatArray:
        """True joint angles (5,): (q1, phi2, phi3, phi4, q5)."""
        return self._q.copy()

    @property
    def joint_velocity_rad_s(self) -> FloatArray:
        """True joint velocities (5,)."""
        return self._qdot.copy()

    @property
    def tool_position_m(self) -> FloatArray:
        """True tool tip position (3,) in the base frame."""
        return self._task[:3].copy()

    @property
    def tool_velocity_m_per_s(self) -> FloatArray:
        """True tool tip velocity (3,) in the base frame."""
        return self._tool_velocity.copy()

    @property
    def sensor_rotation(self) -> FloatArray:
        """True ``R_base_sensor`` (3, 3)."""
        return self._sensor_rotation.copy()

    def contact_force_base(self) -> FloatArray:
        """Force (3,) the tool exerts on the environment, base frame (N)."""
        return self.environment.force(self._task[:3], self._tool_velocity)

    def contact_wrench_base(self) -> FloatArray:
        """(Fx, Fy, Fz, Mx, My, Mz) the tool exerts on the environment, base frame.

        The moment is about the force sensor's reference point (its centre): the force acts at the
        tool tip, so M = (p_tip - p_sensor) x F.
        """
        force = self.contact_force_base()
        moment = np.cross(self._task[:3] - self._sensor_position, force)
        return np.concatenate((force, moment))

    def contact_wrench_sensor(self) -> FloatArray:
        """:meth:`contact_wrench_base` expressed in the sensor frame (R_base_sensor^T applied)."""
        wrench = self.contact_wrench_base()
        rot_t = self._sensor_rotation.T
        return np.concatenate((rot_t @ wrench[:3], rot_t @ wrench[3:]))
