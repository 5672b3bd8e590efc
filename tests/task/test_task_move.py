"""The task's first phase: the free-space move to the configured start position.

Unit tests step the TaskRunner on its own (no controller, no plant); one test runs the move
through the daemon's data path on the simulator; one checks that every shipped config's
workspace boxes hold the move back from where a task ends.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from irb6_hil.composition import load_config
from irb6_hil.config.loader import validate
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.task.config import TaskConfig
from irb6_hil.task.runner import Phase, TaskRunner, move_profile

DT = 1.0 / 120.0
START = np.array([0.75, -0.15, 0.72])
NOT_ENGAGED = np.zeros(3, dtype=bool)


def _config(**overrides: object) -> TaskConfig:
    return validate(TaskConfig, {"start_position_m": START.tolist(), **overrides}, "test")


def _run_move(runner: TaskRunner, max_cycles: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """Step (cycle k at k * DT) until the move ends; the path positions and velocities of every
    move cycle. The approach begins at (len(positions) + 1) * DT."""
    positions, velocities = [], []
    for k in itertools.count(1):
        assert k < max_cycles, "the move did not end"
        sp = runner.update(k * DT, NOT_ENGAGED, runner.setpoint.path_position)
        if runner.phase is not Phase.MOVE:
            return np.array(positions), np.array(velocities)
        positions.append(sp.path_position.copy())
        velocities.append(sp.path_velocity.copy())
        assert not sp.force_axes.any(), "force control armed during the move"
    raise AssertionError("unreachable")


def test_a_move_from_below_rises_first_then_goes_straight_to_the_start() -> None:
    """From 300 mm along +y and 2 mm below the start height (where a task ends): the path first
    rises vertically, never goes below where it began, never moves sideways below the start
    height, keeps the configured speed and acceleration, ends exactly at the start position, and
    then the approach begins there with force control on z."""
    config = _config()
    here = START + np.array([0.0, 0.3, -0.002])
    runner = TaskRunner(config)
    runner.start(0.0, here)
    assert runner.phase is Phase.MOVE
    path, velocity = _run_move(runner)
    assert path[:, 2].min() >= here[2] - 1e-12
    below = path[:, 2] < START[2] - 1e-9
    assert np.allclose(path[below, :2], here[:2]), "moved sideways below the start height"
    speed = np.linalg.norm(velocity, axis=1)
    assert speed.max() <= config.move_speed_m_per_s + 1e-12
    assert speed.max() >= 0.99 * config.move_speed_m_per_s  # the long segment cruises
    accel = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / DT
    assert accel.max() <= config.move_speed_m_per_s / config.move_ramp_s * (1 + 1e-9) + 1e-9
    assert runner.phase is Phase.APPROACH
    assert np.array_equal(runner.setpoint.path_position, START)
    assert runner.setpoint.force_axes.tolist() == [False, False, True]
    assert runner.setpoint.force_setpoint[2] == config.force_setpoint_n


def test_after_the_move_the_task_runs_as_from_the_start() -> None:
    """Once the move has ended, every setpoint of the task is the one a runner started at the
    start position produces, shifted by the move's duration."""
    # durations off the cycle grid: a phase end never hinges on the rounding of k * DT
    config = _config(settle_s=0.5037, slide_distance_m=0.0213, retract_distance_m=0.0051)
    moved, direct = TaskRunner(config), TaskRunner(config)
    moved.start(0.0, START + np.array([0.02, 0.1, 0.01]))
    offset = len(_run_move(moved)[0]) + 1  # the approach began at offset * DT
    direct.start(0.0, START)
    engaged = NOT_ENGAGED.copy()
    for k in range(1, 3000):
        if k == 200:
            engaged[2] = True  # contact during the approach, for both runners alike
        a = direct.update(k * DT, engaged, direct.setpoint.path_position)
        b = moved.update((k + offset) * DT, engaged, moved.setpoint.path_position)
        assert direct.phase is moved.phase, k
        np.testing.assert_allclose(b.path_position, a.path_position, atol=1e-9, err_msg=str(k))
        np.testing.assert_allclose(b.path_velocity, a.path_velocity, atol=1e-9, err_msg=str(k))
        if direct.finished:
            break
    assert direct.phase is Phase.DONE


def test_no_move_within_the_tolerance_and_a_straight_line_from_above() -> None:
    """Within move_tolerance_m of the start the approach begins at once from where the tool is
    (the simulator starts there: the paper numbers do not change); from above the start height
    the move is one straight line that never goes below the start height."""
    config = _config()
    runner = TaskRunner(config)
    near = START + np.array([0.0005, 0.0, -0.0005])
    runner.start(0.0, near)
    assert runner.phase is Phase.APPROACH
    assert np.array_equal(runner.setpoint.path_position, near)
    runner.start(0.0, START + np.array([-0.05, 0.05, 0.08]))
    path, _ = _run_move(runner)
    assert path[:, 2].min() >= START[2] - 1e-12
    direction = path[-1] - path[0]
    off_line = np.cross(path - path[0], direction / np.linalg.norm(direction))
    assert np.abs(off_line).max() < 1e-9


@pytest.mark.parametrize("distance", [0.0002, 0.004, 0.3])
def test_move_profile_keeps_its_acceleration_whatever_the_distance(distance: float) -> None:
    """A move too short to reach the speed peaks lower instead of accelerating harder; every
    move ends at rest exactly at its distance."""
    speed, accel = 0.05, 0.1
    t = np.arange(0.0, 10.0, DT)
    profile = np.array([move_profile(x, distance, speed, accel) for x in t])
    assert profile[-1].tolist() == [distance, 0.0]
    assert profile[:, 1].max() <= speed + 1e-12
    assert (np.abs(np.diff(profile[:, 1])) / DT).max() <= accel * (1 + 1e-9)
    assert np.all(np.diff(profile[:, 0]) >= -1e-15)


def test_move_to_start_on_the_data_path(config_dir: Path, tmp_path: Path) -> None:
    """On the simulator, a task whose start lies 10 mm higher and 40 mm along y from the tool:
    the tool rises first (never below where it was), moves no faster than the move speed plus the
    position loop's correction, then runs the paper task to its end without a trip; the metrics
    in status count from the move's end."""
    config = load_config(config_dir / "sim.yaml", [f"record.directory={tmp_path}"])
    task = config.task.model_copy(
        update={"start_position_m": (0.75, -0.11, 0.73), "slide_distance_m": 0.1}
    )
    cycle, stepper = offline_cycle(config)
    cycle.open()
    try:
        stepper.step()
        z0 = float(cycle.pose.tool_m[2])
        assert cycle.command("start", {"task_config": task})["phase"] == "move"
        tool, speeds, move_cycles = [], [], 0
        while not (cycle.task_done() and cycle.is_stopped()):
            stepper.step()
            if cycle.task.phase is Phase.MOVE:
                move_cycles += 1
                tool.append(cycle.pose.tool_m.copy())
                speeds.append(float(np.linalg.norm(cycle.ctx.command.cart_velocity)))
            assert cycle.state != "FAULT", cycle.supervisor.last_trip
            assert stepper.index < 6000
        snapshot = cycle.snapshot()
    finally:
        cycle.close()
    path = np.array(tool)
    assert path[:, 2].min() >= z0 - 2e-4  # encoder resolution and servo noise
    sideways = np.linalg.norm(path[:, :2] - path[0, :2], axis=1)
    assert sideways[path[:, 2] < z0 + 0.005].max() < 1e-3, "moved sideways while still low"
    assert max(speeds) <= task.move_speed_m_per_s * 1.2
    metrics = snapshot["metrics"]
    assert metrics["task_phase"] == "done"
    assert abs(metrics["slide_mean_fz_n"] + 40.0) <= 0.5
    # the approach from 30 mm above the table at 20 mm/s meets it after about 1.5 s
    assert 1.2 <= metrics["impact_time_s"] <= 1.8, metrics["impact_time_s"]
    assert move_cycles * cycle.period_s > 0.04 / task.move_speed_m_per_s


@pytest.mark.parametrize(
    "name", ["sim.yaml", "paper-flat.yaml", "paper-incline.yaml", "robust.yaml"]
)
def test_workspace_boxes_hold_the_move_back_to_the_start(config_dir: Path, name: str) -> None:
    """Every shipped task config: the start, the end of the slide on the surface, the retract
    above it and the corner at the start height, and so every move between them, lie inside
    both workspace boxes (boxes are convex)."""
    config = load_config(config_dir / name)
    task, safety, surface = config.task, config.safety, config.plant.environment
    start = np.array(task.start_position_m)
    y_end = start[1] + task.slide_distance_m
    z_end = surface.height_m + y_end * np.tan(np.radians(surface.incline_deg))
    points = [
        start,
        np.array([start[0], y_end, z_end]),
        np.array([start[0], y_end, z_end + task.retract_distance_m]),
        np.array([start[0], y_end, start[2]]),
    ]
    for box in (safety.workspace_measured, safety.workspace_commanded):
        for point in points:
            assert np.all(point > np.array(box.min_m)) and np.all(point < np.array(box.max_m))
