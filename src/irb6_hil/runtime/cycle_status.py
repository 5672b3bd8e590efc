"""The status snapshot the daemon reads from the data path between cycles."""

from __future__ import annotations

from typing import Any

import numpy as np

from irb6_hil.drivers.registry import Drivers
from irb6_hil.record.recorder import Recorder
from irb6_hil.runtime.cycle_data import Pose
from irb6_hil.runtime.cycle_task import TaskSession
from irb6_hil.safety import SafetyContext, Supervisor, SupervisorState
from irb6_hil.sensing.estimator import WrenchEstimator

# The status fields that cost most are refreshed this often (12 cycles: 10 Hz at 120 Hz).
DETAIL_EVERY_CYCLES = 12


class CycleStatus:
    """Builds the snapshot from the parts it is given; keeps only the slower fields' cache."""

    def __init__(
        self,
        supervisor: Supervisor,
        task: TaskSession,
        pose: Pose,
        estimator: WrenchEstimator,
        ctx: SafetyContext,  # its command is the one the last cycle sent
    ) -> None:
        self._supervisor = supervisor
        self._task = task
        self._pose = pose
        self._estimator = estimator
        self._ctx = ctx
        self._detail: dict[str, Any] | None = None
        self._detail_cycle = 0
        self._detail_state = SupervisorState.IDLE

    def snapshot(
        self, cycles: int, drivers: Drivers | None, recorder: Recorder | None
    ) -> dict[str, Any]:
        """Status fields as plain JSON values; a new dict every call (the daemon calls it every
        cycle). The slower parts (safety counters, drivers, recorder) refresh every
        ``DETAIL_EVERY_CYCLES`` cycles and on every state change."""
        command = self._ctx.command
        state = self._supervisor.state
        if (
            self._detail is None
            or cycles - self._detail_cycle >= DETAIL_EVERY_CYCLES
            or state is not self._detail_state
        ):
            self._detail = self._detail_snapshot(drivers, recorder)
            self._detail_cycle = cycles
            self._detail_state = state
        task = self._task
        snap: dict[str, Any] = {
            "state": state.value,
            "phase": task.phase,
            "cycles": cycles,
            "task_done": task.done,
            "command": {
                "cartesian_velocity_m_per_s": command.cart_velocity.tolist(),
                "motor_velocity_rad_s": command.motor_velocity.tolist(),
            },
            "max_abs_command": float(np.max(np.abs(command.motor_velocity))),
            "tool_position_m": self._pose.tool_m.tolist(),
            "force_n": self._estimator.force_n.tolist(),
            **self._detail,
        }
        if task.metrics is not None:
            snap["metrics"] = task.metrics
        return snap

    def _detail_snapshot(
        self, drivers: Drivers | None, recorder: Recorder | None
    ) -> dict[str, Any]:
        snap: dict[str, Any] = {
            "safety": self._supervisor.snapshot(),
        }
        if drivers is not None:
            status = drivers.actuator.status
            snap["actuator"] = {
                "state": status.state.value,
                "faults": int(status.faults),
                "reason": status.reason,
                "ttl_expiries": status.ttl_expiries,
            }
            snap["force_sensor"] = {"status": int(drivers.force_sensor.status)}
            enable = drivers.hardware_enable
            if enable.configured:
                snap["hardware_enable"] = {"raised": enable.raised}
        if recorder is not None:
            snap["recorder"] = recorder.stats()
        return snap
