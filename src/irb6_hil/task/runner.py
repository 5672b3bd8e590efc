"""The contact task as a small phase machine producing the controller's setpoint each cycle.

Phases: move (from wherever the tool is to the configured start position, in free space: first
straight up to the start height when the tool is below it, so that it is never dragged across the
surface, then along a straight line; a trapezoidal speed profile on each segment; skipped when the
tool is already within ``move_tolerance_m``) -> approach (descend along -z at the approach speed
with force control armed on z) -> settle (at first contact; hold) -> slide (along +y: speed ramp
and cruise) -> brake (the speed ramp down at the end of the slide, still in force control) ->
retract (force control released, rise along +z) -> done. Splitting brake from slide keeps
"sliding" metrics to the constant-speed motion the paper's figures show. An approach that travels
its maximum distance without contact ends in ``failed``.
"""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.control.controller import ControlSetpoint
from irb6_hil.task.config import TaskConfig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

Z = 2
Y = 1


class Phase(enum.StrEnum):
    """Task phases, as logged and reported in status."""

    IDLE = "idle"
    MOVE = "move"
    APPROACH = "approach"
    SETTLE = "settle"
    SLIDE = "slide"
    BRAKE = "brake"
    RETRACT = "retract"
    DONE = "done"
    FAILED = "failed"


FORCE_PHASES = frozenset({Phase.APPROACH, Phase.SETTLE, Phase.SLIDE, Phase.BRAKE})


def trapezoid_profile(
    elapsed_s: float, distance_m: float, speed: float, ramp_s: float
) -> tuple[float, float]:
    """Position and velocity along a trapezoidal speed profile (ramp up, cruise, ramp down)."""
    if ramp_s <= 0.0:
        travelled = min(speed * elapsed_s, distance_m)
        return travelled, speed if travelled < distance_m else 0.0
    ramp_s = min(ramp_s, distance_m / speed)  # a short move never reaches full speed
    accel = speed / ramp_s
    cruise_s = (distance_m - speed * ramp_s) / speed
    if elapsed_s < ramp_s:
        return 0.5 * accel * elapsed_s**2, accel * elapsed_s
    if elapsed_s < ramp_s + cruise_s:
        t = elapsed_s - ramp_s
        return 0.5 * speed * ramp_s + speed * t, speed
    t = elapsed_s - ramp_s - cruise_s
    if t < ramp_s:
        start = 0.5 * speed * ramp_s + speed * cruise_s
        return start + speed * t - 0.5 * accel * t**2, speed - accel * t
    return distance_m, 0.0


def move_profile(
    elapsed_s: float, distance_m: float, speed: float, accel: float
) -> tuple[float, float]:
    """Position and velocity of a rest-to-rest move at constant acceleration ``accel`` up to
    ``speed``; a move too short to reach it peaks lower (a triangle), so the acceleration never
    exceeds ``accel`` whatever the distance."""
    ramp_s = speed / accel
    if distance_m < speed * ramp_s:
        ramp_s = math.sqrt(distance_m / accel)
        speed = accel * ramp_s
    cruise_s = (distance_m - speed * ramp_s) / speed
    if elapsed_s < ramp_s:
        return 0.5 * accel * elapsed_s**2, accel * elapsed_s
    if elapsed_s < ramp_s + cruise_s:
        return 0.5 * speed * ramp_s + speed * (elapsed_s - ramp_s), speed
    t = elapsed_s - ramp_s - cruise_s
    if t < ramp_s:
        return distance_m - 0.5 * accel * (ramp_s - t) ** 2, accel * (ramp_s - t)
    return distance_m, 0.0


@dataclass(frozen=True, slots=True)
class Segment:
    """One straight free-space move: from ``start``, ``length_m`` along the unit vector ``unit``."""

    start: FloatArray
    end: FloatArray
    unit: FloatArray
    length_m: float


def plan_move(here: FloatArray, start: FloatArray, tolerance_m: float) -> tuple[Segment, ...]:
    """The move from ``here`` to ``start``: straight up to the start height first when the tool is
    below it, then straight to ``start``; segments shorter than ``tolerance_m`` are left out (none
    at all when ``here`` is that close to ``start``)."""
    points = [np.array(here, dtype=np.float64)]
    if here[Z] < start[Z] - tolerance_m:
        points.append(np.array([here[0], here[1], start[Z]]))
    points.append(np.array(start, dtype=np.float64))
    segments = []
    for a, b in itertools.pairwise(points):
        length = float(np.linalg.norm(b - a))
        if length >= tolerance_m:
            segments.append(Segment(a, b, (b - a) / length, length))
    return tuple(segments)


class TaskRunner:
    """Turns elapsed time and the contact state into setpoints; ``update`` runs every cycle."""

    def __init__(self, config: TaskConfig) -> None:
        self.config = config
        self.setpoint = ControlSetpoint()
        self.phase = Phase.IDLE
        self.contact_time_s: float | None = None
        self._phase_start_s = 0.0
        self._anchor = np.zeros(3)  # where the current phase's path starts
        self._slide_start_s = 0.0
        self._segments: tuple[Segment, ...] = ()
        self._segment = 0
        self._move_accel = config.move_speed_m_per_s / config.move_ramp_s
        ramp = min(config.slide_ramp_s, config.slide_distance_m / config.slide_speed_m_per_s)
        # The slide profile starts its ramp down at this time after the slide began.
        self._brake_at_s = config.slide_distance_m / config.slide_speed_m_per_s
        if config.slide_ramp_s > 0.0:
            self._brake_at_s = ramp + (
                config.slide_distance_m - config.slide_speed_m_per_s * ramp
            ) / (config.slide_speed_m_per_s)

    def start(self, time_s: float, position_m: FloatArray | None = None) -> None:
        """Begin the task with the tool at ``position_m`` (the configured start position by
        default): the move to the start position, or the approach from ``position_m`` when it is
        within ``move_tolerance_m`` of it."""
        start = np.asarray(self.config.start_position_m, dtype=np.float64)
        here = start if position_m is None else np.asarray(position_m, dtype=np.float64)
        sp = self.setpoint
        sp.path_position[:] = here
        sp.path_velocity[:] = 0.0
        sp.force_axes[:] = False
        sp.force_setpoint[:] = 0.0
        self.contact_time_s = None
        self._segments = plan_move(here, start, self.config.move_tolerance_m)
        self._segment = 0
        if self._segments:
            self._enter(Phase.MOVE, time_s)
        else:
            self._begin_approach(time_s, here)

    def _begin_approach(self, time_s: float, position_m: FloatArray) -> None:
        self._anchor = np.array(position_m, dtype=np.float64)
        sp = self.setpoint
        sp.path_position[:] = self._anchor
        sp.path_velocity[:] = 0.0
        sp.force_axes[:] = False
        sp.force_axes[Z] = True
        sp.force_setpoint[:] = 0.0
        sp.force_setpoint[Z] = self.config.force_setpoint_n
        self._enter(Phase.APPROACH, time_s)

    def _move(self, time_s: float, elapsed: float) -> None:
        """One cycle of the move: along the current segment, then the next, then the approach."""
        segment = self._segments[self._segment]
        cfg = self.config
        distance, speed = move_profile(
            elapsed, segment.length_m, cfg.move_speed_m_per_s, self._move_accel
        )
        sp = self.setpoint
        np.multiply(segment.unit, distance, out=sp.path_position)
        sp.path_position += segment.start
        np.multiply(segment.unit, speed, out=sp.path_velocity)
        if distance < segment.length_m:
            return
        sp.path_position[:] = segment.end
        sp.path_velocity[:] = 0.0
        self._segment += 1
        if self._segment < len(self._segments):
            self._enter(Phase.MOVE, time_s)  # the next segment starts from rest
        else:
            self._begin_approach(time_s, segment.end)

    @property
    def finished(self) -> bool:
        """True once the task has reached its end (successfully or not)."""
        return self.phase in (Phase.DONE, Phase.FAILED)

    def _enter(self, phase: Phase, time_s: float) -> None:
        self.phase = phase
        self._phase_start_s = time_s

    def update(self, time_s: float, engaged: BoolArray, commanded: FloatArray) -> ControlSetpoint:
        """Advance the phase machine by one cycle.

        ``engaged`` says which axes are in force contact; ``commanded`` is the controller's last
        xC, where the retract starts from.
        """
        cfg = self.config
        sp = self.setpoint
        elapsed = time_s - self._phase_start_s
        if self.phase is Phase.MOVE:
            self._move(time_s, elapsed)
        elif self.phase is Phase.APPROACH:
            if engaged[Z]:
                self.contact_time_s = time_s
                self._anchor[:] = sp.path_position
                sp.path_velocity[:] = 0.0
                self._enter(Phase.SETTLE, time_s)
            else:
                travelled = cfg.approach_speed_m_per_s * elapsed
                if travelled > cfg.approach_max_distance_m:
                    sp.force_axes[:] = False
                    sp.path_velocity[:] = 0.0
                    self._enter(Phase.FAILED, time_s)
                else:
                    sp.path_position[Z] = self._anchor[Z] - travelled
                    sp.path_velocity[Z] = -cfg.approach_speed_m_per_s
        elif self.phase is Phase.SETTLE:
            if elapsed >= cfg.settle_s:
                self._anchor[:] = sp.path_position
                self._enter(Phase.SLIDE, time_s)
        elif self.phase in (Phase.SLIDE, Phase.BRAKE):
            if self.phase is Phase.SLIDE:
                elapsed = time_s - self._phase_start_s
            else:
                elapsed = time_s - self._slide_start_s
            distance, speed = trapezoid_profile(
                elapsed, cfg.slide_distance_m, cfg.slide_speed_m_per_s, cfg.slide_ramp_s
            )
            sp.path_position[Y] = self._anchor[Y] + distance
            sp.path_velocity[Y] = speed
            if self.phase is Phase.SLIDE and elapsed >= self._brake_at_s:
                self._slide_start_s = self._phase_start_s
                self._enter(Phase.BRAKE, time_s)
            if distance >= cfg.slide_distance_m:
                sp.path_velocity[:] = 0.0
                sp.force_axes[:] = False
                sp.force_setpoint[:] = 0.0
                # Rise from where the tool is commanded now; the controller re-bases its filter
                # on this path when force control ends, so xC stays continuous.
                self._anchor[:] = sp.path_position
                self._anchor[Z] = commanded[Z]
                sp.path_position[Z] = commanded[Z]
                self._enter(Phase.RETRACT, time_s)
        elif self.phase is Phase.RETRACT:
            distance, speed = trapezoid_profile(
                elapsed, cfg.retract_distance_m, cfg.retract_speed_m_per_s, 0.1
            )
            sp.path_position[Z] = self._anchor[Z] + distance
            sp.path_velocity[Z] = speed
            if distance >= cfg.retract_distance_m:
                sp.path_velocity[:] = 0.0
                self._enter(Phase.DONE, time_s)
        return sp
