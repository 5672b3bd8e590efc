"""Recovery from a force trip: the ``recover`` command's checks and its motion.

A force_ceiling (or force_rate) trip in contact stops with category 0: the drives are off and the
tool stays pressed into the surface, so the cause persists and ``reset`` is refused. ``recover``
is the way out an integrator expects (ABB's collision recovery backs the tool off to relieve the
residual force): accepted only in FAULT when a force trip is latched, the force is still above
the ceiling and every other latched trip's cause is gone. It enables the drives and moves the tool
in a straight line away from the contact, along the axis of the largest force component, against
it (+z for a table pressed from above: the normal force exceeds the friction it causes, so the tool
is lifted, never dragged along the surface), at ``recovery_speed_m_per_s``.
The normal pipeline runs on every cycle, with only two things relaxed (``LimitPipeline.
begin_recovery``): the force ceiling becomes the force at the start plus a margin, and a saturated
sensor passes. It ends as soon as the force on every axis is below the contact-off threshold (a
controlled stop, the drives off again, the fault still latched: ``reset`` now clears it), or trips
``recovery_failed`` when the tool has moved ``recovery_distance_m`` without that.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from irb6_hil.errors import SafetyTrip
from irb6_hil.safety import reasons
from irb6_hil.safety.config import SafetyConfig
from irb6_hil.safety.context import FloatArray

_AXES = "xyz"


def recovery_refusal(
    state: str, latched: Sequence[SafetyTrip], check: Callable[[str], str | None]
) -> str | None:
    """Why ``recover`` is refused now, or None when it may begin.

    ``state`` is the supervisor's state, ``latched`` its latched trips and ``check`` the reset
    check (a message while the cause of a reason persists).
    """
    if state == "RECOVERING":
        return "a recovery is in progress"
    if state == "STOPPING":
        return "a stop is in progress (recover once it has ended in FAULT)"
    if state != "FAULT":
        return f"no fault is latched ({state}); recover backs the tool off after a force trip"
    forced = [trip.reason for trip in latched if trip.reason in reasons.FORCE_REASONS]
    if not forced:
        first = latched[0].reason if latched else "none"
        return (
            f"the latched fault ({first}) is not force-caused; recover backs the tool off after"
            " force_ceiling or force_rate only: reset once its cause is gone"
        )
    if check(reasons.FORCE_CEILING) is None:
        return f"the force is below the ceiling again (the cause of {forced[0]} is gone): reset"
    for trip in latched:
        if trip.reason in reasons.FORCE_REASONS:
            continue
        why = check(trip.reason)
        if why:
            return f"the cause of {trip.reason} persists: {why}"
    return None


class RecoveryMotion:
    """The straight path of one recovery and its end conditions; ``update`` runs every cycle."""

    def __init__(self, config: SafetyConfig, release_n: float) -> None:
        self._speed = config.recovery_speed_m_per_s
        self._distance = config.recovery_distance_m
        self._category = config.categories.recovery_failed
        self._release = release_n
        self._anchor = np.zeros(3)
        self._direction = np.zeros(3)
        self._axis = 2
        self._travelled = 0.0  # along the path, m
        self.moved_m = 0.0  # measured tool, straight line from the start, m
        self.target = np.zeros(3)  # this cycle's path position, m
        self.velocity = np.zeros(3)  # this cycle's path velocity, m/s

    def begin(self, position_m: FloatArray, force_n: FloatArray) -> str:
        """Start from ``position_m`` against the largest force component; returns
        the direction as text ("+z"). Between cycles."""
        axis = int(np.argmax(np.abs(force_n)))
        sign = -math.copysign(1.0, float(force_n[axis]))
        self._direction[:] = 0.0
        self._direction[axis] = sign
        self._axis = axis
        self._anchor[:] = position_m
        self.target[:] = position_m
        self.velocity[:] = 0.0
        self._travelled = 0.0
        self.moved_m = 0.0
        return f"{'+' if sign > 0 else '-'}{_AXES[axis]}"

    @property
    def speed_m_per_s(self) -> float:
        """The configured recovery speed."""
        return self._speed

    @property
    def distance_m(self) -> float:
        """The configured longest recovery."""
        return self._distance

    def update(self, position_m: FloatArray, force_n: FloatArray, dt: float) -> bool:
        """One cycle: True once the force is relieved (every axis below the contact-off
        threshold); otherwise the path advances (``target``, ``velocity``). Raises SafetyTrip
        (recovery_failed) when the tool has moved the whole distance first. Real-time."""
        self.moved_m = float(np.linalg.norm(position_m - self._anchor))
        if float(np.max(np.abs(force_n))) < self._release:
            self.velocity[:] = 0.0
            return True
        if self.moved_m >= self._distance:
            raise SafetyTrip(
                reasons.RECOVERY_FAILED,
                self._category,
                f"recovery moved {self.moved_m * 1e3:.1f} mm (limit {self._distance * 1e3:.1f} mm)"
                f" and |F| = {float(np.max(np.abs(force_n))):.1f} N is still not below"
                f" {self._release:.1f} N",
            )
        # Constant speed, no ramp: 5 mm/s is far below what the acceleration limit passes in one
        # cycle. The path leads the tool by the servo lag; the trip above bounds the distance.
        # Only the error along the direction is corrected: pulling the tool back across the
        # surface to where it stood (it may coast after a category 0 stop) would drag it there.
        self._travelled += self._speed * dt
        axis = self._axis
        self.target[:] = position_m
        self.target[axis] = self._anchor[axis] + self._direction[axis] * self._travelled
        np.multiply(self._direction, self._speed, out=self.velocity)
        return False
