"""Robot section of the configuration (issue 3 fills this in: the IRb 6 description)."""

from __future__ import annotations

from irb6_hil.config.base import Section


class RobotConfig(Section):
    """Kinematics, gearing and limits of the robot. Placeholder until issue 3 defines the fields."""
