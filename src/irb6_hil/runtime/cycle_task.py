"""The task a ``start`` began, as the data path runs it: the task runner, the task's own clock, and
the trace its metrics come from when it ends."""

from __future__ import annotations

from typing import Any

import numpy as np

from irb6_hil.control.controller import ControlSetpoint
from irb6_hil.runtime.task_metrics import TaskMetricsTrace
from irb6_hil.task.config import TaskConfig
from irb6_hil.task.runner import TaskRunner


class TaskSession:
    """One task run at a time; ``active`` from ``begin`` until it finishes or a stop ends it."""

    def __init__(self, task: TaskConfig, trace_capacity: int, force_setpoint_n: float) -> None:
        self.runner = TaskRunner(task)
        self.trace = TaskMetricsTrace(trace_capacity)
        # The metrics compare against the configured task's setpoint.
        self._force_setpoint_n = force_setpoint_n
        self.time_s = 0.0
        self.active = False
        self.done = False
        self.metrics: dict[str, Any] | None = None  # the last finished task's

    @property
    def phase(self) -> str:
        """The runner's phase while a task runs, else "idle"."""
        return self.runner.phase.value if self.active else "idle"

    def load(self, task: TaskConfig) -> None:
        """Run ``task`` from the next ``begin`` on (a start command that names its task)."""
        self.runner = TaskRunner(task)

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
        self.metrics = metrics
        return f"task {phase}"

    def end_early(self) -> None:
        """A stop or a trip ended the task before its end (no metrics)."""
        self.active = False
