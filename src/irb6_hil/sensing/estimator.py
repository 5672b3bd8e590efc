"""The estimate stage: the force sample in the sensor frame -> the wrench in the base frame.

The rotation comes from forward kinematics of the measured joints (the encoders), so the force the
controller sees is what the robot can know, not the simulator's truth.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.robot.kinematics import Kinematics

FloatArray = npt.NDArray[np.float64]


class WrenchEstimator:
    """Rotates a sensor-frame wrench into the base frame. ``update`` runs every cycle."""

    def __init__(self, kinematics: Kinematics) -> None:
        self._kinematics = kinematics
        self.sensor_position_m = np.zeros(3)
        self.rotation = np.eye(3)  # R_base_sensor of the last update
        self.force_n = np.zeros(3)  # base frame
        self.moment_n_m = np.zeros(3)  # base frame, about the sensor centre

    def update(self, wrench_sensor: FloatArray, joints_rad: FloatArray) -> FloatArray:
        """Express ``wrench_sensor`` (6,) in the base frame at ``joints_rad``; returns the force."""
        self._kinematics.sensor_pose_into(joints_rad, self.sensor_position_m, self.rotation)
        np.matmul(self.rotation, wrench_sensor[:3], out=self.force_n)
        np.matmul(self.rotation, wrench_sensor[3:], out=self.moment_n_m)
        return self.force_n
