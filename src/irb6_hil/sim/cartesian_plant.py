"""The Cartesian simulator: per-axis servo, the environment and the force sensor.

Each cycle the plant is read (true force from the tool's position and velocity, then the sensor
model), the controller computes xC, and ``step`` moves the tool for one period. Environment,
sensor and servo each run as one compiled kernel per cycle (irb6_hil.jit).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.sim.config import PlantConfig
from irb6_hil.sim.environment import Environment
from irb6_hil.sim.sensor_model import SensorModel
from irb6_hil.sim.servo import IdealPositionServo, LagServo

FloatArray = npt.NDArray[np.float64]


class CartesianPlant:
    """Tool position per Cartesian axis under ideal position control or the lag servo model."""

    def __init__(
        self,
        config: PlantConfig,
        dt_s: float,
        start_position_m: FloatArray,
        position_gain_per_s: float,
    ) -> None:
        self.config = config
        self.dt_s = dt_s
        self.time_s = 0.0
        self.environment = Environment(config.environment)
        self.sensor = SensorModel(config.sensor, dt_s, np.random.default_rng(config.seed))
        self._ideal = config.servo.model == "ideal"
        self._gain = position_gain_per_s  # Kx, robot.position_loop: the same loop as the robot's
        start = np.asarray(start_position_m, dtype=np.float64)
        self._lag = LagServo(config.servo, dt_s, start)
        self._position_servo = IdealPositionServo(dt_s, start)
        servo = self._position_servo if self._ideal else self._lag
        self._position, self._velocity = servo.position, servo.velocity  # updated in place
        self._true_force = np.zeros(3)
        self._measured = np.zeros(3)

    @property
    def position(self) -> FloatArray:
        """Tool position (m)."""
        return self._position

    @property
    def velocity(self) -> FloatArray:
        """Tool velocity (m/s)."""
        return self._velocity

    def true_force(self) -> FloatArray:
        """Force the tool exerts on the environment now (N); overwritten at the next call."""
        self.environment.force_into(self._position, self._velocity, self._true_force)
        return self._true_force

    def measure_force(self, true_force: FloatArray) -> FloatArray:
        """One sample of the force sensor (lag, noise, quantisation) of this cycle's true force;
        the array is overwritten at the next call."""
        self.sensor.measure_into(true_force, self._measured)
        return self._measured

    def step(self, xc: FloatArray, xc_dot: FloatArray) -> None:
        """Move the tool for one period towards the commanded position and velocity."""
        if self._ideal:
            self._position_servo.step_to(xc)
        else:
            self._lag.track(xc, xc_dot, self._gain)
        self.time_s += self.dt_s
