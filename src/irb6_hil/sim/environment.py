"""The environment: a plane surface with unilateral spring-damper contact and Coulomb friction.

Forces are those the tool exerts on the environment, in the base frame (z up): pressing down on a
table gives Fz < 0, and sliding along +y gives a friction force along +y (eq 4 and DESIGN.md).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.sim.config import EnvironmentConfig

FloatArray = npt.NDArray[np.float64]


class Environment:
    """A plane z = height + y tan(incline), pushed into from above."""

    def __init__(self, config: EnvironmentConfig) -> None:
        angle = math.radians(config.incline_deg)
        # Outward unit normal of the surface (pointing into free space).
        self.normal = np.array([0.0, -math.sin(angle), math.cos(angle)])
        self.height_m = config.height_m
        self.incline_rad = angle
        self.stiffness = config.stiffness_n_per_m
        self.damping = config.damping_n_s_per_m
        self.mu = config.friction_mu
        self._v_smooth = config.friction_smoothing_m_per_s
        self.offset_m = 0.0  # shifts the surface along z (fault injection: steps and drops)

    def surface_height(self, y_m: float) -> float:
        """Height of the surface at ``y_m`` including any injected offset."""
        return self.height_m + self.offset_m + y_m * math.tan(self.incline_rad)

    def penetration(self, position_m: FloatArray) -> float:
        """Depth of the tool below the surface along the normal (negative in free space)."""
        point_on_plane_z = self.height_m + self.offset_m
        relative = position_m - np.array([0.0, 0.0, point_on_plane_z])
        return -float(self.normal @ relative)

    def force(self, position_m: FloatArray, velocity_m_per_s: FloatArray) -> FloatArray:
        """Force the tool exerts on the environment (base frame, N)."""
        depth = self.penetration(position_m)
        if depth <= 0.0:
            return np.zeros(3)
        normal_speed_in = -float(self.normal @ velocity_m_per_s)
        # Unilateral: the surface pushes but never pulls, even while the tool withdraws quickly.
        normal_force = max(self.stiffness * depth + self.damping * normal_speed_in, 0.0)
        force = -self.normal * normal_force
        tangential = velocity_m_per_s - (self.normal @ velocity_m_per_s) * self.normal
        speed = float(np.linalg.norm(tangential))
        if speed > 0.0 and self.mu > 0.0:
            # Coulomb friction along the sliding direction, faded linearly below a small speed so
            # that a tool at rest sees no chattering force.
            scale = min(speed / self._v_smooth, 1.0)
            force = force + self.mu * normal_force * scale * tangential / speed
        return force
