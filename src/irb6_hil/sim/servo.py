"""The identified velocity servo of an old industrial robot: delay, first-order lag, saturation.

Per axis (vectorised over any number of axes): the commanded velocity waits ``delay_samples`` loop
periods, is clipped to the velocity limit, and the actual velocity follows it as a first-order lag
with time constant tau, its change per period clipped to the acceleration limit. Position is the
exact integral of that velocity over the period, so the model is exact at any step for the lag.
The step is a compiled kernel over the stacked state (irb6_hil.jit), for three or five axes.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.jit import njit
from irb6_hil.sim.config import ServoConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Rows of the servo state (column = axis): position, velocity and the per-axis constants.
POSITION, VELOCITY, VMAX, DV_MAX, DECAY, TAU = 0, 1, 2, 3, 4, 5
SERVO_ROWS = 6


@njit
def _lag_axis(servo: FloatArray, i: int, delayed: float, dt: float) -> None:
    """One period of axis ``i``: clip, first-order lag, acceleration limit, exact integral."""
    vmax, dv_max = servo[VMAX, i], servo[DV_MAX, i]
    decay, tau = servo[DECAY, i], servo[TAU, i]
    target = min(max(delayed, -vmax), vmax)
    v0 = servo[VELOCITY, i]
    v1 = target + (v0 - target) * decay
    dv = v1 - v0
    if abs(dv) > dv_max:
        # Acceleration-limited: constant acceleration over the period, trapezoid integral.
        v1 = v0 + np.sign(dv) * dv_max
        servo[POSITION, i] += 0.5 * (v0 + v1) * dt
    else:
        servo[POSITION, i] += target * dt + (v0 - target) * tau * (1.0 - decay)
    servo[VELOCITY, i] = v1


@njit
def lag_servo_step(
    servo: FloatArray, delay_line: FloatArray, cursor: IntArray, command: FloatArray, dt: float
) -> None:
    """One period of every axis with ``command`` as the newest velocity command."""
    slots = delay_line.shape[0]
    slot = cursor[0]
    for i in range(servo.shape[1]):
        if slots:
            delayed = delay_line[slot, i]
            delay_line[slot, i] = command[i]
        else:
            delayed = command[i]
        _lag_axis(servo, i, delayed, dt)
    if slots:
        cursor[0] = (slot + 1) % slots


@njit
def lag_servo_track(  # noqa: PLR0917 (a kernel: positional on the hot path)
    servo: FloatArray,
    delay_line: FloatArray,
    cursor: IntArray,
    command: FloatArray,
    xc: FloatArray,
    xc_dot: FloatArray,
    gain: float,
    dt: float,
) -> None:
    """The position loop xC' + gain (xC - x) into ``command``, then one period of the servo."""
    for i in range(servo.shape[1]):
        command[i] = xc_dot[i] + gain * (xc[i] - servo[POSITION, i])
    lag_servo_step(servo, delay_line, cursor, command, dt)


class LagServo:
    """Velocity servo with transport delay, first-order lag and velocity/acceleration saturation.

    ``position`` and ``velocity`` are views of the servo's state, updated in place every step.
    """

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
        vmax = config.max_velocity_m_per_s if max_velocity is None else max_velocity
        amax = config.max_acceleration_m_per_s2 if max_acceleration is None else max_acceleration
        self._servo = np.zeros((SERVO_ROWS, n))
        self._servo[POSITION] = initial_position
        self._servo[VMAX] = np.broadcast_to(np.asarray(vmax, dtype=np.float64), (n,))
        self._servo[DV_MAX] = np.broadcast_to(np.asarray(amax, dtype=np.float64) * dt_s, (n,))
        # Exact discretisation of v' = (u - v) / tau over one period with u held constant.
        self._servo[DECAY] = math.exp(-dt_s / config.tau_s)
        self._servo[TAU] = config.tau_s
        self.position = self._servo[POSITION]
        self.velocity = self._servo[VELOCITY]
        self._delay_line = np.zeros((config.delay_samples, n))
        self._cursor = np.zeros(1, dtype=np.int64)
        self._command = np.zeros(n)
        # Compile (or load) the kernels now, on copies: never on the first step.
        servo, line, cursor = self._servo.copy(), self._delay_line.copy(), self._cursor.copy()
        lag_servo_step(servo, line, cursor, self._command.copy(), dt_s)
        lag_servo_track(servo, line, cursor, self._command.copy(), servo[0], servo[1], 0.0, dt_s)

    def step(self, velocity_command: FloatArray) -> None:
        """Advance one period with ``velocity_command`` as the newest command."""
        self._command[:] = velocity_command
        lag_servo_step(self._servo, self._delay_line, self._cursor, self._command, self.dt_s)

    def track(self, xc: FloatArray, xc_dot: FloatArray, gain_per_s: float) -> None:
        """Advance one period under the position loop xC' + gain (xC - x) (per cycle)."""
        lag_servo_track(self._servo, self._delay_line, self._cursor, self._command, xc, xc_dot,
                        gain_per_s, self.dt_s)  # fmt: skip


class IdealPositionServo:
    """Ideal position control: the commanded position is reached one sample later."""

    def __init__(self, dt_s: float, initial_position: FloatArray) -> None:
        self.dt_s = dt_s
        self.position = np.array(initial_position, dtype=np.float64)
        self.velocity = np.zeros_like(self.position)

    def step_to(self, position_command: FloatArray) -> None:
        """Advance one period: the position becomes the command given at the previous step.

        ``position`` and ``velocity`` are updated in place.
        """
        np.subtract(position_command, self.position, out=self.velocity)
        self.velocity /= self.dt_s
        self.position[:] = position_command
