"""Discrete closed-loop stability of one force-controlled axis in contact, and eq (21).

The loop is linearised about contact at the force setpoint with kp and kd held at a value inside
their bounds (their products with a zero error vanish to first order) and the reference model
decayed (it is an exogenous, stable input). What remains is linear and time-invariant per cycle:

    sensor lag -> force low-pass -> filtered derivative -> q = wp e + e' -> f = f0 + a1 int q + a2 q
    -> xR = f + kp e + kd e' -> impedance filter (ZOH) -> xC, xC' -> position loop xC' + Kx (xC - x)
    -> transport delay -> velocity lag -> x -> F = kE x + bE x'

in exactly the order the simulator and the daemon run it. The one-cycle map is built column by
column from :func:`_step`, so the analysis cannot drift from a separately derived matrix. The loop
is stable for a given kE when every eigenvalue of that map lies inside the unit circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.config.schema import Irb6Config
from irb6_hil.control.config import ControllerConfig
from irb6_hil.control.discretise import impedance_matrices, zoh
from irb6_hil.control.gains import resolve_gains
from irb6_hil.errors import StabilityError
from irb6_hil.sensing.filters import lag_coefficient
from irb6_hil.sim.config import PlantConfig, ServoConfig, StabilityConfig

FloatArray = npt.NDArray[np.float64]

AXIS_Z = 2

# Indices of the linear state vector.
_S, _FF, _FPREV, _DER, _INTQ, _QPREV, _D, _DDOT, _X, _V = range(10)
_BASE = 10


@dataclass(frozen=True, slots=True)
class LoopParameters:
    """The numbers of one axis's linearised loop."""

    dt_s: float
    mass: float
    damping: float
    stiffness: float
    a1: float
    a2: float
    f_sign: float
    kp: float
    kd: float
    wp: float
    force_alpha: float
    derivative_alpha: float
    sensor_alpha: float
    servo: ServoConfig
    position_gain: float  # Kx of the world-coordinate position loop
    env_stiffness: float
    env_damping: float


def _step(z: FloatArray, p: LoopParameters, ad: FloatArray, bd: FloatArray) -> FloatArray:
    """One cycle of the linearised loop (deviations from the operating point)."""
    nxt = np.zeros_like(z)
    ideal = p.servo.model == "ideal"
    # Sensor: the true force from the plant state, then the sensor's own lag.
    velocity = (z[_X] - z[_V]) / p.dt_s if ideal else z[_V]  # ideal: _V holds x of last cycle
    true_force = p.env_stiffness * z[_X] + p.env_damping * velocity
    sensed = z[_S] + p.sensor_alpha * (true_force - z[_S])
    nxt[_S] = sensed
    # Controller: low-pass, filtered derivative, error, adaptation, basic loop, filter.
    filtered = z[_FF] + p.force_alpha * (sensed - z[_FF])
    raw_rate = (filtered - z[_FPREV]) / p.dt_s
    rate = z[_DER] + p.derivative_alpha * (raw_rate - z[_DER])
    nxt[_FF], nxt[_FPREV], nxt[_DER] = filtered, filtered, rate
    e, e_dot = -filtered, -rate
    q = p.wp * e + e_dot
    int_q = z[_INTQ] + 0.5 * p.dt_s * (q + z[_QPREV])
    nxt[_INTQ], nxt[_QPREV] = int_q, q
    xr = p.f_sign * (p.a1 * int_q + p.a2 * q) + p.kp * e + p.kd * e_dot
    d = ad @ np.array([z[_D], z[_DDOT]]) + bd @ np.array([e, xr])
    nxt[_D], nxt[_DDOT] = d[0], d[1]
    # Plant.
    if ideal:
        nxt[_X], nxt[_V] = d[0], z[_X]
        return nxt
    command = d[1] + p.position_gain * (d[0] - z[_X])
    delay = p.servo.delay_samples
    if delay:
        delayed = z[_BASE]
        nxt[_BASE : _BASE + delay - 1] = z[_BASE + 1 : _BASE + delay]
        nxt[_BASE + delay - 1] = command
    else:
        delayed = command
    decay = math.exp(-p.dt_s / p.servo.tau_s)
    nxt[_V] = delayed + (z[_V] - delayed) * decay
    nxt[_X] = z[_X] + delayed * p.dt_s + (z[_V] - delayed) * p.servo.tau_s * (1.0 - decay)
    return nxt


def loop_matrix(p: LoopParameters) -> FloatArray:
    """The one-cycle state transition matrix of the linearised loop."""
    a, b = impedance_matrices(p.mass, p.damping, p.stiffness)
    ad, bd = zoh(a, b, p.dt_s)
    size = _BASE + (0 if p.servo.model == "ideal" else p.servo.delay_samples)
    matrix = np.zeros((size, size))
    for column in range(size):
        unit = np.zeros(size)
        unit[column] = 1.0
        matrix[:, column] = _step(unit, p, ad, bd)
    return matrix


def spectral_radius(p: LoopParameters) -> float:
    """Largest eigenvalue magnitude of the loop; below 1 means stable."""
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix(p)))))


@dataclass(frozen=True, slots=True)
class StabilityReport:
    """The result of the load-time checks."""

    wp: float
    wp_limit: float  # 2 zeta omega (eq 21)
    env_stiffness: FloatArray  # the kE grid checked
    worst_radius: FloatArray  # per kE, the worst over the kp/kd corners
    min_margin: float

    @property
    def eq21_ok(self) -> bool:
        """0 <= wp < 2 zeta omega."""
        return 0.0 <= self.wp < self.wp_limit

    @property
    def margin(self) -> float:
        """1 - the largest eigenvalue magnitude over the whole kE range."""
        return 1.0 - float(np.max(self.worst_radius))

    @property
    def stable(self) -> bool:
        """The loop is stable with the required margin for every kE checked."""
        return self.margin >= self.min_margin

    def worst_stiffness(self) -> float:
        """The kE at which the margin is smallest."""
        return float(self.env_stiffness[int(np.argmax(self.worst_radius))])

    def format(self) -> str:
        """Human-readable lines for check-config."""
        lines = [
            f"eq (21): wp = {self.wp:g} 1/s, 2 zeta omega = {self.wp_limit:g} 1/s: "
            + ("ok" if self.eq21_ok else "VIOLATED"),
            f"closed loop over kE = {self.env_stiffness[0]:.3g} .. {self.env_stiffness[-1]:.3g} N/m"
            f" ({self.env_stiffness.size} points):",
        ]
        for stiffness, radius in zip(self.env_stiffness, self.worst_radius, strict=True):
            lines.append(f"  kE = {stiffness:10.4g} N/m   max |eig| = {radius:.5f}")
        verdict = "stable" if self.stable else "UNSTABLE"
        lines.append(
            f"stability margin 1 - max|eig| = {self.margin:.5f} (required {self.min_margin:g}):"
            f" {verdict}, worst at kE = {self.worst_stiffness():.4g} N/m"
        )
        return "\n".join(lines)


def analyse(
    controller: ControllerConfig,
    plant: PlantConfig,
    stability: StabilityConfig,
    rate_hz: float,
    position_gain_per_s: float,
) -> StabilityReport:
    """Check eq (21) and the closed loop of the z axis over the configured kE range."""
    dt = 1.0 / rate_hz
    gains = resolve_gains(controller)
    ref = controller.reference_model
    bounds = controller.adaptation.bounds
    grid = np.geomspace(
        stability.env_stiffness_min_n_per_m, stability.env_stiffness_max_n_per_m, stability.points
    )
    kp_corners = sorted({max(bounds.kp_min_m_per_n, 0.0), bounds.kp_max_m_per_n})
    kd_corners = sorted({max(bounds.kd_min_m_s_per_n, 0.0), bounds.kd_max_m_s_per_n})
    worst = np.zeros(grid.size)
    imp = controller.impedance
    for index, stiffness in enumerate(grid):
        radii = []
        for kp in kp_corners:
            for kd in kd_corners:
                params = LoopParameters(
                    dt_s=dt,
                    mass=imp.mass_n_s2_per_m[AXIS_Z],
                    damping=imp.damping_n_s_per_m[AXIS_Z],
                    stiffness=imp.stiffness_n_per_m[AXIS_Z],
                    a1=float(gains.a1[AXIS_Z]),
                    a2=float(gains.a2[AXIS_Z]),
                    f_sign=gains.f_sign,
                    kp=kp,
                    kd=kd,
                    wp=gains.wp,
                    force_alpha=lag_coefficient(controller.force_filter.cutoff_hz, dt),
                    derivative_alpha=lag_coefficient(
                        controller.force_filter.derivative_cutoff_hz, dt
                    ),
                    sensor_alpha=lag_coefficient(plant.sensor.lag_cutoff_hz, dt),
                    servo=plant.servo,
                    position_gain=position_gain_per_s,
                    env_stiffness=float(stiffness),
                    env_damping=plant.environment.damping_n_s_per_m,
                )
                radii.append(spectral_radius(params))
        worst[index] = max(radii)
    return StabilityReport(
        wp=controller.adaptation.wp_per_s,
        wp_limit=2.0 * ref.zeta * ref.omega_rad_per_s,
        env_stiffness=grid,
        worst_radius=worst,
        min_margin=stability.min_margin,
    )


def analyse_config(config: Irb6Config) -> StabilityReport:
    """:func:`analyse` with everything taken from one resolved configuration."""
    return analyse(
        config.controller,
        config.plant,
        config.stability,
        config.runtime.rate_hz,
        config.robot.position_loop.position_gain_per_s,
    )


def require_stable(report: StabilityReport, source: str) -> None:
    """Raise StabilityError naming the failed condition."""
    if not report.eq21_ok:
        raise StabilityError(
            f"{source}: eq (21) violated: wp = {report.wp:g} 1/s must satisfy "
            f"0 <= wp < 2 zeta omega = {report.wp_limit:g} 1/s (controller.adaptation.wp_per_s, "
            "controller.reference_model)"
        )
    if not report.stable:
        raise StabilityError(
            f"{source}: closed loop unstable: max |eigenvalue| = {1.0 - report.margin:.5f} at "
            f"kE = {report.worst_stiffness():.4g} N/m (margin {report.margin:.5f} < required "
            f"{report.min_margin:g}); raise controller.impedance damping or mass, or narrow "
            "stability.env_stiffness_*"
        )
