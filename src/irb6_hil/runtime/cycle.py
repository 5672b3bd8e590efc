"""The daemon's data path: one :class:`DataPathCycle` per daemon, one ``step`` per slot.

Every cycle runs the stages in the order docs/design.md gives, and only here are they tied together:

    read      actuator.read() (motor encoders), then force_sensor.read() (so both see one step)
    estimate  encoders -> joints -> forward kinematics (tool position, sensor rotation);
              the wrench from the sensor frame into the base frame
    control   task phase -> setpoint; the adaptive impedance controller -> xC, xC'; the world-
              coordinate position loop -> joint and motor velocities
    safety    the limit pipeline and the supervisor decide what reaches the drives
    write     actuator.write(motor velocities, time to live)
    record    the cycle into the MCAP recorder's ring (its own thread writes the file)

Commands from the control socket (start, stop, reset, recover, tare) arrive between cycles on the
loop thread through :meth:`command`; nothing here blocks during ``step``.

The class is put together from parts that each have one job: the operator commands
(``cycle_commands``), the status the daemon reads (``cycle_status``) and the flight-recorder side
(``cycle_recording``); ``cycle_state`` declares the attributes they share, all set up here.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.drivers.base import DriveState, SensorStatus
from irb6_hil.drivers.faults import FaultInjector
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import ControlInputError, DriverError, SafetyTrip
from irb6_hil.jit import JIT_AVAILABLE, UNAVAILABLE_REASON
from irb6_hil.record import CycleRecord, Recorder
from irb6_hil.record.recorder import WriterHost
from irb6_hil.record.replay_inputs import InputResiduals
from irb6_hil.robot.position_loop import PositionLoop
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.cycle_commands import OperatorCommands
from irb6_hil.runtime.cycle_recording import CycleRecording
from irb6_hil.runtime.cycle_status import CycleStatus
from irb6_hil.runtime.settings import CycleSettings
from irb6_hil.runtime.task_metrics import TaskMetricsTrace
from irb6_hil.safety import (
    MotionCommand,
    SafetyContext,
    Supervisor,
    SupervisorState,
    build_pipeline,
    reasons,
)
from irb6_hil.safety.recovery import RecoveryMotion
from irb6_hil.sensing.estimator import WrenchEstimator
from irb6_hil.sensing.health import EncoderJumpDetector, StuckChannelDetector
from irb6_hil.sim.faults import FaultSchedule
from irb6_hil.sim.runner import expected_duration_s
from irb6_hil.task.runner import FORCE_PHASES, Phase, TaskRunner

# Sensor status bits of a channel at its limit: the safety pipeline trips on them, the task's
# metrics count them as saturated.
SATURATION_STATUS = int(SensorStatus.SATURATED | SensorStatus.OUT_OF_RANGE)


def _finite3(values: np.ndarray) -> bool:
    """Cheap finiteness check of a three-element vector."""
    return all(map(math.isfinite, values.tolist()))


_POWER_REMOVED = (DriveState.DISABLED, DriveState.CLOSED)


class DataPathCycle(OperatorCommands, CycleStatus, CycleRecording):
    """read -> estimate -> control -> safety -> write -> record, one slot at a time."""

    def __init__(
        self,
        config: CycleSettings,
        config_path: Path | None = None,
        *,
        drivers_factory: Callable[[CycleSettings], Drivers] = open_drivers,
    ) -> None:
        self.config = config
        self.config_path = config_path
        self._drivers_factory = drivers_factory  # replay and tests put their own drivers in
        self.period_s = 1.0 / config.runtime.rate_hz
        # A setpoint lives safety.command_ttl_slots periods: a drive that hears nothing for that
        # long commands zero on its own (the same number the deadline policy reasons with).
        self._ttl_s = config.safety.command_ttl_slots * self.period_s
        self._log = structlog.get_logger("irb6_hil.cycle")
        robot = config.robot
        self.loop = PositionLoop(robot)
        self._kinematics = self.loop.kinematics
        self._motor_map = self.loop.motor_map
        self._kx = robot.position_loop.position_gain_per_s
        self.estimator = WrenchEstimator(self._kinematics)
        self.controller = AdaptiveImpedanceController(config.controller, self.period_s)
        self.task = TaskRunner(config.task)
        self._hold = ControlSetpoint()  # what the controller gets while no task runs
        # The robot model lets an axis run position_tolerance_deg past its nominal range (the
        # tool-down pose sits exactly on axis 4's end); the safety layer uses the same envelope.
        tolerance = robot.joints.position_tolerance_deg
        self.pipeline = build_pipeline(
            config.safety,
            joint_lower_rad=[math.radians(v - tolerance) for v in robot.joints.position_min_deg],
            joint_upper_rad=[math.radians(v + tolerance) for v in robot.joints.position_max_deg],
            motor_speed_limit_rad_per_s=robot.motors.velocity_max_rad_s,
            sensor_saturation_status=SATURATION_STATUS,
        )
        self.supervisor = Supervisor(config.safety, self.pipeline)
        self.recovery = RecoveryMotion(config.safety, config.controller.contact.off_threshold_n)
        self.ctx = SafetyContext.zeros(5)
        self._stuck = StuckChannelDetector(config.safety.stuck_sensor_cycles)
        self._encoder_check = EncoderJumpDetector(robot.motors.velocity_max_rad_s)
        self._injector: FaultInjector | None = None
        self._faults = FaultSchedule(config.faults)
        self._fault_time_s = 0.0
        # A stall_cycle fault calls this with the stall in seconds; the offline stepper replaces
        # it to turn the stall into skipped slots instead of sleeping.
        self.stall_hook: Callable[[float], None] = time.sleep
        # The clock of the slots' deadlines, for the recorder's wall-clock log times; the offline
        # stepper and replay put their simulated clock here.
        self.loop_clock_ns: Callable[[], int] = time.monotonic_ns
        self._joints = np.zeros(5)
        self._tool = np.zeros(3)
        self._cart_command = np.zeros(3)
        self._motor_command_raw = np.zeros(5)
        self._counts_per_rad = robot.motors.encoder_counts_per_rev / (2.0 * math.pi)
        self._counts_f = np.zeros(5)
        self._inputs = InputResiduals(robot.motors.encoder_counts_per_rev)
        self._force = np.zeros(3)
        capacity = math.ceil(expected_duration_s(config) / self.period_s)
        self.metrics_trace = TaskMetricsTrace(capacity)
        self.trips: list[dict[str, str | int]] = []
        self.drivers: Drivers | None = None
        self._simulated_time = False
        self._zero_setpoints = np.zeros(0)  # sized by open(): what a stop sends
        self.recorder: Recorder | None = None
        # Where the recorder's writer half runs: None = a thread here; the daemon puts its
        # control-plane process here (record.recorder.WriterHost)
        self.writer_host: WriterHost | None = None
        self._rec: CycleRecord | None = None
        self._time_s = 0.0
        self._task_time_s = 0.0
        self._task_active = False
        self._task_done = False
        self._metrics: dict[str, Any] | None = None
        self._cycles = 0
        self._adapt_allowed = True
        self._driver_error = ""
        self._last_state = SupervisorState.IDLE
        self._closed = False
        self._detail: dict[str, Any] | None = None
        self._detail_cycle = 0
        self._detail_state = SupervisorState.IDLE

    # -- lifecycle -------------------------------------------------------------------------------

    def open(self) -> None:
        """Open drivers and recorder; read once so the controller starts where the robot is."""
        self.drivers = self._drivers_factory(self.config)
        self._simulated_time = self.drivers.simulated_time
        self._zero_setpoints = np.zeros(self.drivers.actuator.n_axes)
        try:
            if self.config.record.enabled:
                self._open_recorder()
            else:  # nothing is logged: say so where the operator looks first
                self._log.warning("record.disabled", detail="record.enabled is false: no MCAP log")
            if not JIT_AVAILABLE:  # same results, but the operator should know why it is slower
                self._log.warning(
                    "jit.unavailable", reason=UNAVAILABLE_REASON, detail="kernels run as Python"
                )
            if len(self._faults):
                self._injector = FaultInjector(self.drivers, self._faults)
                for spec in self._injector.unsupported:
                    self._log.warning("faults.unsupported", fault=spec)
            motors = self.drivers.actuator.read()
            self._estimate_pose(motors.position_rad)
            self.controller.reset(self._tool)
        except BaseException:
            self.close()
            raise
        self._log.info("cycle.opened", tool_position_m=self._tool.round(5).tolist())

    def close(self) -> None:
        """Close the drivers (quick stop and disable on the way out) and finish the log."""
        if self._closed:
            return
        self._closed = True
        drivers, self.drivers = self.drivers, None
        try:
            if drivers is not None:
                drivers.close()
        finally:
            recorder, self.recorder = self.recorder, None
            if recorder is not None:
                recorder.close()

    def receive_threads(self) -> list[threading.Thread]:
        """The drivers' bus receive threads (the daemon raises them below the loop)."""
        return self.drivers.receive_threads() if self.drivers is not None else []

    # -- one cycle -------------------------------------------------------------------------------

    def step(self, slot: SlotInfo) -> None:
        """One cycle. Real-time: bounded driver calls, array arithmetic, a ring-buffer record."""
        started_ns = time.perf_counter_ns()
        drivers = self.drivers
        assert drivers is not None, "step() before open()"
        # Injected faults keep the wall clock's time line, as the log's time stamps do.
        wall_dt = slot.period_s
        if self._simulated_time:
            # The simulated plant moved one period since the last cycle, however late the loop
            # woke on a busy host: the controller, the task and the log take that period
            # (the measured one would let the reference run ahead of the plant). In integer
            # nanoseconds, as the scheduler keeps it: an on-time cycle's measured period.
            slot = replace(slot, period_s=self.config.runtime.period_ns / 1e9)
        dt = slot.period_s
        self._time_s += dt
        self._cycles += 1
        if len(self._faults):
            self._apply_faults(drivers, wall_dt)
        motors = drivers.actuator.read()
        sample = drivers.force_sensor.read()
        if not self._encoder_check.update(motors.position_rad, dt) and not self._driver_error:
            axis = self._encoder_check.jump_axis + 1
            self._driver_error = f"axis {axis}: encoder jumped faster than the motor can turn"
        self._estimate_pose(motors.position_rad)
        force = self.estimator.update(sample.wrench, self._joints)

        control_error = self._control(force, dt)
        sensor_ok = sample.ok and self._stuck.update(sample.raw, sample.fresh)
        self._fill_safety_context(slot, sample.fresh, sensor_ok, int(sample.status), motors)
        if not sample.ok:
            self.ctx.sensor_reason = sample.reason
        elif not sensor_ok:
            self.ctx.sensor_reason = f"force channel {self._stuck.stuck_channel} is stuck"
        else:
            self.ctx.sensor_reason = ""
        # Errors only the loop sees go to the supervisor in every state: it ignores repeats,
        # latches a fault while idle and escalates a stop in progress.
        categories = self.config.safety.categories
        if control_error:
            self.supervisor.trip(
                SafetyTrip(reasons.CONTROL_ERROR, categories.control_error, control_error)
            )
        if self._driver_error:
            self.supervisor.trip(
                SafetyTrip(reasons.DRIVER_ERROR, categories.driver_error, self._driver_error)
            )
        command = self.supervisor.guard(self.ctx)
        if self.supervisor.state is SupervisorState.STOPPING and not command.is_zero():
            self._shape_stop(command)
        self._apply_drive_power(drivers)
        if drivers.actuator.is_open:
            # Every cycle ends with a write, whatever the state: with power removed the drives get
            # zero (a CAN drive its disable controlword) in this cycle's frames, not the next
            # cycle's, and the bus keeps one SYNC per period.
            enabled = self.supervisor.drives_enabled
            setpoints = command.motor_velocity if enabled else self._zero_setpoints
            try:
                drivers.actuator.write(setpoints, self._ttl_s)
            except DriverError as err:
                self._driver_error = str(err)
        self._after_guard()
        self._record(slot, sample, motors, started_ns)

    def _apply_faults(self, drivers: Drivers, dt: float) -> None:
        """Drive the fault schedule into the simulated devices and plant (simulated setups)."""
        previous = self._fault_time_s
        now = previous + dt
        self._fault_time_s = now
        if self._injector is not None:
            self._injector.apply(now)
        world = drivers.world
        if world is not None:
            environment = getattr(world.plant, "environment", None)
            if environment is not None:
                environment.offset_m = self._faults.surface_offset_m(now)
        for fault in self._faults.started_between(previous, now):
            if fault.kind == "stall_cycle" and fault.value is not None:
                self.stall_hook(fault.value / 1000.0)

    def _estimate_pose(self, motor_position_rad: np.ndarray) -> None:
        self._motor_map.motors_to_joints_into(motor_position_rad, self._joints)
        self._kinematics.tool_position_into(self._joints, self._tool)

    def _control(self, force: np.ndarray, dt: float) -> str:
        """Task and controller; the commands land in the safety context. Returns an error or ""."""
        running = self.supervisor.state is SupervisorState.RUNNING and self._task_active
        ctx = self.ctx
        if not _finite3(force):
            # The safety pipeline trips on the non-finite force (its own reason, non_finite);
            # the controller is not asked to act on it.
            ctx.command.set_zero()
            ctx.commanded_position[:] = self._tool
            return ""
        if self.supervisor.state is SupervisorState.RECOVERING:
            return self._control_recovery(force, dt)
        try:
            if running:
                self._task_time_s += dt
                setpoint = self.task.update(
                    self._task_time_s, self.controller.out.engaged, self.controller.out.xc
                )
                adapt = self._adapt_allowed
                out = self.controller.update(force, setpoint, dt, adapt=adapt)
                self._command_towards(out.xc, out.xc_dot)
            else:
                ctx.command.set_zero()
                ctx.commanded_position[:] = self._tool
                self._motor_command_raw[:] = 0.0
        except ControlInputError as err:
            # A non-finite measurement is also in the safety context, where the pipeline trips
            # on it with its own reason; this covers what only the controller can see.
            ctx.command.set_zero()
            return str(err)
        return ""

    def _control_recovery(self, force: np.ndarray, dt: float) -> str:
        """The recover command's motion (real-time): away from the contact through the position
        loop until the force is relieved; then the supervisor stops it."""
        ctx, recovery = self.ctx, self.recovery
        try:
            relieved = recovery.update(self._tool, force, dt)
        except SafetyTrip as trip:
            self.supervisor.trip(trip)
            relieved = True
        if relieved:
            # moved_m is the straight-line distance from where the recovery began
            self.supervisor.finish_recovery(f"force relieved after {recovery.moved_m * 1e3:.1f} mm")
            ctx.command.set_zero()
            ctx.commanded_position[:] = self._tool
            return ""
        try:
            self._command_towards(recovery.target, recovery.velocity)
        except ControlInputError as err:
            ctx.command.set_zero()
            return str(err)
        return ""

    def _command_towards(self, xc: np.ndarray, xc_dot: np.ndarray) -> None:
        """The position loop's command for xC, xC' into the safety context (real-time)."""
        ctx = self.ctx
        result = self.loop.update(self._joints, xc, xc_dot)
        np.subtract(xc, self._tool, out=self._cart_command)
        self._cart_command *= self._kx
        self._cart_command += xc_dot
        ctx.command.cart_velocity[:] = self._cart_command
        ctx.command.joint_velocity[:] = result.joint_velocity_rad_s
        ctx.command.motor_velocity[:] = result.motor_velocity_rad_s
        self._motor_command_raw[:] = result.motor_velocity_rad_s
        ctx.commanded_position[:] = xc

    def _fill_safety_context(
        self, slot: SlotInfo, fresh: bool, sensor_ok: bool, status: int, motors: Any
    ) -> None:
        ctx = self.ctx
        ctx.measured_position[:] = self._tool
        ctx.force[:] = self.estimator.force_n
        ctx.joint_positions[:] = self._joints
        # f, kp, kd per axis: the trip watches f only, the bound_held warning all nine.
        out = self.controller.out
        ctx.adapt_at_bound[:3] = out.f_at_bound
        ctx.adapt_at_bound[3:6] = out.kp_at_bound
        ctx.adapt_at_bound[6:9] = out.kd_at_bound
        ctx.dt = slot.period_s
        ctx.sensor_fresh = fresh
        ctx.sensor_ok = sensor_ok
        ctx.sensor_status = status
        ctx.driver_fault = bool(motors.fault) or bool(self._driver_error)
        ctx.driver_reason = motors.reason or self._driver_error
        ctx.overrun = slot.overrun
        ctx.skipped = slot.skipped
        phase = self.task.phase
        ctx.in_contact = bool(self.controller.out.contact[2])
        ctx.force_phase = (
            self._task_active and phase in FORCE_PHASES and phase is not Phase.APPROACH
        )

    def _shape_stop(self, command: MotionCommand) -> None:
        """Make the supervisor's stop ramp safe for contact work (real-time).

        The ramp scales the last command down. Two things about that command are wrong once the
        controller no longer runs: its motion into the surface on a force axis (approaching, or
        pressing) would go on for up to the ramp time with nothing to limit the force, so that
        component is removed; and its joint velocities, held fixed while the arm moves, would bend
        the tool's path, so the remaining Cartesian velocity is mapped again through the Jacobian
        of the current pose. The result only ever slows the tool: it cannot exceed what the
        limits passed.
        """
        setpoint = self.task.setpoint
        velocity = command.cart_velocity
        for axis in range(3):
            if setpoint.force_axes[axis]:
                pressing = math.copysign(1.0, setpoint.force_setpoint[axis])
                if velocity[axis] * pressing > 0.0:
                    velocity[axis] = 0.0
        try:
            result = self.loop.update(self._joints, self._tool, velocity)
        except ControlInputError:
            command.set_zero()
            return
        command.joint_velocity[:] = result.joint_velocity_rad_s
        command.motor_velocity[:] = result.motor_velocity_rad_s

    def _apply_drive_power(self, drivers: Drivers) -> None:
        """Follow the supervisor: a stop that removes power disables the drives (category 0/1)
        whatever they report, every cycle while it lasts. A latched fault (one drive's) shows the
        actuator as FAULT: the others on the bus must be disabled all the same. The hardware
        enable, where configured, drops first (the second channel); a line that will not drop
        is a driver error, tripped on next cycle whatever the state."""
        if not self.supervisor.drives_enabled:
            failed = drivers.remove_power(drivers.actuator.status.state not in _POWER_REMOVED)
            if failed:
                self._driver_error = failed

    def _after_guard(self) -> None:
        """Anti-windup for the next cycle, task end, state-change bookkeeping."""
        record = self.supervisor.record
        # A clamp or a stop saturates the command: freeze adaptation so nothing winds up.
        self._adapt_allowed = record.clamp_mask == 0 and record.stop_scale == 1.0
        if self._task_active:
            self.metrics_trace.append(
                self._task_time_s,
                self.estimator.force_n,
                self.task.phase.value,
                bool(self.controller.out.engaged[2]),
                bool(self.ctx.sensor_status & SATURATION_STATUS),
                self.ctx.adapt_at_bound,
            )
            if self.task.finished and self.supervisor.state is SupervisorState.RUNNING:
                self._finish_task()
        state = self.supervisor.state
        if state is not self._last_state:
            if state is not SupervisorState.RUNNING and self._task_active:
                self._task_active = False  # a stop or a trip ended the task early
            self._last_state = state
        self._drain_events()

    def _finish_task(self) -> None:
        self._task_active = False
        self._task_done = True
        metrics: dict[str, Any] = dict(
            self.metrics_trace.metrics(self.config.task.force_setpoint_n).as_dict()
        )
        metrics["task_phase"] = self.task.phase.value
        self._metrics = metrics
        self.supervisor.stop(message=f"task {self.task.phase.value}")
