"""The paper's two experiments and the robust configuration, run on the Cartesian simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irb6_hil.analysis.predictions import predicted_ramp_error_n
from irb6_hil.composition import load_config
from irb6_hil.metrics import PaperMetrics
from irb6_hil.sim.runner import SimTrace, experiment_metrics, run_experiment


def _run(path: Path, *overrides: str) -> tuple[PaperMetrics, SimTrace]:
    config = load_config(path, overrides)
    trace = run_experiment(config)
    return experiment_metrics(config, trace), trace


@pytest.fixture(scope="module")
def flat(config_dir: Path) -> tuple[PaperMetrics, SimTrace]:
    """The flat experiment as shipped: paper gains, kE = 1e5, tau 25 ms, one sample of delay."""
    config = load_config(config_dir / "paper-flat.yaml")
    assert config.plant.environment.stiffness_n_per_m == 1e5
    assert config.plant.servo.model == "lag" and config.plant.servo.tau_s == 0.025
    assert config.plant.servo.delay_samples == 1
    return _run(config_dir / "paper-flat.yaml")


def test_flat_force_held_while_sliding(flat: tuple[PaperMetrics, SimTrace]) -> None:
    """Sliding at 100 mm/s on the flat table, the mean Fz stays within 0.5 N of fR = -40 N."""
    metrics, _ = flat
    assert abs(metrics.slide_mean_fz_n - (-40.0)) <= 0.5


def test_flat_settles_within_two_seconds(flat: tuple[PaperMetrics, SimTrace]) -> None:
    """Fz is within 2 N of fR no later than 2.0 s after impact, and stays there."""
    metrics, _ = flat
    assert metrics.settling_time_s <= 2.0


def test_flat_impact_peak_bounded(flat: tuple[PaperMetrics, SimTrace]) -> None:
    """The impact peak |Fz| is at most 1.5 |fR|."""
    metrics, _ = flat
    assert metrics.impact_peak_n <= 1.5 * 40.0


def test_flat_contact_is_stable(flat: tuple[PaperMetrics, SimTrace]) -> None:
    """Once settled the tool never leaves the surface while sliding and the force does not ring."""
    metrics, trace = flat
    sliding = trace.phase == "slide"
    assert np.all(trace.force_n[sliding, 2] < -30.0)
    assert metrics.slide_std_error_n < 1.0


def test_flat_friction_matches_coulomb(flat: tuple[PaperMetrics, SimTrace]) -> None:
    """Friction on y has the sign of the motion and the size mu |Fz| within 10 %."""
    metrics, _ = flat
    predicted = 0.3 * abs(metrics.slide_mean_fz_n)
    assert metrics.friction_y_mean_n > 0.0
    assert abs(metrics.friction_y_mean_n - predicted) <= 0.1 * predicted


def test_incline_error_is_constant_and_predicted(config_dir: Path) -> None:
    """On a 3 degree incline the sliding force error is constant (Type 1) and as predicted.

    Over the last second of sliding the error's std is at most 10 % of its mean, and the mean is
    within 15 % of r / (a1 wp) from docs/type1-ramp-error.md.
    """
    path = config_dir / "paper-incline.yaml"
    metrics, _ = _run(path)
    predicted = predicted_ramp_error_n(load_config(path))
    mean = metrics.slide_last_second_mean_error_n
    assert predicted > 5.0  # the ramp really loads the loop
    assert metrics.slide_last_second_std_error_n <= 0.1 * abs(mean)
    assert abs(mean - predicted) <= 0.15 * predicted


@pytest.mark.parametrize("stiffness", [1e4, 1e5, 1e6])
def test_robust_config_over_stiffness_range(config_dir: Path, stiffness: float) -> None:
    """config/robust.yaml is stable for kE = 1e4, 1e5, 1e6 N/m and holds the force when sliding."""
    metrics, _ = _run(
        config_dir / "robust.yaml", f"plant.environment.stiffness_n_per_m={stiffness}"
    )
    assert metrics.slide_last_second_std_error_n <= 2.0
    assert abs(metrics.slide_mean_error_n) <= 1.0
