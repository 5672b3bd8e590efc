"""The task a ``start`` began, as the data path runs it: the task runner, the task's own clock, and
the trace its metrics come from when it ends."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from irb6_hil.control.controller import ControlSetpoint
from irb6_hil.runtime.task_metrics import TaskMetricsTrace
from irb6_hil.task.config import TaskConfig
from irb6_hil.task.runner import TaskRunner

TRACE_MARGIN_S = 1.5  # room in the trace past the configured task's longest duration


class TaskSession:
    """One task run at a time; ``active`` from ``begin`` until it finishes or a stop ends it.

    The metrics trace is allocated once, for the configured task (the loop's memory is locked:
    a task started later gets no new arrays between cycles). A started task's metrics compare
    against its own force setpoint; cycles past the trace's end are counted and reported."""

    def __init__(self, task: TaskConfig, period_s: float) -> None:
        self.runner = TaskRunner(task)
        capacity = math.ceil((task.longest_duration_s() + TRACE_MARGIN_S) / period_s)
        self.trace = TaskMetricsTrace(capacity)
        self._force_setpoint_n = task.force_setpoint_n
        self.time_s = 0.0
        self.active = False
        self.done = False
        self.metrics: dict[str, Any] | None = None  # the last finished task's

    @property
    def force_setpoint_n(self) -> float:
        """The z force setpoint the metrics compare against: the loaded task's."""
        return self._force_setpoint_n

    @property
    def phase(self) -> str:
        """The runner's phase while a task runs, else "idle"."""
        return self.runner.phase.value if self.active else "idle"

    def load(self, task: TaskConfig) -> None:
        """Run ``task`` from the next ``begin`` on (a start command that names its task)."""
        self.runner = TaskRunner(task)
        self._force_setpoint_n = task.force_setpoint_n

    def begin(self, tool_m: np.ndarray) -> None:
        """Start the loaded task from the tool position ``tool_m``, forgetting the last one."""
        self.runner.start(0.0, tool_m)
        self.time_s = 0.0
        self.active = True
        self.done = False
        self.metrics = None
        self.trace.clear()

    def setpoint(self, dt: float, engaged: np.ndarray, xc: np.ndarray) -> ControlSetpoint:
        """One period of the task (real-time): its clock advances by ``dt``."""
        self.time_s += dt
        return self.runner.update(self.time_s, engaged, xc)

    def observe(
        self, force_n: np.ndarray, engaged_z: bool, saturated: bool, at_bound: np.ndarray
    ) -> None:
        """This cycle into the metrics trace (real-time: copies into preallocated arrays)."""
        self.trace.append(
            self.time_s, force_n, self.runner.phase.value, engaged_z, saturated, at_bound
        )

    def finish(self) -> str:
        """The task ran to its end: its metrics, and the message of the stop that follows."""
        self.active = False
        self.done = True
        phase = self.runner.phase.value
        metrics: dict[str, Any] = dict(self.trace.metrics(self._force_setpoint_n).as_dict())
        metrics["task_phase"] = phase
        metrics["cycles_not_kept"] = self.trace.not_kept  # past the trace's end: not in them
        self.metrics = metrics
        return f"task {phase}"

    def end_early(self) -> None:
        """A stop or a trip ended the task before its end (no metrics)."""
        self.active = False
