"""The safety layer's inputs of one cycle: what the data path measured and commanded, the force
sensor's health (a stuck channel) and the encoders' (a jump no motor can make)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from irb6_hil.control.controller import ControlOutput
from irb6_hil.drivers.base import ForceSample, MotorState, SensorStatus
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.cycle_data import LoopError, Pose
from irb6_hil.runtime.cycle_task import TaskSession
from irb6_hil.safety import SafetyContext
from irb6_hil.sensing.health import EncoderJumpDetector, StuckChannelDetector
from irb6_hil.task.runner import FORCE_PHASES, Phase

# Sensor status bits of a channel at its limit: the safety pipeline trips on them, the task's
# metrics count them as saturated.
SATURATION_STATUS = int(SensorStatus.SATURATED | SensorStatus.OUT_OF_RANGE)


class SafetyInputs:
    """Fills the safety context every cycle (real-time: copies and a few comparisons)."""

    def __init__(
        self,
        ctx: SafetyContext,
        loop_error: LoopError,
        stuck_sensor_cycles: int,
        motor_velocity_max_rad_s: Sequence[float],
    ) -> None:
        self._ctx = ctx
        self._loop_error = loop_error
        self.stuck = StuckChannelDetector(stuck_sensor_cycles)
        self._encoders = EncoderJumpDetector(motor_velocity_max_rad_s)

    def check_encoders(self, motor_position_rad: np.ndarray, dt: float) -> None:
        """An encoder that jumped faster than its motor can turn becomes the loop's error (the
        first error stays until it is cleared)."""
        if not self._encoders.update(motor_position_rad, dt) and not self._loop_error.message:
            axis = self._encoders.jump_axis + 1
            self._loop_error.message = f"axis {axis}: encoder jumped faster than the motor can turn"

    def fill(  # noqa: PLR0917 (one cycle's values, positional on the hot path)
        self,
        slot: SlotInfo,
        sample: ForceSample,
        motors: MotorState,
        pose: Pose,
        force_n: np.ndarray,
        control: ControlOutput,
        task: TaskSession,
    ) -> None:
        """This cycle's measurements, sensor and driver health, timing and task phase."""
        ctx = self._ctx
        sensor_ok = sample.ok and self.stuck.update(sample.raw, sample.fresh)
        if not sample.ok:
            ctx.sensor_reason = sample.reason
        elif not sensor_ok:
            ctx.sensor_reason = f"force channel {self.stuck.stuck_channel} is stuck"
        else:
            ctx.sensor_reason = ""
        ctx.measured_position[:] = pose.tool_m
        ctx.force[:] = force_n
        ctx.joint_positions[:] = pose.joints_rad
        # f, kp, kd per axis: the trip watches f only, the bound_held warning all nine.
        ctx.adapt_at_bound[:3] = control.f_at_bound
        ctx.adapt_at_bound[3:6] = control.kp_at_bound
        ctx.adapt_at_bound[6:9] = control.kd_at_bound
        ctx.dt = slot.period_s
        ctx.sensor_fresh = sample.fresh
        ctx.sensor_ok = sensor_ok
        ctx.sensor_status = int(sample.status)
        loop_error = self._loop_error.message
        ctx.driver_fault = bool(motors.fault) or bool(loop_error)
        ctx.driver_reason = motors.reason or loop_error
        ctx.overrun = slot.overrun
        ctx.skipped = slot.skipped
        phase = task.runner.phase
        ctx.in_contact = bool(control.contact[2])
        ctx.force_phase = task.active and phase in FORCE_PHASES and phase is not Phase.APPROACH
