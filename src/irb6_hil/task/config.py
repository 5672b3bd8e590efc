"""Task section: the paper's contact task as phases with speeds and distances."""

from __future__ import annotations

from pydantic import Field

from irb6_hil.config.base import Section

Triple = tuple[float, float, float]


class TaskConfig(Section):
    """Move to the start position, approach along -z until contact, settle, slide along +y,
    retract.

    Positions are the tool position in the base frame. The force setpoint acts on z only; x and
    y stay in compliant motion (the impedance follows the path and yields to forces).
    """

    start_position_m: Triple = (0.75, -0.15, 0.72)
    move_speed_m_per_s: float = Field(
        default=0.050,
        gt=0.0,
        le=0.25,
        description="free-space move to start_position_m first; at most the 250 mm/s reduced speed",
    )
    move_ramp_s: float = Field(
        default=0.5, gt=0.0, le=5.0, description="speed ramp at both ends of each move segment"
    )
    move_tolerance_m: float = Field(
        default=0.001,
        gt=0.0,
        le=0.05,
        description="no move when the tool is this close to start_position_m (straight line)",
    )
    force_setpoint_n: float = Field(
        default=-40.0,
        lt=0.0,
        ge=-1000.0,
        description="fR,z; pushing down is < 0; below the force ceiling on z (checked where the"
        " whole configuration is composed)",
    )
    approach_speed_m_per_s: float = Field(default=0.020, gt=0.0, le=0.25)
    approach_max_distance_m: float = Field(
        default=0.1,
        gt=0.0,
        le=1.0,
        description="give up (task fails) after this far without contact",
    )
    settle_s: float = Field(default=2.5, ge=0.0, le=60.0)
    slide_speed_m_per_s: float = Field(default=0.100, gt=0.0, le=0.25)
    slide_distance_m: float = Field(default=0.3, gt=0.0, le=2.0)
    slide_ramp_s: float = Field(
        default=0.2, ge=0.0, le=5.0, description="speed ramp at slide start"
    )
    retract_speed_m_per_s: float = Field(default=0.020, gt=0.0, le=0.25)
    retract_distance_m: float = Field(default=0.02, gt=0.0, le=0.5)

    def longest_duration_s(self) -> float:
        """An upper bound on how long the task's phases take: the whole approach without
        contact, the settle, the slide with both speed ramps, the retract and 0.2 s for its
        stop (for preallocating per-cycle buffers)."""
        approach = self.approach_max_distance_m / self.approach_speed_m_per_s
        slide = self.slide_distance_m / self.slide_speed_m_per_s + 2.0 * self.slide_ramp_s
        retract = self.retract_distance_m / self.retract_speed_m_per_s + 0.2
        return approach + self.settle_s + slide + retract
