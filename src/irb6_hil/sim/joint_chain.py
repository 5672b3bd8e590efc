"""The paper's whole chain in simulation: Cartesian loop -> inverse Jacobian -> motor setpoints ->
motor servos -> encoders -> forward kinematics -> force sensor.

Offers the same small interface as :class:`irb6_hil.sim.cartesian_plant.CartesianPlant`, so the
experiment runner drives either. What the controller sees is what the daemon would see: the force
measured in the sensor frame (lag, noise, counts) and turned into the base frame with the rotation
from forward kinematics of the *encoder* readings, not of the true joints.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.robot.config import RobotConfig
from irb6_hil.robot.position_loop import PositionLoop, PositionLoopResult
from irb6_hil.sim.config import PlantConfig
from irb6_hil.sim.joint_plant import JointPlant
from irb6_hil.sim.sensor_model import SensorModel

FloatArray = npt.NDArray[np.float64]


class JointChainPlant:
    """The IRb 6 in joint space behind the world-coordinate position loop."""

    def __init__(
        self, robot: RobotConfig, config: PlantConfig, dt_s: float, start_position_m: FloatArray
    ) -> None:
        self.dt_s = dt_s
        self.plant = JointPlant(robot, config, dt_s, np.asarray(start_position_m, dtype=float))
        self.environment = self.plant.environment
        self.loop = PositionLoop(robot)
        self.sensor = SensorModel(config.sensor, dt_s, np.random.default_rng(config.seed))
        self._measured_joints = np.zeros(5)
        self._sensor_position = np.zeros(3)
        self._sensor_rotation = np.zeros((3, 3))
        self._update_measured_joints()
        self.last_loop: PositionLoopResult = self.loop.result

    def _update_measured_joints(self) -> None:
        self.loop.motor_map.counts_to_joints_into(
            self.plant.encoder_counts(), self._measured_joints
        )

    @property
    def time_s(self) -> float:
        """Simulated time (s)."""
        return self.plant.time_s

    @property
    def position(self) -> FloatArray:
        """True tool position (m)."""
        return self.plant.tool_position_m

    @property
    def velocity(self) -> FloatArray:
        """True tool velocity (m/s)."""
        return self.plant.tool_velocity_m_per_s

    def true_force(self) -> FloatArray:
        """Force the tool exerts on the environment, base frame (N)."""
        return self.plant.contact_force_base()

    def measure_force(self, true_force: FloatArray) -> FloatArray:
        """The force sensor in its own frame, expressed in the base frame via FK of the encoders.

        ``true_force`` is this cycle's :meth:`true_force` (base frame).
        """
        in_sensor = self.plant.sensor_rotation.T @ true_force
        measured = self.sensor.measure(in_sensor)
        self.loop.kinematics.sensor_pose_into(
            self._measured_joints, self._sensor_position, self._sensor_rotation
        )
        result: FloatArray = self._sensor_rotation @ measured
        return result

    def step(self, xc: FloatArray, xc_dot: FloatArray) -> None:
        """Position loop on the measured joints, motor setpoints to the plant, one period."""
        self.last_loop = self.loop.update(self._measured_joints, xc, xc_dot)
        self.plant.step(self.last_loop.motor_velocity_rad_s)
        self._update_measured_joints()
