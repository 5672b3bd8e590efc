"""Closed-form predictions the experiments are checked against (derivations in docs/)."""

from __future__ import annotations

import math

from irb6_hil.control.gains import resolve_gains
from irb6_hil.sim.settings import SimSettings

AXIS_Z = 2


def ramp_speed_m_per_s(config: SimSettings) -> float:
    """How fast the surface rises under the tool while sliding at the configured speed."""
    env = config.plant.environment
    if env.surface != "incline":
        return 0.0
    return config.task.slide_speed_m_per_s * math.tan(math.radians(env.incline_deg))


def predicted_ramp_error_n(config: SimSettings) -> float:
    """Steady force error of the linearised loop while the surface rises as a ramp.

    docs/type1-ramp-error.md: in steady state f must rise as fast as the surface, and
    f' = a1 q = a1 wp e, so e = r / (a1 wp). The derived sign of the f law is assumed.
    """
    gains = resolve_gains(config.controller)
    a1 = float(gains.a1[AXIS_Z])
    if a1 <= 0.0 or gains.wp <= 0.0:
        return math.inf
    return ramp_speed_m_per_s(config) / (a1 * gains.wp)


def f_bound_slide_limit_m(config: SimSettings) -> float:
    """How far the tool can slide up or down the incline before f reaches its bound.

    In contact f carries the tool's height with the surface, plus the lead of xR over xC that a
    moving reference needs in the impedance filter (eq 3 in steady ramp: B r - e = K (xR - xC),
    with r the surface's speed and e the ramp error). Sliding a distance s moves the surface by
    s tan(incline), and f may move only ``f_offset_m`` from f(0): beyond the returned distance f
    is held at its bound and the force error grows as the surface keeps moving (inf when flat;
    docs/adaptive-bounds.md).
    """
    env = config.plant.environment
    slope = abs(math.tan(math.radians(env.incline_deg))) if env.surface == "incline" else 0.0
    if slope == 0.0:
        return math.inf
    impedance = config.controller.impedance
    rate = ramp_speed_m_per_s(config)
    lead = abs(impedance.damping_n_s_per_m[AXIS_Z] * rate - predicted_ramp_error_n(config))
    lead /= impedance.stiffness_n_per_m[AXIS_Z]
    travel = config.controller.adaptation.bounds.f_offset_m - lead
    return max(travel, 0.0) / slope
