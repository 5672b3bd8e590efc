"""The Recorder end to end: a 60 s run, CRC-validated read-back, metadata, rotation, loop cost."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from tests.synthetic import WrittenRun, write_run

from irb6_hil.errors import ConfigError
from irb6_hil.record import CYCLE_TOPICS, RecordConfig
from irb6_hil.record.cycle_record import CycleRecord, RecordLayout
from irb6_hil.record.recorder import Recorder
from irb6_hil.record.signals import EVENTS, META_CONFIG, META_RUN

CYCLES_60S = 7200


def _messages(path: Path) -> dict[str, list[int]]:
    """Log times per topic, read with the mcap library's reader and CRC validation."""
    times: dict[str, list[int]] = {}
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            times.setdefault(channel.topic, []).append(message.log_time)
    return times


def test_60s_run_logs_7200_messages_per_cycle_channel(run_60s: WrittenRun) -> None:
    """Exactly 7,200 messages on every per-cycle channel, log times increasing, CRCs valid."""
    assert run_60s.stats["cycles_written"] == CYCLES_60S
    assert run_60s.stats["cycles_lost"] == 0
    assert len(run_60s.files) == 1
    times = _messages(run_60s.files[0])
    for topic in CYCLE_TOPICS:
        stamps = np.array(times[topic])
        assert stamps.size == CYCLES_60S, topic
        assert np.all(np.diff(stamps) > 0), topic
    assert len(times[EVENTS]) == 2


def test_non_seeking_reader_with_crcs_reads_the_whole_file(run_60s: WrittenRun) -> None:
    """The streaming reader (no summary used) validates every chunk CRC and sees every message."""
    with run_60s.files[0].open("rb") as stream:
        reader = NonSeekingReader(stream, validate_crcs=True)
        count = sum(1 for _ in reader.iter_messages(log_time_order=False))
    assert count == CYCLES_60S * len(CYCLE_TOPICS) + 2


def test_file_opens_in_foxglove_terms(run_60s: WrittenRun) -> None:
    """JSON channels with JSON Schema, foxglove.Log events, metadata with version and config."""
    with run_60s.files[0].open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.id: s for s in summary.schemas.values()}
        for channel in summary.channels.values():
            assert channel.message_encoding == "json"
            assert schemas[channel.schema_id].encoding == "jsonschema"
            json.loads(schemas[channel.schema_id].data)
        names = {schemas[c.schema_id].name for c in summary.channels.values() if c.topic == EVENTS}
        assert names == {"foxglove.Log"}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata[META_RUN]["version"]
    assert json.loads(metadata[META_CONFIG]["json"]) == {"runtime": {"rate_hz": 120.0}}
    with run_60s.files[0].open("rb") as stream:
        events = [
            json.loads(m.data) for _s, c, m in make_reader(stream).iter_messages(topics=[EVENTS])
        ]
    assert events[0]["message"] == "IDLE -> RUNNING"
    assert set(events[0]) == {"timestamp", "level", "message", "name", "file", "line"}
    assert set(events[0]["timestamp"]) == {"sec", "nsec"}


def test_config_file_is_attached(run_dir: Path, tmp_path: Path) -> None:
    """The configuration file is an attachment of every file; metadata repeats per rotated file."""
    config_file = tmp_path / "sim.yaml"
    config_file.write_text("runtime:\n  rate_hz: 120.0\n")
    config = RecordConfig(directory=str(run_dir), per_run_directory=False, max_file_s=2.0)
    written = write_run(run_dir, 600, config=config, config_file=config_file)
    assert len(written.files) == 3
    for path in written.files:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            attachments = list(reader.iter_attachments())
        assert [a.name for a in attachments] == ["sim.yaml"]
        assert attachments[0].data == config_file.read_bytes()


def test_rotation_by_duration_gives_standalone_numbered_files(run_dir: Path) -> None:
    """max_file_s splits a run into run-0001.mcap ...; each file is a valid MCAP on its own."""
    config = RecordConfig(directory=str(run_dir), per_run_directory=False, max_file_s=10.0)
    written = write_run(run_dir, 3000, config=config)
    assert [p.name for p in written.files] == [f"run-{i:04d}.mcap" for i in range(1, 4)]
    total = 0
    for path in written.files:
        times = _messages(path)
        counts = {len(times[t]) for t in CYCLE_TOPICS}
        assert len(counts) == 1
        total += counts.pop()
    assert total == 3000
    first = np.array(_messages(written.files[0])[CYCLE_TOPICS[0]])
    assert first[-1] - first[0] < 10e9 <= first[-1] + 8_333_333 - first[0]


def test_rotation_by_size(run_dir: Path) -> None:
    """max_file_mb starts a new file once a flushed file passes the size."""
    config = RecordConfig(directory=str(run_dir), per_run_directory=False, max_file_mb=0.05)
    written = write_run(run_dir, 1200, config=config)
    assert len(written.files) >= 3
    assert written.stats["cycles_written"] == 1200
    assert all(p.stat().st_size < 0.05e6 * 2 for p in written.files)


def test_queue_shorter_than_10s_is_refused(run_dir: Path) -> None:
    """The queue must hold 10 s of cycles at the loop rate."""
    config = RecordConfig(directory=str(run_dir), queue_cycles=1200)
    with pytest.raises(ConfigError, match="queue_cycles"):
        Recorder(config, rate_hz=500.0, run_dir=run_dir)


def test_record_never_raises(run_dir: Path) -> None:
    """A record of another layout, or a record after close, returns False instead of raising."""
    config = RecordConfig(directory=str(run_dir), per_run_directory=False)
    recorder = Recorder(config, RecordLayout(n_motors=5), rate_hz=120.0, run_dir=run_dir)
    other = CycleRecord.allocate(RecordLayout(n_motors=6))
    assert recorder.record(recorder.new_record()) is False  # not open yet
    recorder.open()
    assert recorder.record(other) is False
    assert recorder.record(recorder.new_record()) is True
    recorder.close()
    recorder.close()  # twice is fine
    assert recorder.record(recorder.new_record()) is False
    assert recorder.stats()["errors"] == 1


def test_reassigned_arrays_are_reported(run_dir: Path) -> None:
    """Assigning a new array instead of filling one in place is detected off the loop, reported."""
    config = RecordConfig(directory=str(run_dir), per_run_directory=False)
    recorder = Recorder(config, rate_hz=120.0, run_dir=run_dir)
    recorder.open()
    rec = recorder.new_record()
    assert rec.unbound_arrays() == []
    rec.ctl_f = np.zeros(3)
    assert rec.unbound_arrays() == ["ctl_f"]
    recorder.record(rec)
    recorder.close()
    stats = recorder.stats()
    assert stats["errors"] == 1
    assert "ctl_f" in stats["last_error"]
