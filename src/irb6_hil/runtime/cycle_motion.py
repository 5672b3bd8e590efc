"""The data path's control stage: what motion to command this cycle, before the safety layer.

While a task runs, its setpoint goes through the adaptive impedance controller; while the
supervisor recovers from a force trip, the recover motion moves the tool away from the contact;
otherwise the tool holds where it is. Either way the world-coordinate position loop turns xC, xC'
into joint and motor velocities, which land in the safety context for the limits and the
supervisor to judge; the same command before safety is kept for the log. During a stop ramp
:meth:`MotionStage.shape_stop` makes the ramp safe for contact work.
"""

from __future__ import annotations

import math

import numpy as np

from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.errors import ControlInputError, SafetyTrip
from irb6_hil.robot.position_loop import PositionLoop
from irb6_hil.runtime.cycle_data import Pose, RawCommand
from irb6_hil.runtime.cycle_task import TaskSession
from irb6_hil.safety import MotionCommand, SafetyContext, Supervisor, SupervisorState
from irb6_hil.safety.recovery import RecoveryMotion


def _finite3(values: np.ndarray) -> bool:
    """Cheap finiteness check of a three-element vector."""
    return all(map(math.isfinite, values.tolist()))


class MotionStage:
    """control: task and controller (or the recover motion) -> the command in ``ctx``."""

    def __init__(
        self,
        loop: PositionLoop,
        controller: AdaptiveImpedanceController,
        recovery: RecoveryMotion,
        supervisor: Supervisor,
        ctx: SafetyContext,
        *,
        position_gain_per_s: float,
    ) -> None:
        self._loop = loop
        self._controller = controller
        self._recovery = recovery
        self._supervisor = supervisor
        self._ctx = ctx
        self._kx = position_gain_per_s
        self.raw = RawCommand()  # the command before safety, for the log

    def update(
        self, task: TaskSession, pose: Pose, force: np.ndarray, dt: float, *, adapt: bool
    ) -> str:
        """This cycle's command into the safety context (real-time). Returns an error only the
        controller can see, or ""."""
        state = self._supervisor.state
        if not _finite3(force):
            # The safety pipeline trips on the non-finite force (its own reason, non_finite);
            # the controller is not asked to act on it.
            self._hold(pose)
            return ""
        if state is SupervisorState.RECOVERING:
            return self._recover(pose, force, dt)
        try:
            if state is SupervisorState.RUNNING and task.active:
                controller = self._controller
                setpoint = task.setpoint(dt, controller.out.engaged, controller.out.xc)
                out = controller.update(force, setpoint, dt, adapt=adapt)
                self._command_towards(pose, out.xc, out.xc_dot)
            else:
                self._hold(pose)
                self.raw.motor_rad_s[:] = 0.0
        except ControlInputError as err:
            # A non-finite measurement is also in the safety context, where the pipeline trips
            # on it with its own reason; this covers what only the controller can see.
            self._ctx.command.set_zero()
            return str(err)
        return ""

    def _hold(self, pose: Pose) -> None:
        """No motion: a zero command, the measured position as the commanded one."""
        self._ctx.command.set_zero()
        self._ctx.commanded_position[:] = pose.tool_m

    def _recover(self, pose: Pose, force: np.ndarray, dt: float) -> str:
        """The recover command's motion (real-time): away from the contact through the position
        loop until the force is relieved; then the supervisor stops it."""
        recovery = self._recovery
        try:
            relieved = recovery.update(pose.tool_m, force, dt)
        except SafetyTrip as trip:
            self._supervisor.trip(trip)
            relieved = True
        if relieved:
            # moved_m is the straight-line distance from where the recovery began
            moved_mm = recovery.moved_m * 1e3
            self._supervisor.finish_recovery(f"force relieved after {moved_mm:.1f} mm")
            self._hold(pose)
            return ""
        try:
            self._command_towards(pose, recovery.target, recovery.velocity)
        except ControlInputError as err:
            self._ctx.command.set_zero()
            return str(err)
        return ""

    def _command_towards(self, pose: Pose, xc: np.ndarray, xc_dot: np.ndarray) -> None:
        """The position loop's command for xC, xC' into the safety context (real-time)."""
        command, raw = self._ctx.command, self.raw
        result = self._loop.update(pose.joints_rad, xc, xc_dot)
        np.subtract(xc, pose.tool_m, out=raw.cartesian_m_per_s)
        raw.cartesian_m_per_s *= self._kx
        raw.cartesian_m_per_s += xc_dot
        command.cart_velocity[:] = raw.cartesian_m_per_s
        command.joint_velocity[:] = result.joint_velocity_rad_s
        command.motor_velocity[:] = result.motor_velocity_rad_s
        raw.motor_rad_s[:] = result.motor_velocity_rad_s
        self._ctx.commanded_position[:] = xc

    def shape_stop(self, command: MotionCommand, setpoint: ControlSetpoint, pose: Pose) -> None:
        """Make the supervisor's stop ramp safe for contact work (real-time).

        The ramp scales the last command down. Two things about that command are wrong once the
        controller no longer runs: its motion into the surface on a force axis (approaching, or
        pressing) would go on for up to the ramp time with nothing to limit the force, so that
        component is removed; and its joint velocities, held fixed while the arm moves, would bend
        the tool's path, so the remaining Cartesian velocity is mapped again through the Jacobian
        of the current pose. The result only ever slows the tool: it cannot exceed what the
        limits passed.
        """
        velocity = command.cart_velocity
        for axis in range(3):
            if setpoint.force_axes[axis]:
                pressing = math.copysign(1.0, setpoint.force_setpoint[axis])
                if velocity[axis] * pressing > 0.0:
                    velocity[axis] = 0.0
        try:
            result = self._loop.update(pose.joints_rad, pose.tool_m, velocity)
        except ControlInputError:
            command.set_zero()
            return
        command.joint_velocity[:] = result.joint_velocity_rad_s
        command.motor_velocity[:] = result.motor_velocity_rad_s
