"""Resolve the adaptation gains of either form into per-axis arrays of the paper's a, b, c."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ControllerConfig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AdaptiveGains:
    """Per-axis gains of eqs (12)-(14): f from a1, a2; kp from b1, b2; kd from c1, c2."""

    a1: FloatArray
    a2: FloatArray
    b1: FloatArray
    b2: FloatArray
    c1: FloatArray
    c2: FloatArray
    wp: float
    f_sign: float  # +1 derived (docs/f-law-sign.md), -1 as printed in the paper


def resolve_gains(config: ControllerConfig) -> AdaptiveGains:
    """Turn the configured law into per-axis gains (the appendix form scales by m / (k kE))."""
    adaptation = config.adaptation
    sign = 1.0 if adaptation.f_sign == "derived" else -1.0
    ones = np.ones(3)
    if adaptation.law == "paper":
        gains = adaptation.paper
        assert gains is not None  # guaranteed by AdaptationConfig's validator
        return AdaptiveGains(
            a1=gains.a1 * ones,
            a2=gains.a2 * ones,
            b1=gains.b1 * ones,
            b2=gains.b2 * ones,
            c1=gains.c1 * ones,
            c2=gains.c2 * ones,
            wp=adaptation.wp_per_s,
            f_sign=sign,
        )
    gammas = adaptation.appendix
    assert gammas is not None
    mass = np.asarray(config.impedance.mass_n_s2_per_m)
    stiffness = np.asarray(config.impedance.stiffness_n_per_m)
    scale = mass / (stiffness * gammas.nominal_env_stiffness_n_per_m)
    # (23): f uses gamma0 (integral) and gamma0'; (24): kp uses gamma2, gamma2'; (25): kd gamma1.
    return AdaptiveGains(
        a1=gammas.gamma0 * scale,
        a2=gammas.gamma0_prime * scale,
        b1=gammas.gamma2 * scale,
        b2=gammas.gamma2_prime * scale,
        c1=gammas.gamma1 * scale,
        c2=gammas.gamma1_prime * scale,
        wp=adaptation.wp_per_s,
        f_sign=sign,
    )
