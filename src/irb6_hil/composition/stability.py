"""The stability check of a configuration as it will run: the controller's loop composed with the
servo, the position loop and the force sensor of the whole configuration.

Two questions, both answered from :mod:`irb6_hil.control.stability`'s linearised loop:

* the configured range ``stability.env_stiffness_*``: every surface the user says the robot may
  meet must give a stable contact (docs/design.md: check-config refuses a configuration that
  fails);
* the plant's own stiffness ``plant.environment.stiffness_n_per_m`` when the plant is simulated:
  the run that ``sim`` (or a daemon on simulated drives) is about to make must be stable too.

The largest stable kE for the given gains and servo is searched for above the range's lower end,
so the report says how far the range could go. This module sits in the layer that composes the
whole configuration (with ``commands``): ``control`` sees only its own section and plain numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irb6_hil.composition.schema import Irb6Config
from irb6_hil.control.stability import (
    AxisLoop,
    LoopPlant,
    Mode,
    StiffnessCheck,
    check_stiffness,
    eq21_limit,
    time_constant_s,
)
from irb6_hil.errors import StabilityError

# Actuator backends whose plant is the simulator (in this process, or the bus peer on vcan).
SIMULATED_ACTUATORS = ("sim-daq",)
CAN_ACTUATORS = ("can", "socketcan")


def loop_plant(config: Irb6Config) -> LoopPlant:
    """The plain numbers the linearised loop needs from the plant and robot sections."""
    servo = config.plant.servo
    return LoopPlant(
        servo_ideal=servo.model == "ideal",
        servo_tau_s=servo.tau_s,
        servo_delay_samples=servo.delay_samples,
        position_gain_per_s=config.robot.position_loop.position_gain_per_s,
        sensor_lag_cutoff_hz=config.plant.sensor.lag_cutoff_hz,
        env_damping_n_s_per_m=config.plant.environment.damping_n_s_per_m,
    )


def plant_is_simulated(config: Irb6Config) -> bool:
    """True when the run's plant is the simulator, so ``plant.environment`` is the surface met."""
    drivers = config.drivers
    if drivers.actuator in SIMULATED_ACTUATORS:
        return True
    can = drivers.can
    virtual = can.in_process_peer or can.interface == "virtual" or can.channel.startswith("vcan")
    return drivers.actuator in CAN_ACTUATORS and virtual


def _mode_text(mode: Mode, dt_s: float) -> str:
    tau = time_constant_s(mode.radius, dt_s)
    decay = f"decays in {tau:.3g} s" if math.isfinite(tau) else "grows"
    return f"margin {mode.margin:.5f} ({decay}): {mode.name}"


@dataclass(frozen=True, slots=True)
class ConfigStability:
    """Eq (21), the configured kE range and the plant's kE, with the largest stable kE."""

    wp: float
    wp_limit: float  # 2 zeta omega (eq 21)
    range: StiffnessCheck
    plant_stiffness: float | None  # None: the plant is a real robot, its surface unknown
    plant_mode: Mode | None
    largest_stable_stiffness: float
    min_margin: float
    dt_s: float
    kp_max: float
    kd_max: float
    bound_scale: float | None = None  # how far the kp, kd bounds could grow (None: not computed)

    @property
    def eq21_ok(self) -> bool:
        """0 <= wp < 2 zeta omega."""
        return 0.0 <= self.wp < self.wp_limit

    @property
    def range_ok(self) -> bool:
        """Every kE of the configured range keeps the required margin."""
        return self.range.margin >= self.min_margin

    @property
    def plant_ok(self) -> bool:
        """The simulated plant's kE keeps the required margin (True on a real robot)."""
        return self.plant_mode is None or self.plant_mode.margin >= self.min_margin

    @property
    def ok(self) -> bool:
        """The run would be stable."""
        return self.eq21_ok and self.range_ok and self.plant_ok

    def failures(self) -> list[str]:
        """One sentence per failed condition, naming the keys that change it."""
        out = []
        if not self.eq21_ok:
            out.append(
                f"eq (21) violated: wp = {self.wp:g} 1/s must satisfy 0 <= wp < 2 zeta omega = "
                f"{self.wp_limit:g} 1/s (controller.adaptation.wp_per_s, "
                "controller.reference_model)"
            )
        worst = self.range.worst_index()
        if not self.range_ok:
            mode = self.range.modes[worst]
            out.append(
                f"closed loop unstable at kE = {self.range.env_stiffness[worst]:.4g} N/m of "
                f"stability.env_stiffness_*: {mode.name} |eig| = {mode.radius:.5f} (margin "
                f"{mode.margin:.5f} < required {self.min_margin:g}); raise controller.impedance "
                f"damping or mass, or narrow the range (largest stable kE "
                f"{self.largest_stable_stiffness:.4g} N/m)"
            )
        if not self.plant_ok and self.plant_mode is not None:
            out.append(
                f"closed loop unstable on the simulated surface, plant.environment."
                f"stiffness_n_per_m = {self.plant_stiffness:.4g} N/m: {self.plant_mode.name} "
                f"|eig| = {self.plant_mode.radius:.5f}; the largest stable kE for these gains and "
                f"this servo is {self.largest_stable_stiffness:.4g} N/m"
            )
        return out

    def summary_lines(self) -> list[str]:
        """A few lines for check-config, none longer than 100 characters."""
        grid, worst = self.range.env_stiffness, self.range.worst_index()
        verdict = "ok" if self.eq21_ok else "VIOLATED"
        lines = [f"eq (21): wp = {self.wp:g} 1/s, 2 zeta omega = {self.wp_limit:g} 1/s: {verdict}"]
        lines.append(
            f"kE range {grid[0]:.3g} .. {grid[-1]:.3g} N/m: "
            + ("stable" if self.range_ok else "UNSTABLE")
            + f"; slowest mode at kE = {grid[worst]:.3g} N/m:"
        )
        lines.append("  " + _mode_text(self.range.modes[worst], self.dt_s))
        if self.plant_mode is not None and self.plant_stiffness is not None:
            verdict = "stable" if self.plant_ok else "UNSTABLE"
            lines.append(f"simulated surface kE = {self.plant_stiffness:.3g} N/m: {verdict};")
            lines.append("  " + _mode_text(self.plant_mode, self.dt_s))
        else:
            lines.append("plant: a real robot (the range must cover its surfaces)")
        largest = self.largest_stable_stiffness
        text = f"{largest:.4g} N/m" if math.isfinite(largest) else "above 1e9 N/m"
        lines.append(f"largest stable kE for these gains and this servo: {text}")
        if self.bound_scale is not None:
            scale = f"x{self.bound_scale:.3g}" if math.isfinite(self.bound_scale) else "any"
            lines.append(
                f"bounds kp {self.kp_max:.3g} m/N, kd {self.kd_max:.3g} m s/N: stable over the "
                f"range up to {scale}"
            )
        return lines

    def table_lines(self) -> list[str]:
        """The worst mode at every kE of the range (check-config --verbose)."""
        lines = [f"{'kE N/m':>12}  {'max |eig|':>9}  {'kp m/N':>8}  {'kd m s/N':>8}  mode"]
        for stiffness, mode in zip(self.range.env_stiffness, self.range.modes, strict=True):
            lines.append(
                f"{stiffness:12.4g}  {mode.radius:9.5f}  {mode.kp:8.2g}  {mode.kd:8.2g}  "
                f"{mode.name}"
            )
        return lines


def analyse_config(
    config: Irb6Config, simulated: bool | None = None, bound_margin: bool = False
) -> ConfigStability:
    """The whole check; ``simulated`` None decides from the drivers (:func:`plant_is_simulated`).
    ``bound_margin`` also searches how far the kp, kd bounds could grow (about a second)."""
    loop = AxisLoop(config.controller, loop_plant(config), config.runtime.rate_hz)
    stability = config.stability
    grid = np.geomspace(
        stability.env_stiffness_min_n_per_m, stability.env_stiffness_max_n_per_m, stability.points
    )
    in_sim = plant_is_simulated(config) if simulated is None else simulated
    stiffness = config.plant.environment.stiffness_n_per_m if in_sim else None
    bounds = config.controller.adaptation.bounds
    return ConfigStability(
        wp=config.controller.adaptation.wp_per_s,
        wp_limit=eq21_limit(config.controller),
        range=check_stiffness(loop, grid),
        plant_stiffness=stiffness,
        plant_mode=None if stiffness is None else loop.worst(stiffness),
        largest_stable_stiffness=loop.largest_stable_stiffness(
            stability.env_stiffness_min_n_per_m, stability.min_margin
        ),
        min_margin=stability.min_margin,
        dt_s=loop.dt_s,
        kp_max=bounds.kp_max_m_per_n,
        kd_max=bounds.kd_max_m_s_per_n,
        bound_scale=loop.bound_scale_limit(grid, stability.min_margin) if bound_margin else None,
    )


def require_stable(report: ConfigStability, source: str) -> None:
    """Raise StabilityError naming every failed condition."""
    failures = report.failures()
    if failures:
        raise StabilityError(f"{source}: " + "; ".join(failures))
