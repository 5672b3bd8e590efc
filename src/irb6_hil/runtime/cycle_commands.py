"""Operator commands of the data path: start [task], stop, reset, recover, tare.

They arrive from the control socket between cycles, on the loop thread (``DataPathCycle.command``
runs them); a refusal raises an Irb6Error whose message says why. Each command, accepted or
refused, is logged to the flight recorder with its arguments (and the refusal), so that replay
applies it between the same two cycles. The arguments, as the socket builds them: ``peer`` (the
sender's pid, uid and gid) on every command; on ``start`` with a task, ``task_config`` (a
validated TaskConfig; logged as its mapping, which replay passes back) and ``task_name``; on a
``stop`` the daemon itself gives, ``category`` and ``message``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from irb6_hil.control.controller import AdaptiveImpedanceController
from irb6_hil.drivers.registry import Drivers
from irb6_hil.errors import DriverError, Irb6Error
from irb6_hil.record.recorder import Recorder
from irb6_hil.runtime.cycle_data import LoopError, Pose
from irb6_hil.runtime.cycle_task import TaskSession
from irb6_hil.safety import SafetyContext, Supervisor, SupervisorState, reasons
from irb6_hil.safety.config import SafetyConfig
from irb6_hil.safety.pipeline import LimitPipeline
from irb6_hil.safety.recovery import RecoveryMotion
from irb6_hil.sensing.health import StuckChannelDetector
from irb6_hil.task.config import TaskConfig


@dataclass(frozen=True, slots=True)
class CommandTargets:
    """What the commands act on: the cycle's supervisor and motion parts, the opened drivers and
    recorder, and the state a command resets."""

    safety: SafetyConfig
    supervisor: Supervisor
    pipeline: LimitPipeline
    recovery: RecoveryMotion
    controller: AdaptiveImpedanceController
    stuck: StuckChannelDetector
    ctx: SafetyContext  # the last cycle's safety inputs (reset and recover check them)
    pose: Pose
    task: TaskSession
    loop_error: LoopError
    drivers: Drivers
    recorder: Recorder | None


class OperatorCommands:
    """start, stop, reset, recover and tare on the parts in ``targets``."""

    def __init__(self, targets: CommandTargets) -> None:
        self._t = targets
        self._handlers: dict[str, Callable[[Mapping[str, Any]], dict[str, Any]]] = {
            "start": self._start,
            "stop": self._stop,
            "reset": self._reset,
            "recover": self._recover,
            "tare": self._tare,
        }

    def run(self, name: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """Apply one command; its reply fields. A refusal raises an Irb6Error that says why."""
        handler = self._handlers.get(name)
        if handler is None:
            raise Irb6Error(f"unknown command {name!r}: use start, stop, reset, recover or tare")
        try:
            reply = handler(args)
        except Irb6Error as err:
            self._log(name, args, refused=str(err))
            raise
        self._log(name, args)
        return reply

    def _log(self, name: str, args: Mapping[str, Any], refused: str = "") -> None:
        """To the flight recorder with its arguments, so that replay applies it between the same
        two cycles; refusals too, since some act before they refuse (a start whose drives would
        not enable has stopped the supervisor)."""
        recorder = self._t.recorder
        if recorder is None:
            return
        plain = {
            key: value.model_dump(mode="json") if isinstance(value, BaseModel) else value
            for key, value in args.items()
        }
        recorder.log_command(name, plain, refused=refused)

    def _start(self, args: Mapping[str, Any]) -> dict[str, Any]:
        t = self._t
        # The control socket has parsed and validated the task text (task_config, a TaskConfig)
        # off this thread; replay passes the task as it was logged (a mapping). Nothing here
        # opens a file.
        task_config = args.get("task_config")
        if isinstance(task_config, Mapping):
            from irb6_hil.config.loader import validate

            task_config = validate(TaskConfig, task_config, "logged start command")
        if isinstance(task_config, TaskConfig):
            self._check_task_fits(task_config)
            t.task.load(task_config)
        elif task_config is not None:
            raise Irb6Error("start refused: task_config must be a TaskConfig")
        t.supervisor.start()
        self._enable_power("start")
        t.controller.reset(t.pose.tool_m)
        t.task.begin(t.pose.tool_m)
        t.loop_error.clear()
        return {"state": t.supervisor.state.value, "phase": t.task.runner.phase.value}

    def _enable_power(self, command: str) -> None:
        """The drives' enable sequence; if it fails, a category 0 stop and a refusal."""
        try:
            self._t.drivers.enable_power()
        except DriverError as err:
            self._t.supervisor.stop(category=0, message=f"drives would not enable: {err}")
            raise Irb6Error(f"{command} refused: the drives would not enable: {err}") from err

    def _check_task_fits(self, task: TaskConfig) -> None:
        """A task given at run time fits the running safety limits as a config's task must: its
        setpoint below the force ceiling, its moves inside the workspace (a few comparisons)."""
        from irb6_hil.safety.task_fit import task_problems

        found = task_problems(task, self._t.safety)
        if found:
            where = "; ".join(f"{'.'.join(map(str, p.loc))}: {p.message}" for p in found)
            raise Irb6Error(f"start refused: the task does not fit the safety limits: {where}")

    def _stop(self, args: Mapping[str, Any]) -> dict[str, Any]:
        # category and message come from the daemon itself (a lost control plane), never from
        # the socket, whose schema has no such fields
        category = args.get("category")
        message = str(args.get("message", "stop requested"))
        supervisor = self._t.supervisor
        supervisor.stop(category=category if isinstance(category, int) else None, message=message)
        return {"state": supervisor.state.value}

    def _reset(self, args: Mapping[str, Any]) -> dict[str, Any]:
        t = self._t
        t.supervisor.reset(self._persisting_cause)
        t.loop_error.clear()
        if t.recorder is not None:
            t.recorder.clear_loss_trip()
        return {"state": t.supervisor.state.value}

    def _recover(self, args: Mapping[str, Any]) -> dict[str, Any]:
        t = self._t
        t.supervisor.recover(self._persisting_cause, t.ctx.force)
        direction = t.recovery.begin(t.pose.tool_m, t.ctx.force)
        self._enable_power("recover")
        t.loop_error.clear()
        return {
            "state": t.supervisor.state.value,
            "direction": direction,
            "speed_m_per_s": t.recovery.speed_m_per_s,
            "max_distance_m": t.recovery.distance_m,
        }

    def _persisting_cause(self, reason: str) -> str | None:
        """Why the cause of ``reason`` persists, or None once it is gone (reset check)."""
        t = self._t
        if reason == reasons.DRIVER_FAULT:
            # The drives latch their faults: ask for a fault reset, refused while a cause lasts.
            try:
                t.drivers.actuator.reset_faults()
            except DriverError as err:
                return str(err)
            return None
        if reason in (reasons.SENSOR_FAULT, reasons.SENSOR_STALE) and t.stuck.stuck_channel >= 0:
            return f"force channel {t.stuck.stuck_channel} is still stuck"
        return t.pipeline.persisting_cause(reason, t.ctx)

    def _tare(self, args: Mapping[str, Any]) -> dict[str, Any]:
        state = self._t.supervisor.state
        if state is not SupervisorState.IDLE:
            raise Irb6Error(
                f"tare refused while {state.value}: tare only when idle and free of contact"
            )
        self._t.drivers.force_sensor.tare()
        return {"tared": True}
