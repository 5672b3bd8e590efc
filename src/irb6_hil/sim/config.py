"""Plant section: the servo model, the environment and the force-sensor model.

The servo model is also what the closed-loop stability check assumes on the real robot, so it is
configured even when nothing is simulated.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from irb6_hil.config.base import Section

Triple = tuple[float, float, float]


class ServoConfig(Section):
    """How a commanded Cartesian velocity becomes motion, per axis.

    ``ideal``: the tool reaches the commanded position one sample later. ``lag``: the identified
    model of an old industrial servo (reference [E]): transport delay, first-order velocity lag,
    velocity and acceleration saturation.
    """

    model: Literal["ideal", "lag"] = "lag"
    tau_s: float = Field(default=0.025, gt=0.0, le=1.0, description="velocity lag time constant")
    delay_samples: int = Field(
        default=1, ge=0, le=10, description="transport delay in loop samples"
    )
    max_velocity_m_per_s: float = Field(
        default=0.75, gt=0.0, le=10.0, description="[E] tool speed limit"
    )
    max_acceleration_m_per_s2: float = Field(default=5.0, gt=0.0, le=1e6)


class EnvironmentConfig(Section):
    """A plane surface, unilateral spring-damper contact (eq 4) and Coulomb friction."""

    surface: Literal["flat", "incline"] = "flat"
    height_m: float = Field(default=0.0, ge=-5.0, le=5.0, description="surface height at y = 0")
    incline_deg: float = Field(default=0.0, ge=-30.0, le=30.0, description="rise along +y")
    stiffness_n_per_m: float = Field(default=1e5, gt=0.0, le=1e10, description="kE")
    damping_n_s_per_m: float = Field(default=0.0, ge=0.0, le=1e7, description="bE")
    friction_mu: float = Field(default=0.3, ge=0.0, le=2.0, description="kinetic Coulomb friction")
    friction_smoothing_m_per_s: float = Field(
        default=1e-3,
        gt=0.0,
        le=1.0,
        description="speed below which friction fades linearly to zero",
    )

    @model_validator(mode="after")
    def _incline_only_when_inclined(self) -> EnvironmentConfig:
        if self.surface == "flat" and self.incline_deg != 0.0:
            raise ValueError("incline_deg is set but surface is 'flat'")
        return self


class SensorModelConfig(Section):
    """Force-sensor imperfections: noise, quantisation (JR3 counts = FS/16384) and filter lag."""

    noise_std_n: float = Field(default=0.1, ge=0.0, le=1000.0)
    full_scale_n: Triple = (100.0, 100.0, 200.0)
    lag_cutoff_hz: float = Field(default=31.25, gt=0.0, le=1e4, description="JR3 filter3 cut-off")

    @model_validator(mode="after")
    def _positive(self) -> SensorModelConfig:
        if not all(0.0 < v <= 1e5 for v in self.full_scale_n):  # NaN fails too
            raise ValueError("full_scale_n must be in (0, 1e5] N on every axis")
        return self


class PlantConfig(Section):
    """Everything the simulator needs besides the controller."""

    # cartesian: one servo per Cartesian axis. joint: the whole chain through the inverse
    # Jacobian, five motor servos, encoders and forward kinematics.
    chain: Literal["cartesian", "joint"] = "cartesian"
    servo: ServoConfig = ServoConfig()
    environment: EnvironmentConfig = EnvironmentConfig()
    sensor: SensorModelConfig = SensorModelConfig()
    seed: int = Field(default=1, ge=0)


class StabilityConfig(Section):
    """Range of environment stiffness the closed loop must be stable for (checked at load)."""

    env_stiffness_min_n_per_m: float = Field(default=1e4, gt=0.0, le=1e10)
    env_stiffness_max_n_per_m: float = Field(default=1e6, gt=0.0, le=1e10)
    points: int = Field(default=25, ge=2, le=400)
    # Required 1 - max |eigenvalue|. Kept small on purpose: a slow but stable mode (the adaptation
    # converging over seconds on a soft surface) has |eigenvalue| close to 1 and is not a fault;
    # 1e-4 still demands that every mode decays with a time constant under about 80 s at 120 Hz.
    min_margin: float = Field(default=1e-4, ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _ordered(self) -> StabilityConfig:
        if self.env_stiffness_min_n_per_m > self.env_stiffness_max_n_per_m:
            raise ValueError("env_stiffness_min_n_per_m exceeds env_stiffness_max_n_per_m")
        return self
