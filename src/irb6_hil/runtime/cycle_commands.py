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

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from irb6_hil.errors import DriverError, Irb6Error
from irb6_hil.runtime.cycle_state import CycleState
from irb6_hil.safety import SafetyContext, SupervisorState, reasons
from irb6_hil.task.config import TaskConfig
from irb6_hil.task.runner import TaskRunner


class OperatorCommands(CycleState):
    """The commands part of :class:`~irb6_hil.runtime.cycle.DataPathCycle`."""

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
        try:
            reply = handler(args)
        except Irb6Error as err:
            self._log_command(name, args, refused=str(err))
            raise
        self._log_command(name, args)
        return reply

    def request_stop(self, reason: str = "") -> None:
        """The daemon's own controlled stop (SIGTERM, --duration, ...). It goes through
        :meth:`command` like an operator's stop, so the log holds it and replay stops between
        the same two cycles."""
        message = f"daemon stopping ({reason})" if reason else "daemon stopping"
        self.command("stop", {"message": message})

    def _log_command(self, name: str, args: Mapping[str, Any], refused: str = "") -> None:
        """To the flight recorder with its arguments, so that replay applies it between the same
        two cycles; refusals too, since some act before they refuse (a start whose drives would
        not enable has stopped the supervisor)."""
        if self.recorder is None:
            return
        plain = {
            key: value.model_dump(mode="json") if isinstance(value, BaseModel) else value
            for key, value in args.items()
        }
        self.recorder.log_command(name, plain, refused=refused)

    def _cmd_start(self, args: Mapping[str, Any]) -> dict[str, Any]:
        drivers = self.drivers
        assert drivers is not None
        # The control socket has parsed and validated the task text (task_config, a TaskConfig)
        # off this thread; replay passes the task as it was logged (a mapping). Nothing here
        # opens a file.
        task_config = args.get("task_config")
        if isinstance(task_config, Mapping):
            from irb6_hil.config.loader import validate

            task_config = validate(TaskConfig, task_config, "logged start command")
        if isinstance(task_config, TaskConfig):
            self._check_task_fits(task_config)
            self.task = TaskRunner(task_config)
        elif task_config is not None:
            raise Irb6Error("start refused: task_config must be a TaskConfig")
        self.supervisor.start()
        try:
            drivers.enable_power()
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

    def _check_task_fits(self, task: TaskConfig) -> None:
        """A task given at run time fits the running safety limits as a config's task must: its
        setpoint below the force ceiling, its moves inside the workspace (a few comparisons)."""
        from irb6_hil.safety.task_fit import task_problems

        found = task_problems(task, self.config.safety)
        if found:
            where = "; ".join(f"{'.'.join(map(str, p.loc))}: {p.message}" for p in found)
            raise Irb6Error(f"start refused: the task does not fit the safety limits: {where}")

    def _cmd_stop(self, args: Mapping[str, Any]) -> dict[str, Any]:
        # category and message come from the daemon itself (a lost control plane), never from
        # the socket, whose schema has no such fields
        category = args.get("category")
        message = str(args.get("message", "stop requested"))
        self.supervisor.stop(category=category if isinstance(category, int) else None,
                             message=message)  # fmt: skip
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
            drivers.enable_power()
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
