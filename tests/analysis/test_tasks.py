"""A run's tasks one by one: `analyze` gives each task the metrics the daemon reported for it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.offline import open_offline_cycle

from irb6_hil.analysis import tasks as analysis_tasks
from irb6_hil.analysis.loader import load_log
from irb6_hil.analysis.log_metrics import log_metrics_input
from irb6_hil.analysis.tasks import split_tasks, task_series, task_spans
from irb6_hil.cli import main
from irb6_hil.metrics import MetricsInput
from irb6_hil.task.runner import Phase


def test_phase_names_are_the_task_runners() -> None:
    assert Phase.IDLE.value == analysis_tasks.IDLE_PHASE
    assert Phase.MOVE.value == analysis_tasks.MOVE_PHASE


def test_spans_are_the_stretches_of_non_idle_phases() -> None:
    phase = np.array(["idle", "approach", "slide", "idle", "idle", "move", "approach", "slide"])
    assert task_spans(phase) == [(1, 3), (5, 8)]
    assert task_spans(np.array(["approach", "done"])) == [(0, 2)]
    assert task_spans(np.array(["idle", "idle"])) == []


def test_a_task_counts_its_time_from_the_end_of_its_move() -> None:
    """As the daemon's task metrics: move cycles left out, the last move cycle is time 0."""
    phase = np.array(["idle", "move", "move", "approach", "approach", "idle"])
    series = MetricsInput(
        time_s=np.arange(6) * 0.5,
        force_n=np.arange(18, dtype=float).reshape(6, 3),
        force_setpoint_z_n=-40.0,
        phase=phase,
        engaged_z=np.array([False, False, False, False, True, False]),
    )
    task = task_series(series, 1, 5)
    np.testing.assert_array_equal(task.time_s, [0.5, 1.0])
    np.testing.assert_array_equal(task.force_n[:, 2], [11.0, 14.0])
    without_move = task_series(series, 3, 5)  # the cycle before the first is time 0
    np.testing.assert_array_equal(without_move.time_s, [0.5, 1.0])


SECOND_SETPOINT_N = -30.0  # the second task's own, given with its start (the configured: -40)


def _two_tasks_and_a_third_cut_off(config: Path, directory: Path) -> tuple[Path, list[Any]]:
    """Two paper tasks run to the end offline, idle between them, the second with its own force
    setpoint, then a third that the log ends in; the run's log and the metrics the daemon
    reported at the end of each task."""
    cycle, stepper = open_offline_cycle(config, [f"record.directory={directory}"])
    reported = []
    own = cycle.config.task.model_copy(update={"force_setpoint_n": SECOND_SETPOINT_N})
    try:
        stepper.run_until(lambda: False, 30)
        for args in ({}, {"task_config": own}):
            cycle.command("start", args)
            stepper.run_until(lambda: cycle.task_done() and cycle.is_stopped(), 3000)
            reported.append(cycle.snapshot()["metrics"])
            stepper.run_until(lambda: False, 40)
        cycle.command("start", {})
        stepper.run_until(lambda: False, 30)
        assert cycle.recorder is not None
        run_dir = cycle.recorder.run_dir
    finally:
        cycle.close()
    return run_dir, reported


def test_each_task_has_the_metrics_the_daemon_reported(config_dir: Path, tmp_path: Path) -> None:
    """The second task starts long after the log did, so the run-wide impact time is not its
    own; per task, the numbers are those of the daemon's status (offline: periods exact), to
    the log's resolution, saturation and the time at the bounds included. The second task's
    errors are against its own setpoint (given with its start), in the daemon and here."""
    run_dir, reported = _two_tasks_and_a_third_cut_off(
        config_dir / "paper-flat.yaml", tmp_path / "run"
    )
    log = load_log(run_dir)
    tasks = split_tasks(log_metrics_input(log), log.trips(), log.logged_force_setpoint_z())
    assert [t.index for t in tasks] == [1, 2, 3]
    assert tasks[1].start_t > tasks[0].end_t > tasks[0].start_t > 0
    assert [t.log_ends for t in tasks] == [False, False, True]
    for task, daemon in zip(tasks[:2], reported, strict=True):
        analysed = task.metrics.as_dict()
        for key, value in daemon.items():
            if key in ("task_phase", "cycles", "cycles_not_kept"):
                continue
            # the log keeps forces to 1 mN (their resolution), times exactly; the time at the
            # bounds is derived from the logged values (their rounding moves a few cycles)
            tolerance = 1e-6 if key.endswith("_s") else 1e-3
            if key.endswith("_at_bound_s"):
                tolerance = 0.2
            assert analysed[key] == pytest.approx(value, abs=tolerance), (task.index, key)
    assert tasks[1].metrics.impact_time_s < 2.0 < tasks[1].start_t
    assert reported[1]["slide_mean_fz_n"] == pytest.approx(SECOND_SETPOINT_N, abs=3.0)
    assert abs(reported[1]["slide_mean_error_n"]) < 3.0  # against -30 N, not the configured -40
    assert [daemon["cycles_not_kept"] for daemon in reported] == [0, 0]
    assert np.isnan(tasks[2].metrics.impact_time_s)  # cut off before its contact


def test_analyze_lists_the_tasks(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`analyze` prints a line per task and puts them in its JSON."""
    run_dir, _ = _two_tasks_and_a_third_cut_off(config_dir / "paper-flat.yaml", tmp_path / "r")
    capsys.readouterr()
    assert main(["analyze", str(run_dir)]) == 0
    text = capsys.readouterr().out
    assert "tasks: 3 (times from each task's start, the move left out)" in text
    lines = [line.split() for line in text.splitlines() if line.startswith("      ")][1:]
    assert [line[0] for line in lines] == ["1", "2", "3"]
    assert lines[2][2:5] == ["move,", "log", "ends"]  # cut off on its way to the start
    assert main(["analyze", "--json", str(run_dir)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [t["log_ends"] for t in report["tasks"]] == [False, False, True]
    # 30 idle cycles, then the task: its clock reads one period at its first cycle (cycle 30)
    first_task = report["tasks"][0]
    assert first_task["impact_time_s"] == pytest.approx(report["impact_time_s"] - 29 / 120)


def test_a_task_ended_by_a_trip_names_it(config_dir: Path, tmp_path: Path) -> None:
    """A non-finite force 2 s into the run trips the task; its line names the trip."""
    cycle, stepper = open_offline_cycle(
        config_dir / "paper-flat.yaml",
        [f"record.directory={tmp_path}"],
        faults=["2.0+0.05:nan_force:z"],
    )
    try:
        stepper.step()
        cycle.command("start", {})
        stepper.run_until(cycle.is_stopped, 600)
        stepper.run_until(lambda: False, 10)
        assert cycle.recorder is not None
        run_dir = cycle.recorder.run_dir
    finally:
        cycle.close()
    log = load_log(run_dir)
    (task,) = split_tasks(log.metrics_input(), log.trips())
    assert task.trips and task.trips[0].startswith("non_finite")
    assert not task.log_ends
    assert 1.9 < task.end_t < 2.1
