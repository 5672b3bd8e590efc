"""Disk errors and a full queue: the loop is never blocked, the loss is reported and acted on."""

from __future__ import annotations

import contextlib
import errno
import io
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest
from structlog.testing import capture_logs
from tests.synthetic import write_run

from irb6_hil.analysis.loader import load_log
from irb6_hil.record import RecordConfig
from irb6_hil.record.recorder import Recorder

FAST_HZ = 1200.0  # paced fast so that a run with a retry lasts seconds, not minutes


class FailingFile(io.RawIOBase):
    """A real file that raises ENOSPC once ``budget`` bytes have been written."""

    def __init__(self, path: Path, budget: int) -> None:
        self._file = path.open("xb")
        self._budget = budget
        self.written = 0

    def writable(self) -> bool:
        return True

    def write(self, data: object) -> int:
        view = memoryview(data)  # type: ignore[arg-type]
        if self.written + len(view) > self._budget:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.written += len(view)
        return self._file.write(view)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        super().close()
        self._file.close()


class HangingFile(io.RawIOBase):
    """A real file whose writes, once ``hang`` is called, wait inside write() until ``release``."""

    def __init__(self, path: Path) -> None:
        self._file = path.open("xb")
        self._hanging = False
        self._released = threading.Event()
        self.entered = threading.Event()  # the writer is stuck in write()

    def hang(self) -> None:
        self._hanging = True

    def release(self) -> None:
        self._released.set()

    def writable(self) -> bool:
        return True

    def write(self, data: object) -> int:
        if self._hanging:
            self.entered.set()
            self._released.wait()
        return self._file.write(memoryview(data))  # type: ignore[arg-type]

    def tell(self) -> int:
        return self._file.tell()

    def close(self) -> None:
        self._released.set()
        super().close()
        self._file.close()


@contextlib.contextmanager
def switch_interval(seconds: float) -> Iterator[None]:
    """The GIL switch interval the daemon should run with (see the recorder's notes)."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def _fast_config(run_dir: Path, **extra: object) -> RecordConfig:
    return RecordConfig(
        directory=str(run_dir),
        per_run_directory=False,
        queue_cycles=int(10 * FAST_HZ),
        retry_interval_s=0.05,
        **extra,  # type: ignore[arg-type]
    )


@pytest.mark.realtime  # paced on the wall clock: the reopen must come before the run ends
@pytest.mark.parametrize("on_loss", ["continue", "stop"])
def test_write_error_is_reported_and_recovered_from(run_dir: Path, on_loss: str) -> None:
    """ENOSPC mid-file: record() stays fast, the loss is counted and logged, a gap follows."""
    calls: list[Path] = []

    def opener(path: Path) -> IO[bytes]:
        calls.append(path)
        if len(calls) == 1:
            return FailingFile(path, budget=120_000)  # type: ignore[return-value]
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return path.open("xb")

    with capture_logs() as logs, switch_interval(0.0005):
        written = write_run(
            run_dir, 3000, config=_fast_config(run_dir, on_loss=on_loss), opener=opener,
            rate_hz=FAST_HZ, pace=True,
        )  # fmt: skip
    stats = written.stats
    assert written.record_ns.size == 3000  # record() returned for every cycle
    assert stats["errors"] >= 2
    assert "No space left on device" in stats["last_error"]
    assert stats["cycles_lost"] > 0
    assert stats["cycles_written"] + stats["cycles_lost"] == 3000
    assert written.recorder.loss_trip_requested is (on_loss == "stop")
    events = [e["event"] for e in logs]
    assert "recorder_write_failed" in events
    assert "recorder_open_failed" in events
    assert [p.name for p in written.files] == ["run-0001.mcap", "run-0003.mcap"]
    run = load_log(run_dir)
    # run-0001 was given up without a footer: what it lost is in the gap records, and the run
    # ends in run-0003, finished, so the run's tail is whole
    assert not run.truncated
    assert run.cycles == stats["cycles_written"]
    assert sum(g.lost for g in run.gaps) == stats["cycles_lost"]
    assert {g.reason for g in run.gaps} == {"write_error"}
    cycles = run.channels["/irb6/timing"]["cycle"]
    lost = {c for g in run.gaps for c in range(g.first_cycle, g.last_cycle + 1)}
    assert set(cycles.tolist()) | lost == set(range(3000))


@pytest.mark.timeout(120)  # a record() that waited for the writer would hang here: fail instead
@pytest.mark.parametrize("on_loss", ["continue", "stop"])
def test_full_queue_drops_cycles_without_blocking(run_dir: Path, on_loss: str) -> None:
    """A disk that hangs inside write(): while the writer thread is stuck there, record() keeps
    returning (False once the queue is full) for every cycle, so the loop never waits for the
    disk; the lost cycles are counted, logged and written as a gap record once the disk answers.
    Deterministic: the disk is released by the producer itself, after the queue has overflowed."""
    config = RecordConfig(directory=str(run_dir), per_run_directory=False, on_loss=on_loss,
                          queue_cycles=1200)  # fmt: skip
    files: list[HangingFile] = []

    def opener(path: Path) -> IO[bytes]:
        files.append(HangingFile(path))
        return files[-1]  # type: ignore[return-value]

    cycles = 4000
    release_at = 3000  # well past the 10 s (1200-cycle) queue

    def hang_then_release(recorder: object, index: int) -> None:
        if index == 0:
            files[0].hang()  # the header is written; every later write hangs
        elif index == release_at:
            assert files[0].entered.wait(30.0), "the writer never reached the disk"
            files[0].release()

    with capture_logs() as logs:
        written = write_run(
            run_dir, cycles, config=config, wait_for_space=False, opener=opener,
            on_cycle=hang_then_release,
        )  # fmt: skip
    stats = written.stats
    assert written.record_ns.size == cycles  # every record() call returned
    assert stats["cycles_lost_queue_full"] > 0
    assert written.accepted == cycles - stats["cycles_lost_queue_full"]
    assert stats["cycles_written"] == written.accepted
    assert written.recorder.loss_trip_requested is (on_loss == "stop")
    assert any(e["event"] == "recorder_queue_full" for e in logs)
    run = load_log(run_dir)
    assert run.cycles == written.accepted
    assert sum(g.lost for g in run.gaps) == stats["cycles_lost_queue_full"]
    assert {g.reason for g in run.gaps} == {"queue_full"}


def test_wait_for_room_holds_an_offline_producer_until_the_writer_drains(run_dir: Path) -> None:
    """A producer faster than real time (replay, offline stepping) waits for room instead of
    losing cycles: with the disk hung and the queue full, wait_for_room says no at once; after the
    disk answers it says yes, and the log holds every cycle with no gap."""
    config = RecordConfig(directory=str(run_dir), per_run_directory=False)
    files: list[HangingFile] = []

    def opener(path: Path) -> IO[bytes]:
        files.append(HangingFile(path))
        return files[-1]  # type: ignore[return-value]

    recorder = Recorder(config, rate_hz=120.0, run_dir=run_dir, opener=opener)
    recorder.open()
    rec = recorder.new_record()
    files[0].hang()
    rec.cycle_index, rec.log_time_ns = 0, 1_000_000_000
    assert recorder.record(rec)
    assert files[0].entered.wait(30.0), "the writer never reached the disk"
    # the writer has taken cycle 0 and hangs in write(); cycle 0 keeps its slot until the file
    # holds it durably, so the next capacity - 1 cycles fill the queue
    for k in range(1, recorder.queue_capacity):
        assert recorder.wait_for_room(timeout_s=0.0)
        rec.cycle_index, rec.log_time_ns = k, 1_000_000_000 + k * 8_333_333
        assert recorder.record(rec)
    assert not recorder.wait_for_room(timeout_s=0.0)
    files[0].release()
    assert recorder.wait_for_room(timeout_s=30.0)
    last = recorder.queue_capacity
    rec.cycle_index, rec.log_time_ns = last, 1_000_000_000 + last * 8_333_333
    assert recorder.record(rec)
    recorder.close()
    assert recorder.stats()["cycles_lost"] == 0
    run = load_log(run_dir)
    assert run.cycles == last + 1
    assert run.gaps == []


def test_wait_for_room_returns_once_the_recorder_is_closed(run_dir: Path) -> None:
    """A closed recorder takes no cycles: waiting for room ends at once with False."""
    recorder = Recorder(RecordConfig(directory=str(run_dir), per_run_directory=False),
                        rate_hz=120.0, run_dir=run_dir)  # fmt: skip
    recorder.open()
    assert recorder.wait_for_room(timeout_s=0.0)
    recorder.close()
    assert not recorder.wait_for_room(timeout_s=30.0)


@pytest.fixture
def small_tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 128 KiB tmpfs, if this machine lets us mount one (root, no container restriction)."""
    mount_point = tmp_path / "small"
    mount_point.mkdir()
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=128k", "tmpfs", str(mount_point)],
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        pytest.skip(
            f"cannot mount a small tmpfs here: {result.stderr.strip() or result.returncode}"
        )
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


@pytest.mark.realtime
def test_full_filesystem(small_tmpfs: Path) -> None:
    """A real full filesystem: the loop goes on, loss is reported, recording resumes when freed."""
    run_dir = small_tmpfs / "run"

    freed_at: list[int] = []

    def free_space(recorder: Recorder, index: int) -> None:
        # Once the recorder has reported the full disk, the operator deletes the full file.
        # (Deleting it at a fixed cycle raced the disk filling up: when the file was still open
        # then, its space stayed in use until the write failed at close, too late to resume.)
        if not freed_at and recorder.stats()["errors"] >= 1:
            (run_dir / "run-0001.mcap").unlink(missing_ok=True)
            freed_at.append(index)
        elif freed_at and not recorder.stats()["file_open"]:
            # The writer retries every 0.05 s: each cycle waits 10 ms until a file is open again
            # (at most 30 s in all), so that the run cannot end before the retry on a loaded
            # machine. The test fails below if the writer never resumed.
            time.sleep(0.01)

    with switch_interval(0.0005):
        written = write_run(
            run_dir, 3000, config=_fast_config(run_dir, on_loss="stop"), rate_hz=FAST_HZ,
            pace=True, on_cycle=free_space,
        )  # fmt: skip
    stats = written.stats
    assert written.record_ns.size == 3000  # record() returned for every cycle
    assert stats["errors"] >= 1
    assert "No space left on device" in stats["last_error"]
    assert stats["cycles_lost"] > 0
    assert written.recorder.loss_trip_requested
    assert freed_at, "the disk never filled up"
    assert list(run_dir.glob("*.mcap")), "recording never resumed after the space was freed"
    run = load_log(run_dir)
    assert sum(g.lost for g in run.gaps) >= 1
