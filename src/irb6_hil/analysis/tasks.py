"""A run's tasks, one by one: where each starts and ends in the log, and its own paper metrics.

A daemon run can hold many tasks (a soak holds dozens); the run-wide metrics then take the impact
of the first task and mix the slides of all. Here a task is a stretch of consecutive cycles whose
logged task phase is not ``idle``: the daemon logs ``idle`` whenever no task is active, so a
stretch begins with a start and ends when the task finishes, is stopped or trips.

Each task's metrics are those the daemon puts in its status when the task ends
(``runtime.task_metrics``): the move to the start position left out and the time counted from its
end, or from the task's start when there is no move. The daemon's task clock sums the measured
periods and the log's clock is the deadlines, so the times differ by the wake-up jitter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from irb6_hil.analysis.loader import LogEvent
from irb6_hil.metrics import MetricsInput, PaperMetrics, compute_metrics

# task.runner.Phase's values, as logged (importing it would load the controller and numba; a test
# checks that the two agree)
IDLE_PHASE = "idle"
MOVE_PHASE = "move"


@dataclass(frozen=True)
class TaskRun:
    """One task of a run: rows ``first`` to ``stop - 1`` of the run's per-cycle table."""

    index: int  # 1, 2, ... in the order they ran
    first: int
    stop: int
    start_t: float  # log time (s since the run's first cycle) of its first and last cycle
    end_t: float
    last_phase: str  # the task phase it ended in (retract or done when it ran to the end)
    trips: tuple[str, ...]  # messages of the safety trips while it ran
    log_ends: bool  # still running in the log's last cycle (a killed daemon, a cut log)
    metrics: PaperMetrics

    def as_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {
            "index": self.index,
            "start_t": self.start_t,
            "end_t": self.end_t,
            "last_phase": self.last_phase,
            "trips": list(self.trips),
            "log_ends": self.log_ends,
            **self.metrics.as_dict(),
        }


def task_spans(phase: npt.NDArray[np.str_]) -> list[tuple[int, int]]:
    """(first, stop) of every stretch of consecutive non-idle phases."""
    active = np.concatenate(([False], phase != IDLE_PHASE, [False]))
    edges = np.flatnonzero(np.diff(active.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def task_series(
    series: MetricsInput, first: int, stop: int, setpoint_z: npt.NDArray[Any] | None = None
) -> MetricsInput:
    """One task's cycles as the daemon keeps them: move cycles out, time from the move's end
    (or from the cycle before the task's first, when there is no move). The force setpoint is
    the task's own, the logged z setpoint at its first engaged cycle (a task a start command
    named may differ from the configured one), else the run's."""
    phase = series.phase[first:stop]
    t = series.time_s
    moves = np.flatnonzero(phase == MOVE_PHASE)
    # The daemon's task clock reads one period at the task's first cycle, so time 0 is the cycle
    # before it, or the last move cycle. A log that starts inside a task (a simulator trace)
    # counts from its first cycle.
    base_index = first + int(moves[-1]) if moves.size else max(first - 1, 0)
    base = t[base_index]
    keep = np.flatnonzero(phase != MOVE_PHASE) + first
    force_setpoint_z_n = series.force_setpoint_z_n
    engaged = np.flatnonzero(series.engaged_z[first:stop]) + first
    if setpoint_z is not None and engaged.size:
        force_setpoint_z_n = float(setpoint_z[engaged[0]])
    return MetricsInput(
        time_s=t[keep] - base,
        force_n=series.force_n[keep],
        force_setpoint_z_n=force_setpoint_z_n,
        phase=series.phase[keep],
        engaged_z=series.engaged_z[keep],
        sensor_saturated=None if series.sensor_saturated is None else series.sensor_saturated[keep],
        force_true_n=None if series.force_true_n is None else series.force_true_n[keep],
        at_bound=None if series.at_bound is None else series.at_bound[keep],
        surface_normal=series.surface_normal,
    )


def split_tasks(
    series: MetricsInput, trips: list[LogEvent], setpoint_z: npt.NDArray[Any] | None = None
) -> list[TaskRun]:
    """Every task of a run, with its metrics (against each task's own force setpoint where the
    logged z setpoint ``setpoint_z`` is given) and the trips that fell while it ran."""
    t = series.time_s
    period = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    tasks = []
    for index, (first, stop) in enumerate(task_spans(series.phase), start=1):
        start_t, end_t = float(t[first]), float(t[stop - 1])
        # A trip ends the task: it lands in the task's last cycle or in the one after.
        inside = tuple(e.message for e in trips if start_t <= e.t <= end_t + 1.5 * period)
        tasks.append(
            TaskRun(
                index=index,
                first=first,
                stop=stop,
                start_t=start_t,
                end_t=end_t,
                last_phase=str(series.phase[stop - 1]),
                trips=inside,
                log_ends=stop == t.size,
                metrics=compute_metrics(task_series(series, first, stop, setpoint_z)),
            )
        )
    return tasks
