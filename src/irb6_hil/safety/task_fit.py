"""Does a task fit the safety limits? Checked where a configuration is composed and again when a
task arrives at run time (``start TASK.yaml``): a task that pushes harder than the force ceiling,
or moves outside the workspace, would trip instead of running.

Every problem names the key path it is about, so a loader's message reads ``file: key: why``.
"""

from __future__ import annotations

from collections.abc import Iterator

from irb6_hil.config.problems import Problem
from irb6_hil.safety.config import Box, SafetyConfig
from irb6_hil.task.config import TaskConfig

X, Y, Z = 0, 1, 2


def task_problems(task: TaskConfig, safety: SafetyConfig) -> list[Problem]:
    """Why ``task`` does not fit ``safety`` (setpoint above the ceiling, moves outside the
    workspace); empty when it fits. Also for a task given at run time (``start TASK.yaml``)."""
    return [*_setpoint_below_ceiling(task, safety), *_task_in_workspace(task, safety)]


def _setpoint_below_ceiling(task: TaskConfig, safety: SafetyConfig) -> Iterator[Problem]:
    ceiling = safety.force_ceiling_n
    setpoint = task.force_setpoint_n
    if abs(setpoint) >= ceiling[Z]:
        yield Problem(
            ("task", "force_setpoint_n"),
            f"|{setpoint:g}| N is not below the force ceiling on z"
            f" (safety.force_ceiling_n.2 = {ceiling[Z]:g} N): the task would trip it",
            setpoint,
        )


def _task_in_workspace(task: TaskConfig, safety: SafetyConfig) -> Iterator[Problem]:
    """The task's extreme points: its start, the end of the slide (+y), the lowest commanded point
    of the approach (start - approach_max_distance_m on z) and the top of the retract."""
    start = task.start_position_m
    slide_end = (start[X], start[Y] + task.slide_distance_m, start[Z])
    top = (start[X], start[Y], start[Z] + task.retract_distance_m)
    bottom = (start[X], start[Y], start[Z] - task.approach_max_distance_m)
    checks = (
        (("task", "start_position_m"), start, ("workspace_measured", "workspace_commanded")),
        (("task", "slide_distance_m"), slide_end, ("workspace_measured", "workspace_commanded")),
        (("task", "retract_distance_m"), top, ("workspace_measured", "workspace_commanded")),
        # the measured tool stops on the surface; only the command goes this deep
        (("task", "approach_max_distance_m"), bottom, ("workspace_commanded",)),
    )
    for loc, point, boxes in checks:
        for name in boxes:
            box: Box = getattr(safety, name)
            if not _inside(point, box):
                yield Problem(
                    loc,
                    f"the task reaches {point_text(point)}, outside safety.{name}"
                    f" (min_m {point_text(box.min_m)}, max_m {point_text(box.max_m)})",
                    list(point),
                )
                if point is start:
                    return  # every other point derives from the start: one message is enough
                break


def _inside(point: tuple[float, float, float], box: Box) -> bool:
    return all(lo <= v <= hi for v, lo, hi in zip(point, box.min_m, box.max_m, strict=True))


def point_text(point: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in point) + ")"
