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
        self._normal = (0.0, -math.sin(angle), math.cos(angle))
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
        """Force the tool exerts on the environment (base frame, N).

        Plain float arithmetic: three-element numpy operations cost more than they compute.
        """
        _, ny, nz = self._normal
        _, y, z = position_m.tolist()
        depth = -(ny * y + nz * (z - self.height_m - self.offset_m))
        if depth <= 0.0:
            return np.zeros(3)
        vx, vy, vz = velocity_m_per_s.tolist()
        normal_speed = ny * vy + nz * vz
        # Unilateral: the surface pushes but never pulls, even while the tool withdraws quickly.
        normal_force = max(self.stiffness * depth - self.damping * normal_speed, 0.0)
        fx, fy, fz = 0.0, -ny * normal_force, -nz * normal_force
        tx, ty, tz = vx, vy - normal_speed * ny, vz - normal_speed * nz
        speed = math.sqrt(tx * tx + ty * ty + tz * tz)
        if speed > 0.0 and self.mu > 0.0:
            # Coulomb friction along the sliding direction, faded linearly below a small speed so
            # that a tool at rest sees no chattering force.
            gain = self.mu * normal_force * min(speed / self._v_smooth, 1.0) / speed
            fx, fy, fz = fx + gain * tx, fy + gain * ty, fz + gain * tz
        return np.array((fx, fy, fz))
