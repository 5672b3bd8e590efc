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

Each eigenvalue is named after the part of the loop that takes the largest share of it (its
participation factors, |left x right eigenvector| per state, which do not depend on the states'
units): "the slowest mode is the adaptation of f" says which knob moves it.

This module takes the controller's own section and a :class:`LoopPlant` of plain numbers; the
composition layer (``irb6_hil.composition.stability``) fills those from the whole configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ControllerConfig
from irb6_hil.control.discretise import impedance_matrices, lag_coefficient, zoh
from irb6_hil.control.gains import resolve_gains

FloatArray = npt.NDArray[np.float64]

AXIS_Z = 2
STIFFNESS_SEARCH_MAX_N_PER_M = 1e9  # the boundary search gives up above this
_SEARCH_STEPS_PER_DECADE = 8
# A mode is named after two parts of the loop when the second takes at least this fraction of
# the first's participation (the slow contact mode on a soft surface couples the impedance filter
# with the adaptation of f).
SHARED_MODE_FRACTION = 0.5
_BISECTIONS = 24  # a factor 8^(1/8) = 1.30 narrowed to 1.30^(2^-24): far finer than shown
_SCALE_SEARCH = 1e6  # the bounds' scale is searched in [1e-6, 1e6]
_SCALE_BISECTIONS = 14  # ln(1e12) = 27.6 narrowed to 0.2 %

# Indices of the linear state vector.
_S, _FF, _FPREV, _DER, _INTQ, _QPREV, _D, _DDOT, _X, _V = range(10)
_BASE = 10
# Which part of the loop each state belongs to, for naming modes.
_PART = {
    _S: "sensor lag",
    _FF: "force filter",
    _FPREV: "force filter",
    _DER: "force derivative",
    _INTQ: "adaptation of f",
    _QPREV: "adaptation of f",
    _D: "impedance filter",
    _DDOT: "impedance filter",
    _X: "servo",
    _V: "servo",
}


@dataclass(frozen=True, slots=True)
class LoopPlant:
    """What the loop sees of the robot and the contact, besides kE (plain numbers, SI)."""

    servo_ideal: bool  # the tool reaches xC one sample later (no lag, no delay)
    servo_tau_s: float  # velocity lag time constant
    servo_delay_samples: int  # transport delay in loop samples
    position_gain_per_s: float  # Kx of the world-coordinate position loop
    sensor_lag_cutoff_hz: float
    env_damping_n_s_per_m: float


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
    plant: LoopPlant
    env_stiffness: float


def _step(z: FloatArray, p: LoopParameters, ad: FloatArray, bd: FloatArray) -> FloatArray:
    """One cycle of the linearised loop (deviations from the operating point)."""
    nxt = np.zeros_like(z)
    plant = p.plant
    # Sensor: the true force from the plant state, then the sensor's own lag.
    velocity = (z[_X] - z[_V]) / p.dt_s if plant.servo_ideal else z[_V]  # ideal: _V = last x
    true_force = p.env_stiffness * z[_X] + plant.env_damping_n_s_per_m * velocity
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
    if plant.servo_ideal:
        nxt[_X], nxt[_V] = d[0], z[_X]
        return nxt
    command = d[1] + plant.position_gain_per_s * (d[0] - z[_X])
    delay = plant.servo_delay_samples
    if delay:
        delayed = z[_BASE]
        nxt[_BASE : _BASE + delay - 1] = z[_BASE + 1 : _BASE + delay]
        nxt[_BASE + delay - 1] = command
    else:
        delayed = command
    decay = math.exp(-p.dt_s / plant.servo_tau_s)
    nxt[_V] = delayed + (z[_V] - delayed) * decay
    nxt[_X] = z[_X] + delayed * p.dt_s + (z[_V] - delayed) * plant.servo_tau_s * (1.0 - decay)
    return nxt


def loop_matrix(p: LoopParameters) -> FloatArray:
    """The one-cycle state transition matrix of the linearised loop."""
    a, b = impedance_matrices(p.mass, p.damping, p.stiffness)
    ad, bd = zoh(a, b, p.dt_s)
    size = _BASE + (0 if p.plant.servo_ideal else p.plant.servo_delay_samples)
    matrix = np.zeros((size, size))
    for column in range(size):
        unit = np.zeros(size)
        unit[column] = 1.0
        matrix[:, column] = _step(unit, p, ad, bd)
    return matrix


def _part_of(state: int) -> str:
    return _PART.get(state, "servo")  # the states past _BASE are the servo's transport delay


@dataclass(frozen=True, slots=True)
class Mode:
    """The eigenvalue of largest magnitude of one loop, and the part of the loop it belongs to."""

    radius: float  # |eigenvalue|
    name: str  # the part of the loop with the largest participation in it
    kp: float  # the kp, kd corner at which it was found
    kd: float

    @property
    def margin(self) -> float:
        """1 - |eigenvalue|: how far inside the unit circle (negative: unstable)."""
        return 1.0 - self.radius


def dominant_mode(p: LoopParameters) -> Mode:
    """The largest eigenvalue of the loop, named by its participation factors."""
    matrix = loop_matrix(p)
    values, right = np.linalg.eig(matrix)
    index = int(np.argmax(np.abs(values)))
    left = np.linalg.inv(right)
    participation = np.abs(right[:, index] * left[index, :])
    parts: dict[str, float] = {}
    for state, share in enumerate(participation.tolist()):
        parts[_part_of(state)] = parts.get(_part_of(state), 0.0) + share
    ranked = sorted(parts, key=lambda part: parts[part], reverse=True)
    name = ranked[0]
    if len(ranked) > 1 and parts[ranked[1]] >= SHARED_MODE_FRACTION * parts[ranked[0]]:
        name = f"{ranked[0]} with {ranked[1]}"
    return Mode(float(abs(values[index])), name, p.kp, p.kd)


def spectral_radius(p: LoopParameters) -> float:
    """Largest eigenvalue magnitude of the loop; below 1 means stable."""
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix(p)))))


class AxisLoop:
    """The z axis's linearised loop for one controller and plant, at any kE and kp, kd."""

    def __init__(self, controller: ControllerConfig, plant: LoopPlant, rate_hz: float) -> None:
        self.controller = controller
        self.plant = plant
        self.dt_s = 1.0 / rate_hz
        bounds = controller.adaptation.bounds
        self.kp_corners = sorted({max(bounds.kp_min_m_per_n, 0.0), bounds.kp_max_m_per_n})
        self.kd_corners = sorted({max(bounds.kd_min_m_s_per_n, 0.0), bounds.kd_max_m_s_per_n})

    def parameters(self, env_stiffness: float, kp: float, kd: float) -> LoopParameters:
        """The loop's numbers at one kE and one kp, kd."""
        controller, dt = self.controller, self.dt_s
        gains = resolve_gains(controller)
        imp = controller.impedance
        return LoopParameters(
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
            derivative_alpha=lag_coefficient(controller.force_filter.derivative_cutoff_hz, dt),
            sensor_alpha=lag_coefficient(self.plant.sensor_lag_cutoff_hz, dt),
            plant=self.plant,
            env_stiffness=env_stiffness,
        )

    def worst(self, env_stiffness: float) -> Mode:
        """The largest eigenvalue over the kp, kd bound corners at one kE."""
        modes = [
            dominant_mode(self.parameters(env_stiffness, kp, kd))
            for kp in self.kp_corners
            for kd in self.kd_corners
        ]
        return max(modes, key=lambda mode: mode.radius)

    def bound_scale_limit(self, stiffness: FloatArray, min_margin: float) -> float:
        """How far the kp, kd upper bounds could be scaled together (their ratio kept) before the
        loop loses ``min_margin`` at some kE of ``stiffness``: the gain margin of the bounds
        (below 1: the configured bounds already do; inf: no limit up to 1e6 times)."""
        kp_low, kp_high = self.kp_corners[0], self.kp_corners[-1]
        kd_low, kd_high = self.kd_corners[0], self.kd_corners[-1]
        grid = sorted((float(k) for k in stiffness), reverse=True)  # the stiff end fails first

        def stable(scale: float) -> bool:
            corners = ((scale * kp_high, scale * kd_high), (scale * kp_high, kd_low),
                       (kp_low, scale * kd_high))  # fmt: skip
            return all(
                spectral_radius(self.parameters(k, kp, kd)) <= 1.0 - min_margin
                for k in grid
                for kp, kd in corners
            )

        low, high = 1.0 / _SCALE_SEARCH, _SCALE_SEARCH
        if stable(high):
            return math.inf
        if not stable(low):
            return 0.0
        for _ in range(_SCALE_BISECTIONS):
            middle = math.sqrt(low * high)
            if stable(middle):
                low = middle
            else:
                high = middle
        return low

    def largest_stable_stiffness(self, start: float, min_margin: float) -> float:
        """The kE above ``start`` where the loop first loses ``min_margin`` (bisected on a log
        scale); ``start`` itself when it is already short of it, inf when none up to
        STIFFNESS_SEARCH_MAX_N_PER_M."""
        if self.worst(start).margin < min_margin:
            return start
        step = 10.0 ** (1.0 / _SEARCH_STEPS_PER_DECADE)
        low = start
        while low < STIFFNESS_SEARCH_MAX_N_PER_M:
            high = low * step
            if self.worst(high).margin < min_margin:
                return self._bisect(low, high, min_margin)
            low = high
        return math.inf

    def _bisect(self, low: float, high: float, min_margin: float) -> float:
        """Narrow [low, high] (stable at low, not at high) on a log scale; the stable end."""
        for _ in range(_BISECTIONS):
            middle = math.sqrt(low * high)
            if self.worst(middle).margin >= min_margin:
                low = middle
            else:
                high = middle
        return low


@dataclass(frozen=True, slots=True)
class StiffnessCheck:
    """The loop at each kE of a list: the worst mode over the kp, kd corners."""

    env_stiffness: FloatArray
    modes: tuple[Mode, ...]

    def worst_index(self) -> int:
        """The kE with the largest eigenvalue."""
        return int(np.argmax([mode.radius for mode in self.modes]))

    @property
    def margin(self) -> float:
        """1 - the largest eigenvalue magnitude over the list."""
        return self.modes[self.worst_index()].margin


def check_stiffness(loop: AxisLoop, stiffness: Sequence[float] | FloatArray) -> StiffnessCheck:
    """The worst mode of ``loop`` at each kE of ``stiffness``."""
    grid = np.asarray(stiffness, dtype=np.float64)
    return StiffnessCheck(grid, tuple(loop.worst(float(k)) for k in grid))


def eq21_limit(controller: ControllerConfig) -> float:
    """2 zeta omega: eq (21) asks 0 <= wp < this."""
    ref = controller.reference_model
    return 2.0 * ref.zeta * ref.omega_rad_per_s


def time_constant_s(radius: float, dt_s: float) -> float:
    """How long a mode of this |eigenvalue| takes to decay by 1/e (inf at and beyond 1)."""
    return -dt_s / math.log(radius) if 0.0 < radius < 1.0 else math.inf
