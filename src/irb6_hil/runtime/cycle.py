"""The daemon's data path: one :class:`DataPathCycle` per daemon, one ``step`` per slot.

Every cycle runs the stages in the order DESIGN.md fixes, and only here are they tied together:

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
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import structlog
from pydantic import BaseModel

from irb6_hil import __version__
from irb6_hil.config.schema import Irb6Config
from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.drivers.base import DriveState, SensorStatus
from irb6_hil.drivers.faults import FaultInjector
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import ControlInputError, DriverError, Irb6Error, SafetyTrip
from irb6_hil.jit import JIT_AVAILABLE, UNAVAILABLE_REASON
from irb6_hil.record import CycleRecord, Recorder, RecordLayout
from irb6_hil.record.replay_inputs import InputResiduals
from irb6_hil.robot.position_loop import PositionLoop
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.task_metrics import TaskMetricsTrace
from irb6_hil.safety import (
    MotionCommand,
    SafetyContext,
    Supervisor,
    SupervisorState,
    build_pipeline,
    reasons,
)
from irb6_hil.safety.events import EVENT_STATE, EVENT_TRIP
from irb6_hil.safety.recovery import RecoveryMotion
from irb6_hil.sensing.estimator import WrenchEstimator
from irb6_hil.sensing.health import EncoderJumpDetector, StuckChannelDetector
from irb6_hil.sim.faults import FaultSchedule
from irb6_hil.sim.runner import expected_duration_s
from irb6_hil.task.config import TaskConfig
from irb6_hil.task.runner import FORCE_PHASES, Phase, TaskRunner

# The status fields that cost most are refreshed this often (12 cycles: 10 Hz at 120 Hz).
DETAIL_EVERY_CYCLES = 12


def _finite3(values: np.ndarray) -> bool:
    """Cheap finiteness check of a three-element vector."""
    return all(map(math.isfinite, values.tolist()))


class DataPathCycle:
    """read -> estimate -> control -> safety -> write -> record, one slot at a time."""

    def __init__(
        self,
        config: Irb6Config,
        config_path: Path | None = None,
        *,
        drivers_factory: Callable[[Irb6Config], Drivers] = open_drivers,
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
            sensor_saturation_status=int(SensorStatus.SATURATED | SensorStatus.OUT_OF_RANGE),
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
        self.drivers: Drivers | None = None
        self.recorder: Recorder | None = None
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

    def _open_recorder(self) -> None:
        layout = RecordLayout(n_motors=5, n_joints=5, clamp_names=reasons.CLAMP_NAMES)
        self.recorder = Recorder(
            self.config.record,
            layout,
            rate_hz=self.config.runtime.rate_hz,
            resolved_config_json=self.config.model_dump_json(),
            config_file=self.config_path,
            run_metadata={"software_version": __version__},
        )
        self.recorder.open()
        self._rec = self.recorder.new_record()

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

    # -- one cycle -------------------------------------------------------------------------------

    def step(self, slot: SlotInfo) -> None:
        """One cycle. Real-time: bounded driver calls, array arithmetic, a ring-buffer record."""
        started_ns = time.perf_counter_ns()
        drivers = self.drivers
        assert drivers is not None, "step() before open()"
        dt = slot.period_s
        self._time_s += dt
        self._cycles += 1
        if len(self._faults):
            self._apply_faults(drivers, dt)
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
        if drivers.actuator.is_open and self.supervisor.drives_enabled:
            try:
                drivers.actuator.write(command.motor_velocity, self._ttl_s)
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
        # Only f at its bound means the force cannot be reached; kp and kd sit at their gain
        # limits in normal operation with the paper's gains.
        ctx.adapt_at_bound[:] = False
        ctx.adapt_at_bound[:3] = self.controller.out.f_at_bound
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
        """Follow the supervisor: a stop that removes power disables the drives (category 0/1)."""
        actuator = drivers.actuator
        if not self.supervisor.drives_enabled and actuator.status.state is DriveState.ENABLED:
            actuator.disable()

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

    def _drain_events(self) -> None:
        events = self.supervisor.drain_events()
        if not events:
            return
        recorder = self.recorder
        for event in events:
            fields = event.fields()
            self._log.warning(f"safety.{event.kind}", **fields)
            if recorder is None:
                continue
            if event.kind == EVENT_TRIP:
                recorder.log_trip(event.reason, event.category, event.message)
            elif event.kind == EVENT_STATE:
                recorder.log_state(event.previous_state, event.state)
            else:
                recorder.log(3, f"{event.kind}: {event.reason} {event.message}".strip())

    def _record(self, slot: SlotInfo, sample: Any, motors: Any, started_ns: int) -> None:
        recorder, rec = self.recorder, self._rec
        if recorder is None or rec is None:
            return
        out = self.controller.out
        command = self.ctx.command
        rec.cycle_index = slot.index
        rec.log_time_ns = slot.deadline_ns
        rec.sensor_counts[:] = sample.raw
        rec.sensor_wrench[:3] = self.estimator.force_n
        rec.sensor_wrench[3:] = self.estimator.moment_n_m
        rec.sensor_fresh = bool(sample.fresh)
        rec.sensor_status = int(sample.status)
        rec.motor_velocity[:] = motors.velocity_rad_s
        np.rint(motors.position_rad * self._counts_per_rad, out=self._counts_f)
        rec.motor_counts[:] = self._counts_f
        rec.motor_flags[0] = motors.fresh
        rec.motor_flags[1] = motors.enabled
        rec.motor_flags[2] = motors.fault
        rec.joint_position[:] = self._joints
        rec.tool_position[:] = self._tool
        # Replay inputs: the XOR of the floats the data path consumed with what the logged
        # integers give (zero for our drivers); joint and tool velocities the loader derives.
        sensor = self.drivers.force_sensor if self.drivers is not None else None
        self._inputs.fill(
            rec, recorder, sensor, sample.wrench, motors.position_rad, slot.period_s, slot.wake_ns
        )
        rec.ctl_e[:] = out.e
        rec.ctl_e_dot[:] = out.e_dot
        rec.ctl_em[:] = out.em
        rec.ctl_em_dot[:] = out.em_dot
        rec.ctl_q[:] = out.q
        rec.ctl_f[:] = out.f
        rec.ctl_kp[:] = out.kp
        rec.ctl_kd[:] = out.kd
        rec.ctl_xr[:] = out.xr
        rec.ctl_xc[:] = out.xc
        rec.ctl_engaged[:] = out.engaged
        setpoint = self.task.setpoint
        rec.setpoint_position[:] = setpoint.path_position
        rec.setpoint_force[:] = setpoint.force_setpoint
        rec.cmd_cartesian_raw[:] = self._cart_command
        rec.cmd_cartesian[:] = command.cart_velocity
        rec.cmd_motor_raw[:] = self._motor_command_raw
        rec.cmd_motor[:] = command.motor_velocity
        rec.safety_clamps = self.supervisor.record.clamp_mask
        rec.deadline_ns = slot.deadline_ns
        rec.wake_latency_ns = slot.wake_ns - slot.deadline_ns
        rec.skipped_slots = slot.skipped
        rec.overrun = slot.overrun
        rec.supervisor_state = self.supervisor.state.value
        rec.task_phase = self.task.phase.value if self._task_active else "idle"
        rec.compute_ns = time.perf_counter_ns() - started_ns
        recorder.record(rec)
        if recorder.loss_trip_requested and self.supervisor.state is SupervisorState.RUNNING:
            self.supervisor.trip(
                SafetyTrip(
                    reasons.RECORDER_LOSS,
                    self.config.safety.categories.recorder_loss,
                    "the flight recorder is losing cycles",
                )
            )

    # -- commands between cycles -----------------------------------------------------------------

    def command(self, name: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """start [task], stop, reset, recover, tare. A refusal raises an Irb6Error that says why."""
        handler = {
            "start": self._cmd_start,
            "stop": self._cmd_stop,
            "reset": self._cmd_reset,
            "recover": self._cmd_recover,
            "tare": self._cmd_tare,
        }.get(name)
        if handler is None:
            raise Irb6Error(f"unknown command {name!r}: use start, stop, reset, recover or tare")
        reply = handler(args)
        if self.recorder is not None:
            # Logged with its arguments so that replay applies it between the same two cycles.
            plain = {
                key: value.model_dump(mode="json") if isinstance(value, BaseModel) else value
                for key, value in args.items()
            }
            self.recorder.log_command(name, plain)
        return reply

    def _cmd_start(self, args: Mapping[str, Any]) -> dict[str, Any]:
        drivers = self.drivers
        assert drivers is not None
        # The socket thread has read and validated a task file already (task_config); a task
        # given by path alone (a direct caller) is read here.
        task_config = args.get("task_config")
        if isinstance(task_config, TaskConfig):
            self.task = TaskRunner(task_config)
        elif isinstance(task_config, Mapping):  # a replayed command: the task as logged
            from irb6_hil.config.loader import validate

            self.task = TaskRunner(validate(TaskConfig, task_config, "replayed start"))
        elif args.get("task"):
            self._load_task(str(args["task"]))
        self.supervisor.start()
        try:
            drivers.actuator.enable()
        except DriverError as err:
            self.supervisor.stop(category=0, message=f"drives would not enable: {err}")
            raise Irb6Error(f"start refused: the drives would not enable: {err}") from err
        self.controller.reset(self._tool)
        self.task.start(0.0, self._tool)
        self._task_time_s = 0.0
        self._task_active = True
        self._task_done = False
        self._metrics = None
        self.metrics_trace.clear()
        self._driver_error = ""
        return {"state": self.supervisor.state.value, "phase": self.task.phase.value}

    def _load_task(self, path: str) -> None:
        from irb6_hil.config.loader import read_yaml, validate

        data = read_yaml(Path(path))
        task = validate(TaskConfig, data.get("task", data), path)
        self.task = TaskRunner(task)

    def _cmd_stop(self, args: Mapping[str, Any]) -> dict[str, Any]:
        self.supervisor.stop()
        return {"state": self.supervisor.state.value}

    def _cmd_reset(self, args: Mapping[str, Any]) -> dict[str, Any]:
        ctx = self.ctx
        self.supervisor.reset(lambda reason: self._persisting_cause(reason, ctx))
        self._driver_error = ""
        if self.recorder is not None:
            self.recorder.clear_loss_trip()
        return {"state": self.supervisor.state.value}

    def _cmd_recover(self, args: Mapping[str, Any]) -> dict[str, Any]:
        drivers = self.drivers
        assert drivers is not None
        ctx = self.ctx
        self.supervisor.recover(lambda reason: self._persisting_cause(reason, ctx), ctx.force)
        direction = self.recovery.begin(self._tool, ctx.force)
        try:
            drivers.actuator.enable()
        except DriverError as err:
            self.supervisor.stop(category=0, message=f"drives would not enable: {err}")
            raise Irb6Error(f"recover refused: the drives would not enable: {err}") from err
        self._driver_error = ""
        return {
            "state": self.supervisor.state.value,
            "direction": direction,
            "speed_m_per_s": self.recovery.speed_m_per_s,
            "max_distance_m": self.recovery.distance_m,
        }

    def _persisting_cause(self, reason: str, ctx: SafetyContext) -> str | None:
        """Why the cause of ``reason`` persists, or None once it is gone (reset check)."""
        if reason == reasons.DRIVER_FAULT:
            # The drives latch their faults: ask for a fault reset, refused while a cause lasts.
            assert self.drivers is not None
            try:
                self.drivers.actuator.reset_faults()
            except DriverError as err:
                return str(err)
            return None
        if (
            reason in (reasons.SENSOR_FAULT, reasons.SENSOR_STALE)
            and self._stuck.stuck_channel >= 0
        ):
            return f"force channel {self._stuck.stuck_channel} is still stuck"
        return self.pipeline.persisting_cause(reason, ctx)

    def _cmd_tare(self, args: Mapping[str, Any]) -> dict[str, Any]:
        drivers = self.drivers
        assert drivers is not None
        if self.supervisor.state is not SupervisorState.IDLE:
            raise Irb6Error(
                f"tare refused while {self.supervisor.state.value}: tare only when idle and "
                "free of contact"
            )
        drivers.force_sensor.tare()
        return {"tared": True}

    # -- what the daemon reads -------------------------------------------------------------------

    @property
    def state(self) -> str:
        """IDLE, RUNNING, STOPPING, FAULT or RECOVERING."""
        return self.supervisor.state.value

    def request_stop(self) -> None:
        """Controlled stop (SIGTERM, SIGINT, --duration)."""
        self.supervisor.stop(message="daemon stopping")

    def is_stopped(self) -> bool:
        """No motion commanded any more."""
        return self.supervisor.is_stopped()

    def task_done(self) -> bool:
        """The configured task has run to its end."""
        return self._task_done

    def snapshot(self) -> dict[str, Any]:
        """Status fields as plain JSON values; a new dict every call (the daemon calls it every
        cycle). The slower parts (safety counters, drivers, recorder) refresh every
        ``DETAIL_EVERY_CYCLES`` cycles and on every state change."""
        command = self.ctx.command
        state = self.supervisor.state
        if (
            self._detail is None
            or self._cycles - self._detail_cycle >= DETAIL_EVERY_CYCLES
            or state is not self._detail_state
        ):
            self._detail = self._detail_snapshot()
            self._detail_cycle = self._cycles
            self._detail_state = state
        snap: dict[str, Any] = {
            "state": state.value,
            "phase": self.task.phase.value if self._task_active else "idle",
            "cycles": self._cycles,
            "task_done": self._task_done,
            "command": {
                "cartesian_velocity_m_per_s": command.cart_velocity.tolist(),
                "motor_velocity_rad_s": command.motor_velocity.tolist(),
            },
            "max_abs_command": float(np.max(np.abs(command.motor_velocity))),
            "tool_position_m": self._tool.tolist(),
            "force_n": self.estimator.force_n.tolist(),
            **self._detail,
        }
        if self._metrics is not None:
            snap["metrics"] = self._metrics
        return snap

    def _detail_snapshot(self) -> dict[str, Any]:
        snap: dict[str, Any] = {
            "safety": self.supervisor.snapshot(),
        }
        drivers = self.drivers
        if drivers is not None:
            status = drivers.actuator.status
            snap["actuator"] = {
                "state": status.state.value,
                "faults": int(status.faults),
                "reason": status.reason,
                "ttl_expiries": status.ttl_expiries,
            }
            snap["force_sensor"] = {"status": int(drivers.force_sensor.status)}
        if self.recorder is not None:
            snap["recorder"] = self.recorder.stats()
        return snap
