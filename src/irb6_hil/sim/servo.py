"""The identified velocity servo of an old industrial robot: delay, first-order lag, saturation.

Per axis (vectorised over any number of axes): the commanded velocity waits ``delay_samples`` loop
periods, is clipped to the velocity limit, and the actual velocity follows it as a first-order lag
with time constant tau, its change per period clipped to the acceleration limit. Position is the
exact integral of that velocity over the period, so the model is exact at any step for the lag.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.sim.config import ServoConfig

FloatArray = npt.NDArray[np.float64]


class LagServo:
    """Velocity servo with transport delay, first-order lag and velocity/acceleration saturation."""

    def __init__(
        self,
        config: ServoConfig,
        dt_s: float,
        initial_position: FloatArray,
        max_velocity: FloatArray | float | None = None,
        max_acceleration: FloatArray | float | None = None,
    ) -> None:
        self.dt_s = dt_s
        n = initial_position.shape[0]
        self.position = np.array(initial_position, dtype=np.float64)
        self.velocity = np.zeros(n)
        vmax = config.max_velocity_m_per_s if max_velocity is None else max_velocity
        amax = config.max_acceleration_m_per_s2 if max_acceleration is None else max_acceleration
        self._vmax = np.broadcast_to(np.asarray(vmax, dtype=np.float64), (n,)).copy()
        self._dv_max = np.broadcast_to(np.asarray(amax, dtype=np.float64) * dt_s, (n,)).copy()
        # Exact discretisation of v' = (u - v) / tau over one period with u held constant.
        self._decay = math.exp(-dt_s / config.tau_s)
        self._tau = config.tau_s
        self._delay_line = np.zeros((config.delay_samples, n))
        self._delay_index = 0

    def step(self, velocity_command: FloatArray) -> None:
        """Advance one period with ``velocity_command`` as the newest command."""
        if self._delay_line.shape[0]:
            delayed = self._delay_line[self._delay_index].copy()
            self._delay_line[self._delay_index] = velocity_command
            self._delay_index = (self._delay_index + 1) % self._delay_line.shape[0]
        else:
            delayed = np.asarray(velocity_command, dtype=np.float64)
        target = np.clip(delayed, -self._vmax, self._vmax)
        v0 = self.velocity
        v1 = target + (v0 - target) * self._decay
        dv = v1 - v0
        limited = np.abs(dv) > self._dv_max
        if limited.any():
            # Acceleration-limited: constant acceleration over the period, trapezoid integral.
            v1 = np.where(limited, v0 + np.sign(dv) * self._dv_max, v1)
            lag_distance = target * self.dt_s + (v0 - target) * self._tau * (1.0 - self._decay)
            ramp_distance = 0.5 * (v0 + v1) * self.dt_s
            self.position += np.where(limited, ramp_distance, lag_distance)
        else:
            self.position += target * self.dt_s + (v0 - target) * self._tau * (1.0 - self._decay)
        self.velocity = v1


class IdealPositionServo:
    """Ideal position control: the commanded position is reached one sample later."""

    def __init__(self, dt_s: float, initial_position: FloatArray) -> None:
        self.dt_s = dt_s
        self.position = np.array(initial_position, dtype=np.float64)
        self.velocity = np.zeros_like(self.position)

    def step_to(self, position_command: FloatArray) -> None:
        """Advance one period: the position becomes the command given at the previous step."""
        new_position = np.array(position_command, dtype=np.float64)
        self.velocity = (new_position - self.position) / self.dt_s
        self.position = new_position
