"""A slow disk while recording offline: the run waits for the writer, so replay sees every cycle.

Offline runs (the stepper, replay, ``sim --record``) make cycles far faster than 120 Hz, so the
recorder's 10 s queue fills in under a second if one write stalls (an fsync on a busy CI disk).
That once cost a replay test 10 cycles of input and its bit-exact match. Here the disk hangs on
purpose, and is given back by the event the test is about, never after a guessed delay.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.analysis.test_replay import _logged, _record_run

from irb6_hil.analysis.loader import load_log
from irb6_hil.analysis.replay import replay
from irb6_hil.cli import main
from irb6_hil.record.recorder import Recorder
from irb6_hil.record.writer import BatchWriter

QUEUE_10_S = ("record.queue_cycles=1200",)  # the smallest queue allowed, full in the task
DISK_TIMEOUT_S = 60.0  # a hung test should fail, not hang CI


class HungDisk:
    """Every batch the writer thread writes waits until :meth:`give_back`; closing a recorder
    gives it back too, so that a run which never waited still ends.

    The producer's first ``record()`` waits until the writer hangs, so the writer holds at most
    that one cycle and the 1200-cycle queue is full at cycle 1200 or 1201, whatever the timing.
    """

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.stuck = threading.Event()  # the writer thread is inside a hung write
        self.back = threading.Event()
        self.lost: list[int] = []  # cycles record() did not queue
        self.on_loss: Callable[[], None] = lambda: None
        write_batch, close, record = BatchWriter.write_batch, Recorder.close, Recorder.record

        def hung_write_batch(writer: BatchWriter, *args: Any, **kwargs: Any) -> None:
            self.stuck.set()
            self.back.wait(DISK_TIMEOUT_S)
            write_batch(writer, *args, **kwargs)

        def close_and_give_back(recorder: Recorder, timeout_s: float = 30.0) -> None:
            self.give_back()
            close(recorder, timeout_s)

        def record_after_the_writer_hangs(recorder: Recorder, rec: Any) -> bool:
            queued = record(recorder, rec)
            if not self.stuck.is_set():
                assert self.stuck.wait(DISK_TIMEOUT_S), "the writer never wrote"
            if not queued:
                self.lost.append(rec.cycle_index)
                self.on_loss()
            return queued

        monkeypatch.setattr(BatchWriter, "write_batch", hung_write_batch)
        monkeypatch.setattr(Recorder, "close", close_and_give_back)
        monkeypatch.setattr(Recorder, "record", record_after_the_writer_hangs)

    def give_back(self) -> None:
        """The disk answers again."""
        self.back.set()


def test_offline_run_waits_for_a_hung_disk_and_replays_exactly(
    config_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The disk comes back only once the stepper is waiting on a full queue: nothing is lost,
    and the replay of that log is bit for bit."""
    disk = HungDisk(monkeypatch)
    wait_for_room = Recorder.wait_for_room
    waited: list[int] = []

    def wait_and_give_the_disk_back(self: Recorder, timeout_s: float = 60.0) -> bool:
        if self.queue_depth >= self.queue_capacity and not disk.back.is_set():
            waited.append(self.queue_depth)
            disk.give_back()
        return wait_for_room(self, timeout_s)

    monkeypatch.setattr(Recorder, "wait_for_room", wait_and_give_the_disk_back)
    run_dir = _record_run(config_dir, tmp_path / "run", extra=QUEUE_10_S)
    monkeypatch.undo()

    assert waited == [1200], "the stepper never met a full queue"
    assert disk.lost == []
    run = load_log(run_dir)
    assert run.gaps == []
    cycles = run.channels["/irb6/timing"]["cycle"]
    np.testing.assert_array_equal(cycles, np.arange(cycles.shape[0]))
    result = replay([run_dir], _logged(run_dir), out_dir=tmp_path / "replay")
    assert result.exact, result.first_mismatch
    assert result.lost_input_cycles == 0


def test_replay_names_the_cycles_a_recording_lost(
    config_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A producer that does not wait (as the daemon's loop must not) loses cycles to the hung
    disk; replay reports how many and from which cycle, and matches every cycle before them (the
    cycles after differ: the controller's state there came from inputs the log lacks)."""
    disk = HungDisk(monkeypatch)
    disk.on_loss = lambda: disk.give_back() if len(disk.lost) == 10 else None
    wait_for_room = Recorder.wait_for_room

    def wait_once_the_disk_is_back(self: Recorder, timeout_s: float = 60.0) -> bool:
        # so that the run goes on after the gap, and replay has cycles past it to compare
        return wait_for_room(self, timeout_s) if disk.back.is_set() else True

    monkeypatch.setattr(Recorder, "wait_for_room", wait_once_the_disk_is_back)
    run_dir = _record_run(config_dir, tmp_path / "run", extra=QUEUE_10_S)
    monkeypatch.undo()

    assert len(disk.lost) >= 10
    assert disk.lost[0] in (1200, 1201)  # the task is still running there (it ends near 1330)
    run = load_log(run_dir)
    assert sum(gap.lost for gap in run.gaps) == len(disk.lost)
    capsys.readouterr()  # the recording run's own log lines
    assert main(["replay", str(run_dir), "--out", str(tmp_path / "replay"), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["lost_input_cycles"] == len(disk.lost)
    assert report["first_lost_cycle"] == disk.lost[0]
    assert report["cycles"] > disk.lost[0]  # the run went on after the gap
    assert not report["exact"]
    assert report["first_mismatch"] >= disk.lost[0]
