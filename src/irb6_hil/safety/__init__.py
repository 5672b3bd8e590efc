"""Safety: the limit pipeline every command passes, the supervisor, stop categories, reason codes.

Typical use in the loop (see ``Supervisor.guard``)::

    pipeline = build_pipeline(config.safety, joint_lower_rad=..., joint_upper_rad=...,
                              motor_speed_limit_rad_per_s=...)
    supervisor = Supervisor(config.safety, pipeline)
    ctx = SafetyContext.zeros(n_joints)
    ...  # every cycle: fill ctx, then
    command = supervisor.guard(ctx)  # send command.motor_velocity, supervisor.drives_enabled
"""

from __future__ import annotations

from irb6_hil.safety import reasons
from irb6_hil.safety.config import Box, SafetyConfig, StopCategories
from irb6_hil.safety.context import MotionCommand, SafetyContext
from irb6_hil.safety.events import EventQueue, SafetyEvent
from irb6_hil.safety.limits import Limit
from irb6_hil.safety.pipeline import LimitPipeline, build_pipeline
from irb6_hil.safety.supervisor import (
    CommandRefused,
    SafetyRecord,
    StopCategory,
    Supervisor,
    SupervisorState,
)

__all__ = [
    "Box",
    "CommandRefused",
    "EventQueue",
    "Limit",
    "LimitPipeline",
    "MotionCommand",
    "SafetyConfig",
    "SafetyContext",
    "SafetyEvent",
    "SafetyRecord",
    "StopCategories",
    "StopCategory",
    "Supervisor",
    "SupervisorState",
    "build_pipeline",
    "reasons",
]
