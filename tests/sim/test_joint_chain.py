"""The paper's experiments through the whole joint-space chain: inverse Jacobian, five motor
servos, encoders and forward kinematics."""

from __future__ import annotations

from pathlib import Path

import pytest

from irb6_hil.analysis.predictions import predicted_ramp_error_n
from irb6_hil.composition import load_config
from irb6_hil.sim.runner import experiment_metrics, run_experiment


@pytest.mark.parametrize("name", ["paper-flat.yaml", "paper-incline.yaml"])
def test_full_chain_matches_cartesian_run(config_dir: Path, name: str) -> None:
    """Through inverse Jacobian, motors, encoders and FK the sliding mean force stays within
    0.2 N of the Cartesian-only run, and the run meets the paper acceptance numbers."""
    path = config_dir / name
    cartesian = load_config(path)
    joint = load_config(path, ["plant.chain=joint"])
    m_cart = experiment_metrics(cartesian, run_experiment(cartesian))
    m_joint = experiment_metrics(joint, run_experiment(joint))
    assert abs(m_joint.slide_mean_fz_n - m_cart.slide_mean_fz_n) <= 0.2
    assert m_joint.impact_peak_n <= 60.0
    assert m_joint.settling_time_s <= 2.0
    if name == "paper-flat.yaml":
        assert abs(m_joint.slide_mean_fz_n + 40.0) <= 0.5
        predicted = 0.3 * abs(m_joint.slide_mean_fz_n)
        assert abs(m_joint.friction_y_mean_n - predicted) <= 0.1 * predicted
    else:
        mean = m_joint.slide_last_second_mean_error_n
        assert m_joint.slide_last_second_std_error_n <= 0.1 * abs(mean)
        assert abs(mean - predicted_ramp_error_n(joint)) <= 0.15 * predicted_ramp_error_n(joint)
