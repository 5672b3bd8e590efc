"""The contact task as a small phase machine producing the controller's setpoint each cycle.

Phases: approach (descend along -z at the approach speed with force control armed on z) ->
settle (at first contact; hold) -> slide (along +y: speed ramp and cruise) -> brake (the speed
ramp down at the end of the slide, still in force control) -> retract (force control released,
rise along +z) -> done. Splitting brake from slide keeps "sliding" metrics to the constant-speed
motion the paper's figures show. An approach that travels its maximum distance without
contact ends in ``failed``.
"""

from __future__ import annotations

import enum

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
        ramp = min(config.slide_ramp_s, config.slide_distance_m / config.slide_speed_m_per_s)
        # The slide profile starts its ramp down at this time after the slide began.
        self._brake_at_s = config.slide_distance_m / config.slide_speed_m_per_s
        if config.slide_ramp_s > 0.0:
            self._brake_at_s = ramp + (
                config.slide_distance_m - config.slide_speed_m_per_s * ramp
            ) / (config.slide_speed_m_per_s)

    def start(self, time_s: float, position_m: FloatArray | None = None) -> None:
        """Begin the approach from ``position_m`` (the configured start position by default)."""
        start = np.asarray(self.config.start_position_m if position_m is None else position_m)
        self._anchor = start.astype(np.float64).copy()
        self.setpoint.path_position[:] = self._anchor
        self.setpoint.path_velocity[:] = 0.0
        self.setpoint.force_axes[:] = False
        self.setpoint.force_axes[Z] = True
        self.setpoint.force_setpoint[:] = 0.0
        self.setpoint.force_setpoint[Z] = self.config.force_setpoint_n
        self.contact_time_s = None
        self._enter(Phase.APPROACH, time_s)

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
        if self.phase is Phase.APPROACH:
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
