"""The data path's parts on their own: the event log, the task session, commands before open."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import structlog
from structlog.testing import capture_logs

from irb6_hil.composition import load_config
from irb6_hil.errors import Irb6Error
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_recording import MAX_KEPT_TRIPS, EventLog
from irb6_hil.runtime.cycle_task import TRACE_MARGIN_S, TaskSession
from irb6_hil.safety.events import EVENT_STATE, EVENT_TRIP, SafetyEvent


class _Recorder:
    """What EventLog asks of a recorder, noted in order."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def log_trip(self, reason: str, category: int, message: str) -> None:
        self.calls.append(("trip", reason, category, message))

    def log_state(self, previous: str, state: str) -> None:
        self.calls.append(("state", previous, state))

    def log(self, level: int, text: str) -> None:
        self.calls.append(("log", level, text))


def test_the_event_log_keeps_the_first_trips_and_passes_every_event_on() -> None:
    """Every event reaches the structured log and the recorder (a trip as a trip, a state change
    as a state, anything else as a text line); ``trips`` keeps the first MAX_KEPT_TRIPS only."""
    events = EventLog(structlog.get_logger("test"))
    recorder = _Recorder()
    trips = [SafetyEvent(EVENT_TRIP, i, "force_ceiling", 0, f"trip {i}") for i in range(70)]
    others = [
        SafetyEvent(EVENT_STATE, 70, state="FAULT", previous_state="RUNNING"),
        SafetyEvent("clamp_started", 71, reason="acceleration"),
    ]
    with capture_logs() as logs:
        events.write([*trips, *others], recorder)  # type: ignore[arg-type]
    assert len(events.trips) == MAX_KEPT_TRIPS == 64
    assert events.trips[0]["message"] == "trip 0" and events.trips[-1]["message"] == "trip 63"
    assert len(logs) == 72 and logs[0]["event"] == "safety.trip"
    assert recorder.calls[0] == ("trip", "force_ceiling", 0, "trip 0")
    assert recorder.calls[70] == ("state", "RUNNING", "FAULT")
    assert recorder.calls[71] == ("log", 3, "clamp_started: acceleration")


def test_a_finished_task_reports_its_metrics_and_an_ended_one_none(config_dir: Path) -> None:
    """finish() closes the task with its metrics (against the configured setpoint) and the stop
    message the cycle passes on; a task a stop ends early has no metrics; idle reads "idle"."""
    config = load_config(config_dir / "sim.yaml")
    session = TaskSession(config.task, 1 / 120)
    assert session.phase == "idle"
    session.begin(np.asarray(config.task.start_position_m))
    assert session.active and session.phase == session.runner.phase.value != "idle"
    for _ in range(10):
        session.setpoint(1 / 120, np.zeros(3, dtype=bool), np.zeros(3))
        session.observe(np.zeros(3), False, False, np.zeros(9, dtype=bool))
    message = session.finish()
    assert message == f"task {session.runner.phase.value}"
    assert session.done and not session.active and session.phase == "idle"
    assert (
        session.metrics is not None and session.metrics["task_phase"] == session.runner.phase.value
    )
    session.begin(np.asarray(config.task.start_position_m))
    assert session.metrics is None and not session.done
    session.end_early()
    assert not session.active and session.metrics is None and not session.done


def test_a_command_before_open_is_refused_naming_it(config_dir: Path) -> None:
    """The commands act on the opened drivers: before open() a command is refused with an
    Irb6Error that names it, and nothing is opened."""
    cycle = DataPathCycle(load_config(config_dir / "sim.yaml", ["record.enabled=false"]))
    with pytest.raises(Irb6Error, match="start refused: the data path is not open"):
        cycle.command("start", {})
    assert cycle.drivers is None and cycle.state == "IDLE"


def test_a_started_task_is_judged_by_its_own_setpoint_and_cycles_past_the_trace_are_counted(
    config_dir: Path,
) -> None:
    """The trace is sized for the configured task (its longest duration and a margin); a task
    loaded by a start compares against its own force setpoint, and the cycles of a task longer
    than the trace are counted in its metrics, never written past the arrays' end."""
    config = load_config(config_dir / "sim.yaml")
    session = TaskSession(config.task, 1 / 120)
    assert session.force_setpoint_n == config.task.force_setpoint_n
    expected = (config.task.longest_duration_s() + TRACE_MARGIN_S) * 120
    assert session.trace.capacity == math.ceil(expected)
    slow = config.task.model_copy(update={"force_setpoint_n": -25.0})
    session.load(slow)
    session.begin(np.asarray(config.task.start_position_m))
    engaged = np.ones(3, dtype=bool)
    for _ in range(session.trace.capacity + 7):
        session.setpoint(1 / 120, engaged, np.zeros(3))
        session.observe(np.array([0.0, 0.0, -25.0]), True, False, np.zeros(9, dtype=bool))
    session.finish()
    assert session.metrics is not None
    assert session.metrics["cycles_not_kept"] == 7
    assert session.trace.count == session.trace.capacity
    assert session.force_setpoint_n == -25.0
