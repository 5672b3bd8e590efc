"""The paper's experiments through the full joint-space chain.

controller -> Cartesian position loop -> damped inverse Jacobian -> motor setpoints -> five lag
servos -> encoders -> forward kinematics -> force sensor (in its own frame, turned to the base frame
with the measured pose). The lead's runner builds its plant as
``CartesianPlant(plant, dt, start)``; until it has a ``chain: joint`` option these tests swap that
name for :class:`JointChainPlant`, which has the same interface, so the runner, controller, task
and metrics are exactly those of the Cartesian runs they are compared with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irb6_hil.analysis.metrics import PaperMetrics
from irb6_hil.analysis.predictions import predicted_ramp_error_n
from irb6_hil.config import load_config
from irb6_hil.config.schema import Irb6Config
from irb6_hil.sim import runner
from irb6_hil.sim.config import PlantConfig
from irb6_hil.sim.joint_plant import JointChainPlant

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def _run(config: Irb6Config) -> PaperMetrics:
    return runner.experiment_metrics(config, runner.run_experiment(config))


def _run_chain(
    config: Irb6Config, monkeypatch: pytest.MonkeyPatch
) -> tuple[PaperMetrics, JointChainPlant]:
    built: list[JointChainPlant] = []

    def factory(plant: PlantConfig, dt_s: float, start: np.ndarray) -> JointChainPlant:
        built.append(JointChainPlant(config.robot, plant, dt_s, start))
        return built[-1]

    with monkeypatch.context() as patch:
        patch.setattr(runner, "CartesianPlant", factory)
        metrics = _run(config)
    assert len(built) == 1
    return metrics, built[0]


@pytest.fixture(scope="module")
def flat_config() -> Irb6Config:
    """The shipped flat experiment."""
    return load_config(CONFIG_DIR / "paper-flat.yaml")


@pytest.fixture(scope="module")
def incline_config() -> Irb6Config:
    """The shipped 3 degree incline experiment."""
    return load_config(CONFIG_DIR / "paper-incline.yaml")


def test_flat_through_the_full_chain(
    flat_config: Irb6Config, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Flat table through the chain: issue 2's acceptance numbers hold, and the sliding mean Fz is
    within 0.2 N of the Cartesian-only run."""
    metrics, plant = _run_chain(flat_config, monkeypatch)
    cartesian = _run(flat_config)
    assert abs(metrics.slide_mean_fz_n - (-40.0)) <= 0.5
    assert metrics.settling_time_s <= 2.0
    assert metrics.impact_peak_n <= 1.5 * 40.0
    predicted_friction = 0.3 * abs(metrics.slide_mean_fz_n)
    assert abs(metrics.friction_y_mean_n - predicted_friction) <= 0.1 * predicted_friction
    assert abs(metrics.slide_mean_fz_n - cartesian.slide_mean_fz_n) <= 0.2
    # it really ran on the joints: the slide turned axis 1, the tool stayed pointing down
    assert plant.joint.joint_position_rad[0] > 0.15
    np.testing.assert_allclose(plant.joint.sensor_rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-3)


def test_incline_through_the_full_chain(
    incline_config: Irb6Config, monkeypatch: pytest.MonkeyPatch
) -> None:
    """3 degree incline through the chain: constant error as predicted (Type 1), sliding mean Fz
    within 0.2 N of the Cartesian-only run."""
    metrics, _ = _run_chain(incline_config, monkeypatch)
    cartesian = _run(incline_config)
    predicted = predicted_ramp_error_n(incline_config)
    mean = metrics.slide_last_second_mean_error_n
    assert metrics.slide_last_second_std_error_n <= 0.1 * abs(mean)
    assert abs(mean - predicted) <= 0.15 * predicted
    assert abs(metrics.slide_mean_fz_n - cartesian.slide_mean_fz_n) <= 0.2


def test_chain_plant_places_the_task_frame(flat_config: Irb6Config) -> None:
    """With the base moved in the world, the world start and surface land where they should."""
    offset = np.array([0.1, -0.2, 0.3])
    start_world = np.asarray(flat_config.task.start_position_m) + offset
    plant = JointChainPlant(
        flat_config.robot, flat_config.plant, 1.0 / 120.0, start_world, base_in_world_m=offset
    )
    np.testing.assert_allclose(plant.position, start_world, atol=1e-12)
    expected = flat_config.plant.environment.height_m - offset[2]
    assert plant.environment.surface_height(0.0) == pytest.approx(expected)
