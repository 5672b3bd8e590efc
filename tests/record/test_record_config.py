"""The record section of the configuration and the event helpers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from irb6_hil.analysis.loader import load_log
from irb6_hil.config.loader import validate
from irb6_hil.errors import ConfigError
from irb6_hil.record import RecordConfig
from irb6_hil.record.recorder import Recorder, run_directory


def test_defaults_and_strictness() -> None:
    """Defaults hold 10 s at 120 Hz and flush at least twice a second (a longer interval is
    refused); unknown keys and bad values fail."""
    config = validate(RecordConfig, {}, "test.yaml")
    assert config.queue_cycles >= 1200
    assert config.flush_interval_s <= 0.5
    assert config.on_loss == "continue"
    with pytest.raises(ConfigError, match="queue_cycle: unknown key"):
        validate(RecordConfig, {"queue_cycle": 10}, "test.yaml")
    with pytest.raises(ConfigError, match="on_loss"):
        validate(RecordConfig, {"on_loss": "panic"}, "test.yaml")
    with pytest.raises(ConfigError, match="flush_interval_s"):
        validate(RecordConfig, {"flush_interval_s": 0.6}, "test.yaml")


def test_run_directory_is_per_run_by_default(tmp_path: Path) -> None:
    """Each run gets a timestamped directory under record.directory unless switched off."""
    config = RecordConfig(directory=str(tmp_path))
    path = run_directory(config)
    assert path.parent == tmp_path
    assert len(path.name) == len("20260101-000000")
    flat = RecordConfig(directory=str(tmp_path), per_run_directory=False)
    assert run_directory(flat) == tmp_path


def test_trip_state_and_command_events(tmp_path: Path) -> None:
    """log_trip, log_state, log_command become foxglove.Log events that replay and analyze read."""
    config = RecordConfig(directory=str(tmp_path), per_run_directory=False)
    with Recorder(config, rate_hz=120.0, run_dir=tmp_path) as recorder:
        rec = recorder.new_record()
        rec.log_time_ns = 1_000
        recorder.record(rec)
        recorder.log_state("IDLE", "RUNNING")
        recorder.log_command("tare", {"samples": 50})
        recorder.log_trip("stale_sensor", 1, "no sample for 3 cycles", log_time_ns=2_000)
    run = load_log(tmp_path)
    assert [(e.name, e.level) for e in run.events] == [
        ("supervisor", 2),
        ("command", 2),
        ("safety", 4),
    ]
    assert json.loads(run.events[1].message) == {"args": {"samples": 50}, "command": "tare"}
    assert [t.message for t in run.trips()] == ["stale_sensor (category 1): no sample for 3 cycles"]
