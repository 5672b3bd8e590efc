"""A 60 s simulated run at 120 Hz through the daemon's data path: every cycle on every channel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from tests.offline import open_offline_cycle

from irb6_hil.record.signals import CYCLE_TOPICS


def test_sixty_seconds_log_exactly_7200_cycles(config_dir: Path, tmp_path: Path) -> None:
    """The paper task, then idle, for 7,200 cycles: 7,200 messages on each per-cycle channel,
    log times strictly increasing, and the file reads back through the mcap library with its
    chunk CRCs validated."""
    # Stepped offline, cycles come about ten times faster than real time; a queue for the whole
    # minute keeps the writer thread from having to keep up with that (at 120 Hz it does).
    cycle, stepper = open_offline_cycle(
        config_dir / "paper-flat.yaml", [f"record.directory={tmp_path}", "record.queue_cycles=7300"]
    )
    try:
        stepper.step()
        cycle.command("start", {})
        stepper.run_until(lambda: False, 7199)
        assert cycle.recorder is not None
        run_dir = cycle.recorder.run_dir
    finally:
        cycle.close()
    assert cycle.snapshot()["task_done"]
    files = sorted(run_dir.glob("*.mcap"))
    assert files
    times: dict[str, list[int]] = {topic: [] for topic in CYCLE_TOPICS}
    for path in files:
        with path.open("rb") as stream:
            reader = make_reader(stream, validate_crcs=True)
            for _, channel, message in reader.iter_messages(topics=list(CYCLE_TOPICS)):
                times[channel.topic].append(message.log_time)
    for topic, stamps in times.items():
        assert len(stamps) == 7200, topic
        assert np.all(np.diff(np.array(stamps)) > 0), topic
