"""The daemon's data path: one :class:`DataPathCycle` per daemon, one ``step`` per slot.

Every cycle runs the stages in the order docs/design.md gives, and only here are they tied together:

    read      drivers.read(): the motor encoders, then the force sensor (so both see one step)
    estimate  encoders -> joints -> forward kinematics (tool position, sensor rotation);
              the wrench from the sensor frame into the base frame
    control   task phase -> setpoint; the adaptive impedance controller -> xC, xC'; the world-
              coordinate position loop -> joint and motor velocities
    safety    the limit pipeline and the supervisor decide what reaches the drives
    write     actuator.write(motor velocities, time to live)
    record    the cycle into the MCAP recorder's ring (its own thread writes the file)

Commands from the control socket (start, stop, reset, recover, tare) arrive between cycles on the
loop thread through :meth:`command`; nothing here blocks during ``step``.

The cycle composes parts that each have one job and take what they need as arguments: the task
run (``cycle_task``), the control stage (``cycle_motion``), the safety context's inputs
(``cycle_safety``), the operator commands (``cycle_commands``, built once the drivers are open),
the status snapshot (``cycle_status``) and the flight recorder (``cycle_recording``). The values
they pass each other are the small dataclasses of ``cycle_data``.

The cycle never reads the configuration's fault schedule: where faults are injected, whoever builds
the cycle hands it drivers that inject them (``runtime.cycle_factory``, ``sim.fault_drivers``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from irb6_hil.control.controller import AdaptiveImpedanceController
from irb6_hil.drivers.base import DriveState, ForceSample, MotorState
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverError, Irb6Error, SafetyTrip
from irb6_hil.jit import JIT_AVAILABLE, UNAVAILABLE_REASON
from irb6_hil.record.recorder import Recorder, WriterHost
from irb6_hil.robot.position_loop import PositionLoop
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.cycle_commands import CommandTargets, OperatorCommands
from irb6_hil.runtime.cycle_data import CycleResults, LoopError, Pose
from irb6_hil.runtime.cycle_motion import MotionStage
from irb6_hil.runtime.cycle_recording import CycleRecording, EventLog, open_recorder
from irb6_hil.runtime.cycle_safety import SATURATION_STATUS, SafetyInputs
from irb6_hil.runtime.cycle_status import CycleStatus
from irb6_hil.runtime.cycle_task import TaskSession
from irb6_hil.runtime.settings import CycleSettings
from irb6_hil.runtime.task_metrics import TaskMetricsTrace
from irb6_hil.safety import (
    SafetyContext,
    Supervisor,
    SupervisorState,
    build_pipeline,
    reasons,
)
from irb6_hil.safety.recovery import RecoveryMotion
from irb6_hil.sensing.estimator import WrenchEstimator
from irb6_hil.task.runner import TaskRunner

_POWER_REMOVED = (DriveState.DISABLED, DriveState.CLOSED)


class DataPathCycle:
    """read -> estimate -> control -> safety -> write -> record, one slot at a time."""

    def __init__(
        self,
        config: CycleSettings,
        config_path: Path | None = None,
        *,
        drivers_factory: Callable[[CycleSettings], Drivers] = open_drivers,
        loop_clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.config_path = config_path
        # The factory decides what the drivers are: real or simulated backends, fault-injecting
        # wrappers (cycle_factory), replay's logged inputs, a test's instrumented drivers.
        self._drivers_factory = drivers_factory
        # The clock of the slots' deadlines, for the recorder's wall-clock log times; the offline
        # stepper and replay give their simulated clock.
        self.loop_clock_ns = loop_clock_ns
        self.period_s = 1.0 / config.runtime.rate_hz
        # A setpoint lives safety.command_ttl_slots periods: a drive that hears nothing for that
        # long commands zero on its own (the same number the deadline policy reasons with).
        self._ttl_s = config.safety.command_ttl_slots * self.period_s
        self._log = structlog.get_logger("irb6_hil.cycle")
        robot = config.robot
        self.loop = PositionLoop(robot)
        self._kinematics = self.loop.kinematics
        self._motor_map = self.loop.motor_map
        self.estimator = WrenchEstimator(self._kinematics)
        self.controller = AdaptiveImpedanceController(config.controller, self.period_s)
        self._task = TaskSession(config.task, self.period_s)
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
        self._loop_error = LoopError()
        self._inputs = SafetyInputs(
            self.ctx,
            self._loop_error,
            config.safety.stuck_sensor_cycles,
            robot.motors.velocity_max_rad_s,
        )
        self.pose = Pose()
        self._motion = MotionStage(
            self.loop,
            self.controller,
            self.recovery,
            self.supervisor,
            self.ctx,
            position_gain_per_s=robot.position_loop.position_gain_per_s,
        )
        self._events = EventLog(self._log)
        self._status = CycleStatus(self.supervisor, self._task, self.pose, self.estimator, self.ctx)
        self._commands: OperatorCommands | None = None  # built by open(), on the opened drivers
        self._recording: CycleRecording | None = None
        self.drivers: Drivers | None = None
        self.recorder: Recorder | None = None
        # Where the recorder's writer half runs: None = a thread here; the daemon puts its
        # control-plane process here (record.recorder.WriterHost)
        self.writer_host: WriterHost | None = None
        self._simulated_time = False
        self._zero_setpoints = np.zeros(0)  # sized by open(): what a stop sends
        self._cycles = 0
        self._adapt_allowed = True
        self._last_state = SupervisorState.IDLE
        self._closed = False

    # -- what the daemon, tests and tools read -------------------------------------------------

    @property
    def task(self) -> TaskRunner:
        """The task runner of the current (or last) task."""
        return self._task.runner

    @property
    def metrics_trace(self) -> TaskMetricsTrace:
        """The current task's cycles, as its metrics take them."""
        return self._task.trace

    @property
    def trips(self) -> list[dict[str, str | int]]:
        """The run's first trips, as logged (``cycle_recording.MAX_KEPT_TRIPS``)."""
        return self._events.trips

    @property
    def state(self) -> str:
        """IDLE, RUNNING, STOPPING, FAULT or RECOVERING."""
        return self.supervisor.state.value

    def is_stopped(self) -> bool:
        """No motion commanded any more."""
        return self.supervisor.is_stopped()

    def task_done(self) -> bool:
        """The configured task has run to its end."""
        return self._task.done

    def snapshot(self) -> dict[str, Any]:
        """Status fields as plain JSON values (see ``CycleStatus.snapshot``)."""
        return self._status.snapshot(self._cycles, self.drivers, self.recorder)

    def command(self, name: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """start [task], stop, reset, recover, tare. A refusal raises an Irb6Error that says why."""
        if self._commands is None:
            raise Irb6Error(f"{name} refused: the data path is not open")
        return self._commands.run(name, args)

    def request_stop(self, reason: str = "") -> None:
        """The daemon's own controlled stop (SIGTERM, --duration, ...). It goes through
        :meth:`command` like an operator's stop, so the log holds it and replay stops between
        the same two cycles."""
        message = f"daemon stopping ({reason})" if reason else "daemon stopping"
        self.command("stop", {"message": message})

    # -- lifecycle -------------------------------------------------------------------------------

    def open(self) -> None:
        """Open drivers and recorder; read once so the controller starts where the robot is."""
        self.drivers = drivers = self._drivers_factory(self.config)
        self._simulated_time = drivers.simulated_time
        self._zero_setpoints = np.zeros(drivers.actuator.n_axes)
        try:
            if self.config.record.enabled:
                self.recorder = open_recorder(
                    self.config, self.config_path, self.loop_clock_ns, self.writer_host
                )
                self._recording = CycleRecording(
                    self.recorder,
                    drivers.force_sensor,
                    self.config.robot.motors.encoder_counts_per_rev,
                )
            else:  # nothing is logged: say so where the operator looks first
                self._log.warning("record.disabled", detail="record.enabled is false: no MCAP log")
            if not JIT_AVAILABLE:  # same results, but the operator should know why it is slower
                self._log.warning(
                    "jit.unavailable", reason=UNAVAILABLE_REASON, detail="kernels run as Python"
                )
            self._commands = OperatorCommands(self._command_targets(drivers))
            motors = drivers.actuator.read()
            self._estimate_pose(motors.position_rad)
            self.controller.reset(self.pose.tool_m)
        except BaseException:
            self.close()
            raise
        self._log.info("cycle.opened", tool_position_m=self.pose.tool_m.round(5).tolist())

    def _command_targets(self, drivers: Drivers) -> CommandTargets:
        return CommandTargets(
            safety=self.config.safety,
            supervisor=self.supervisor,
            pipeline=self.pipeline,
            recovery=self.recovery,
            controller=self.controller,
            stuck=self._inputs.stuck,
            ctx=self.ctx,
            pose=self.pose,
            task=self._task,
            loop_error=self._loop_error,
            drivers=drivers,
            recorder=self.recorder,
        )

    def close(self) -> None:
        """Close the drivers (quick stop and disable on the way out) and finish the log."""
        if self._closed:
            return
        self._closed = True
        self._commands = self._recording = None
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
        if self._simulated_time:
            # The simulated plant moved one period since the last cycle, however late the loop
            # woke on a busy host: the controller, the task and the log take that period
            # (the measured one would let the reference run ahead of the plant). In integer
            # nanoseconds, as the scheduler keeps it: an on-time cycle's measured period.
            slot = replace(slot, period_s=self.config.runtime.period_ns / 1e9)
        dt = slot.period_s
        self._cycles += 1
        motors, sample = drivers.read()
        self._inputs.check_encoders(motors.position_rad, dt)
        self._estimate_pose(motors.position_rad)
        force = self.estimator.update(sample.wrench, self.pose.joints_rad)

        control_error = self._motion.update(
            self._task, self.pose, force, dt, adapt=self._adapt_allowed
        )
        self._inputs.fill(slot, sample, motors, self.pose, force, self.controller.out, self._task)
        self._trip_loop_errors(control_error)
        command = self.supervisor.guard(self.ctx)
        if self.supervisor.state is SupervisorState.STOPPING and not command.is_zero():
            self._motion.shape_stop(command, self._task.runner.setpoint, self.pose)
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
                self._loop_error.message = str(err)
        self._after_guard()
        self._record(slot, sample, motors, started_ns)

    def _estimate_pose(self, motor_position_rad: np.ndarray) -> None:
        pose = self.pose
        self._motor_map.motors_to_joints_into(motor_position_rad, pose.joints_rad)
        self._kinematics.tool_position_into(pose.joints_rad, pose.tool_m)

    def _trip_loop_errors(self, control_error: str) -> None:
        """Errors only the loop sees go to the supervisor in every state: it ignores repeats,
        latches a fault while idle and escalates a stop in progress."""
        categories = self.config.safety.categories
        if control_error:
            self.supervisor.trip(
                SafetyTrip(reasons.CONTROL_ERROR, categories.control_error, control_error)
            )
        if self._loop_error.message:
            self.supervisor.trip(
                SafetyTrip(reasons.DRIVER_ERROR, categories.driver_error, self._loop_error.message)
            )

    def _apply_drive_power(self, drivers: Drivers) -> None:
        """Follow the supervisor: a stop that removes power disables the drives (category 0/1)
        whatever they report, every cycle while it lasts. A latched fault (one drive's) shows the
        actuator as FAULT: the others on the bus must be disabled all the same. The hardware
        enable, where configured, drops first (the second channel); a line that will not drop
        is a driver error, tripped on next cycle whatever the state."""
        if not self.supervisor.drives_enabled:
            failed = drivers.remove_power(drivers.actuator.status.state not in _POWER_REMOVED)
            if failed:
                self._loop_error.message = failed

    def _after_guard(self) -> None:
        """Anti-windup for the next cycle, task end, state-change bookkeeping."""
        record = self.supervisor.record
        # A clamp or a stop saturates the command: freeze adaptation so nothing winds up.
        self._adapt_allowed = record.clamp_mask == 0 and record.stop_scale == 1.0
        task = self._task
        if task.active:
            task.observe(
                self.estimator.force_n,
                bool(self.controller.out.engaged[2]),
                bool(self.ctx.sensor_status & SATURATION_STATUS),
                self.ctx.adapt_at_bound,
            )
            if task.runner.finished and self.supervisor.state is SupervisorState.RUNNING:
                self.supervisor.stop(message=task.finish())
        state = self.supervisor.state
        if state is not self._last_state:
            if state is not SupervisorState.RUNNING and task.active:
                task.end_early()
            self._last_state = state
        self._events.write(self.supervisor.drain_events(), self.recorder)

    def _results(self, slot: SlotInfo, sample: ForceSample, motors: MotorState) -> CycleResults:
        """This cycle as the recording takes it, once the guard's bookkeeping is done."""
        return CycleResults(
            slot=slot,
            sample=sample,
            motors=motors,
            pose=self.pose,
            force_n=self.estimator.force_n,
            moment_n_m=self.estimator.moment_n_m,
            control=self.controller.out,
            setpoint=self._task.runner.setpoint,
            raw=self._motion.raw,
            command=self.ctx.command,
            clamps=self.supervisor.record.clamp_mask,
            state=self.supervisor.state.value,
            phase=self._task.phase,
        )

    def _record(
        self, slot: SlotInfo, sample: ForceSample, motors: MotorState, started_ns: int
    ) -> None:
        """The cycle to the flight recorder; a recorder losing cycles trips a running task."""
        recording = self._recording
        if recording is None:
            return
        losing = recording.record(self._results(slot, sample, motors), started_ns)
        if losing and self.supervisor.state is SupervisorState.RUNNING:
            self.supervisor.trip(
                SafetyTrip(
                    reasons.RECORDER_LOSS,
                    self.config.safety.categories.recorder_loss,
                    "the flight recorder is losing cycles",
                )
            )
