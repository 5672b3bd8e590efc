"""Every log opens in the readers users reach for, and its times are wall-clock, one period apart.

Three kinds of log: the daemon's data path (stepped offline), a run rotated into three files,
and a trace of ``irb6-hil sim --record``. Each file reads completely with the Python mcap reader
(seeking and streaming, CRCs validated) and with @mcap/core's McapIndexedReader and
McapStreamReader (what Foxglove and Lichtblick use), and its schemas and messages pass the rules of
Foxglove's JSON-schema parser (``tests.record.schema_rules``).
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from tests.record.mcap_readers import NodeReader, check_with_every_reader, node_reader
from tests.synthetic import write_run

from irb6_hil.analysis.loader import load_log
from irb6_hil.cli import main
from irb6_hil.composition import load_config
from irb6_hil.record import RecordConfig
from irb6_hil.record.signals import CYCLE_TOPICS, EVENTS, TIMING
from irb6_hil.runtime.cycle_factory import offline_cycle

RATE_HZ = 120.0
PERIOD_NS = round(1e9 / RATE_HZ)


@pytest.fixture(scope="module")
def read_node() -> NodeReader:
    """@mcap/core in node (skipped, with the reason, where node is missing)."""
    return node_reader()


def _check_times(run_dir: Path, started_ns: int, latest_ns: int | None = None) -> None:
    """Log times: the first within a second after the run started (wall-clock; no later than
    ``latest_ns`` when given), then exactly one period per cycle; the monotonic deadline logged
    beside them is one offset away."""
    run = load_log(run_dir)
    stamps = run.channels[TIMING]["log_time_ns"]
    assert 0 <= stamps[0] - started_ns < 1_000_000_000
    if latest_ns is not None:
        assert stamps[0] <= latest_ns
    assert np.all(np.diff(stamps) == PERIOD_NS)
    offsets = stamps - run.channels[TIMING]["deadline"]
    assert np.all(offsets == offsets[0])


def _every_cycle_channel(counts: dict[Path, Counter[str]], cycles: int) -> None:
    totals = {topic: sum(c[topic] for c in counts.values()) for topic in CYCLE_TOPICS}
    assert totals == dict.fromkeys(CYCLE_TOPICS, cycles)


def test_daemon_run_log_opens_in_every_reader(
    config_dir: Path, tmp_path: Path, read_node: NodeReader
) -> None:
    """The data path's log (paper task, 900 cycles): every reader reads every cycle; wall-clock
    times one period apart."""
    config = load_config(config_dir / "paper-flat.yaml", [f"record.directory={tmp_path}"])
    cycle, stepper = offline_cycle(config)
    started = time.time_ns()
    cycle.open()  # the recorder opens here: the run's start
    opened = time.time_ns()
    try:
        stepper.step()
        cycle.command("start", {})
        stepper.run_until(lambda: False, 899)
        assert cycle.recorder is not None
        run_dir = cycle.recorder.run_dir
    finally:
        cycle.close()
    files = sorted(run_dir.glob("*.mcap"))
    counts = check_with_every_reader(files, read_node)
    _every_cycle_channel(counts, 900)
    assert sum(c[EVENTS] for c in counts.values()) >= 1
    _check_times(run_dir, started, opened)


def test_rotated_run_opens_in_every_reader(tmp_path: Path, read_node: NodeReader) -> None:
    """A run rotated every 2 s into three files: each file stands alone in every reader; the log
    times run on across files one period apart."""
    started = time.time_ns()
    config = RecordConfig(directory=str(tmp_path), per_run_directory=False, max_file_s=2.0)
    written = write_run(tmp_path, 720, config=config)
    assert len(written.files) == 3
    counts = check_with_every_reader(written.files, read_node)
    _every_cycle_channel(counts, 720)
    _check_times(tmp_path, started)


def test_sim_trace_opens_in_every_reader(
    config_dir: Path, tmp_path: Path, read_node: NodeReader
) -> None:
    """`irb6-hil sim --record`: the trace opens in every reader, wall-clock times too."""
    started = time.time_ns()
    assert main(["sim", "--config", str(config_dir / "paper-flat.yaml"), "--record",
                 str(tmp_path)]) == 0  # fmt: skip
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    files = sorted(run_dir.glob("*.mcap"))
    counts = check_with_every_reader(files, read_node)
    cycles = load_log(run_dir).cycles
    assert cycles > 900
    _every_cycle_channel(counts, cycles)
    _check_times(run_dir, started)
