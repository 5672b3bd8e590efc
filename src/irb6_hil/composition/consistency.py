"""Checks that span sections, run where the whole configuration is composed (``Irb6Config``).

Each section checks its own numbers; these check them against each other, where one section's
value only makes sense given another's:
- a force ceiling the sensor cannot measure (above its full scale) never trips;
- a workspace box the tool cannot reach says nothing about where it may go;
- a task that leaves the workspace, or pushes harder than the ceiling, trips instead of running
  (``safety.task_fit``, which the cycle runs on a task given at run time too);
- a fault aimed at a motor axis the robot does not have crashes the simulated drive.
Every problem names the key path it is about, so the loader's message reads ``file: key: why``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING

from irb6_hil.config.problems import Problem
from irb6_hil.safety.task_fit import X, Y, Z, point_text, task_problems
from irb6_hil.sim.faults import motor_target_problem

if TYPE_CHECKING:
    from irb6_hil.composition.schema import Irb6Config
    from irb6_hil.safety.config import Box

CAN_ACTUATORS = frozenset({"can", "socketcan"})


def problems(config: Irb6Config) -> list[Problem]:
    """Every cross-section inconsistency of ``config``, in a stable order."""
    return [
        *_force_ceiling(config),
        *_workspace_reach(config),
        *task_problems(config.task, config.safety),
        *_fault_targets(config),
    ]


def _force_ceiling(config: Irb6Config) -> Iterator[Problem]:
    ceiling = config.safety.force_ceiling_n
    full_scale = config.drivers.sensor.full_scale
    for axis in (X, Y, Z):
        if ceiling[axis] > full_scale[axis]:
            yield Problem(
                ("safety", "force_ceiling_n", axis),
                f"{ceiling[axis]:g} N is above the sensor's full scale on {'xyz'[axis]}"
                f" (drivers.sensor.full_scale.{axis} = {full_scale[axis]:g} N): a force the"
                " sensor cannot measure can never trip the ceiling",
                ceiling[axis],
            )


def reach_m(config: Irb6Config) -> float:
    """The farthest the tool tip can be from the shoulder: both arms and the wrist in a line."""
    geometry = config.robot.geometry
    return geometry.lower_arm_m + geometry.upper_arm_m + geometry.wrist_to_tip_m


def _workspace_reach(config: Irb6Config) -> Iterator[Problem]:
    shoulder = (0.0, 0.0, config.robot.geometry.base_height_m)
    reach = reach_m(config)
    for name in ("workspace_measured", "workspace_commanded"):
        box: Box = getattr(config.safety, name)
        corners = [
            (x, y, z)
            for x in (box.min_m[X], box.max_m[X])
            for y in (box.min_m[Y], box.max_m[Y])
            for z in (box.min_m[Z], box.max_m[Z])
        ]
        farthest = max(corners, key=lambda corner: math.dist(corner, shoulder))
        distance = math.dist(farthest, shoulder)
        if distance > reach:
            yield Problem(
                ("safety", name),
                f"corner {point_text(farthest)} is {distance:.3f} m from the shoulder, beyond the"
                f" robot's reach of {reach:.3f} m (robot.geometry: lower_arm_m + upper_arm_m +"
                " wrist to tool tip)",
                {"min_m": list(box.min_m), "max_m": list(box.max_m)},
            )


def motor_axes(config: Irb6Config) -> int:
    """Motor axes a fault may name: the robot's, and no more than the CAN drives configured."""
    axes = len(config.robot.motors.gear_ratio)
    if config.drivers.actuator in CAN_ACTUATORS:
        axes = min(axes, len(config.drivers.can.node_ids))
    return axes


def _fault_targets(config: Irb6Config) -> Iterator[Problem]:
    axes = motor_axes(config)
    nodes = config.drivers.can.node_ids if config.drivers.actuator in CAN_ACTUATORS else None
    for index, fault in enumerate(config.faults):
        message = motor_target_problem(fault, axes, nodes)
        if message:
            yield Problem(("faults", index, "target"), message, fault.target)
