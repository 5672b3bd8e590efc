"""The few per-cycle series a task's metrics need, kept in memory while the task runs.

Preallocated for the longest the task can take; when the task ends the daemon computes the same
metrics ``irb6-hil sim`` prints (``irb6_hil.metrics``) and puts them in its status. The move to
the start position is not part of the experiment: its cycles are not kept, and the kept cycles'
times count from its end, as ``irb6-hil sim``'s count from the approach.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.metrics import MetricsInput, PaperMetrics, compute_metrics
from irb6_hil.task.runner import Phase

FloatArray = npt.NDArray[np.float64]
MOVE_PHASE = Phase.MOVE.value


class TaskMetricsTrace:
    """Time, measured force, phase and contact of every cycle of one task run."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.time_s = np.zeros(capacity)
        self.force_n = np.zeros((capacity, 3))
        self.phase = np.full(capacity, "", dtype="<U8")
        self.engaged_z = np.zeros(capacity, dtype=bool)
        self.saturated = np.zeros(capacity, dtype=bool)
        self.at_bound = np.zeros((capacity, 3, 3), dtype=bool)  # f/kp/kd x axis
        self.count = 0
        self.not_kept = 0  # cycles past the capacity
        self._time_base_s = 0.0  # the last move cycle's time

    def clear(self) -> None:
        """Forget the previous task."""
        self.count = 0
        self.not_kept = 0
        self._time_base_s = 0.0

    def append(  # noqa: PLR0917 (one cycle's values, positional on the hot path)
        self,
        time_s: float,
        force_n: FloatArray,
        phase: str,
        engaged_z: bool,
        saturated: bool = False,
        at_bound: npt.NDArray[np.bool_] | None = None,
    ) -> None:
        """One cycle (per cycle; move cycles and cycles past the capacity are not kept).
        ``at_bound`` is the safety context's nine flags: f, kp, kd on x, y, z."""
        if phase == MOVE_PHASE:
            self._time_base_s = time_s
            return
        index = self.count
        if index >= self.capacity:
            self.not_kept += 1
            return
        self.time_s[index] = time_s - self._time_base_s
        self.force_n[index] = force_n
        self.phase[index] = phase
        self.engaged_z[index] = engaged_z
        self.saturated[index] = saturated
        if at_bound is not None:
            self.at_bound[index].flat[:] = at_bound
        self.count = index + 1

    def metrics(self, force_setpoint_z_n: float) -> PaperMetrics:
        """The paper metrics of the cycles kept (not real-time)."""
        return compute_metrics(self.metrics_input(force_setpoint_z_n))

    def metrics_input(self, force_setpoint_z_n: float) -> MetricsInput:
        """Copies of the cycles kept, as the metrics take them (not real-time)."""
        n = self.count
        return MetricsInput(
            time_s=self.time_s[:n].copy(),
            force_n=self.force_n[:n].copy(),
            force_setpoint_z_n=force_setpoint_z_n,
            phase=self.phase[:n].copy(),
            engaged_z=self.engaged_z[:n].copy(),
            sensor_saturated=self.saturated[:n].copy(),
            at_bound=self.at_bound[:n].copy(),
        )
