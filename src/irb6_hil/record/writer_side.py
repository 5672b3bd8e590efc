"""The recorder's writer half: what a :class:`WriterJob` needs to write the ring into MCAP files.

The loop's :class:`~irb6_hil.record.recorder.Recorder` fills the ring and describes the log (run
directory, file header, clock offset) in a :class:`WriterJob`. A :class:`WriterSide` built from the
job and the ring does the rest: the live view's feed, the :class:`BatchWriter`, the
:class:`RingDrainer`, and the writer's counters published into the ring for ``Recorder.stats``.
It runs on a thread of the loop's process or in the control-plane process; either way it talks
to the loop only through the ring.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import structlog

from irb6_hil.errors import Irb6Error
from irb6_hil.record.codec import json_schema
from irb6_hil.record.config import RecordConfig
from irb6_hil.record.cycle_record import RecordLayout
from irb6_hil.record.drain import RingDrainer
from irb6_hil.record.live import LOOPBACK, LiveFeed, LiveViewError
from irb6_hil.record.mcap_file import FileHeader, Opener, open_binary
from irb6_hil.record.repair import repair
from irb6_hil.record.ring import (
    LOSS,
    W_CYCLES_LOST,
    W_CYCLES_WRITTEN,
    W_ERRORS,
    W_EVENTS_LOST,
    W_EVENTS_WRITTEN,
    W_FILE_OPEN,
    W_LIVE_DROPPED,
    W_LIVE_PORT,
    W_LIVE_SENT,
    W_STATE,
    WRITER_DONE,
    WRITER_FAILED,
    WRITER_RUNNING,
    RecordRing,
)
from irb6_hil.record.signals import CHANNELS
from irb6_hil.record.writer import BatchWriter


@dataclass(frozen=True, slots=True)
class WriterJob:
    """Everything about a run's log that the writer needs besides the ring."""

    config: RecordConfig
    layout: RecordLayout
    run_dir: Path
    header: FileHeader
    log_time_offset_ns: int


def next_file_index(run_dir: Path, prefix: str) -> int:
    """One past the highest ``<prefix>-NNNN.mcap`` in ``run_dir`` (1 if none): where a writer
    that takes over from a dead one starts, never overwriting what that one wrote."""
    pattern = re.compile(re.escape(prefix) + r"-(\d{4,})\.mcap")
    indices = [int(m.group(1)) for p in run_dir.iterdir() if (m := pattern.fullmatch(p.name))]
    return max(indices, default=0) + 1


class WriterSide:
    """The writer's half of one recorder. ``open`` the first file, then ``run`` until the end."""

    def __init__(
        self,
        job: WriterJob,
        ring: RecordRing,
        *,
        opener: Opener = open_binary,
        clock: Callable[[], float] = time.monotonic,
        after_pass: Callable[[], None] = lambda: None,
        periodic: Callable[[], None] = lambda: None,
        resume: bool = False,
    ) -> None:
        self._job = job
        self._ring = ring
        self._after_pass = after_pass
        self._log = structlog.get_logger("irb6_hil.record")
        self.live = self._start_live()
        self.writer = BatchWriter(
            config=job.config,
            layout=job.layout,
            run_dir=job.run_dir,
            header=job.header,
            opener=opener,
            clock=clock,
            on_loss=self._count_loss,
            log_time_offset_ns=job.log_time_offset_ns,
            live=self.live,
            first_index=next_file_index(job.run_dir, job.config.file_prefix) if resume else 1,
        )
        self.drainer = RingDrainer(
            ring, self.writer, after_pass=self._pass_done, periodic=periodic, clock=clock
        )
        self._published_files = 0
        # a writer that takes over continues the dead one's counters
        h = ring.header
        counters = (W_CYCLES_WRITTEN, W_CYCLES_LOST, W_ERRORS, W_EVENTS_WRITTEN, W_EVENTS_LOST)
        self._base = {w: int(h[w]) if resume else 0 for w in counters}
        self.repairing: threading.Thread | None = None
        if resume:
            self.repairing = self._repair_previous(
                next_file_index(job.run_dir, job.config.file_prefix)
            )

    def _repair_previous(self, next_index: int) -> threading.Thread | None:
        """Rebuild the dead writer's unfinished file (``X.repaired.mcap`` beside it, which the
        loader and ``irb6-hil log`` read in its place), on a thread: the new file is written
        meanwhile. The dead writer's unflushed cycles are in the new file."""
        path = self._job.run_dir / f"{self._job.config.file_prefix}-{next_index - 1:04d}.mcap"
        if next_index <= 1 or not path.exists():
            return None

        def run() -> None:
            try:
                result = repair(path)
            except (OSError, Irb6Error) as err:
                self._log.error("recorder_repair_failed", path=str(path), error=str(err))
                return
            if result.output is not None:
                self._log.info("recorder_repaired", path=str(result.output),
                               messages=result.messages, stopped=result.stopped)  # fmt: skip

        thread = threading.Thread(target=run, name="irb6-repair", daemon=True)
        thread.start()
        return thread

    def _count_loss(self) -> None:
        self._ring.header[LOSS] += 1  # the loop trips on it with record.on_loss: stop

    def _start_live(self) -> LiveFeed | None:
        """The live view's server process, when configured; never a reason not to record."""
        config = self._job.config
        if not config.live.enabled:
            return None
        schemas = {c.topic: json_schema(c, self._job.layout).decode() for c in CHANNELS}
        feed = LiveFeed(config.live, schemas)
        try:
            feed.spawn()
        except (OSError, LiveViewError) as err:
            self._log.error("record.live_failed", error=str(err))
            return None
        self._log.info(
            "record.live", url=f"ws://{LOOPBACK}:{config.live.port}", rate_hz=config.live.rate_hz
        )
        return feed

    def open(self) -> bool:
        """Open the first file; False (``last_error`` published) if it cannot be."""
        ok = self.writer.open_next()
        self.publish()
        self._ring.header[W_STATE] = WRITER_RUNNING if ok else WRITER_FAILED
        return ok

    def run(self, stop: threading.Event, gone: Callable[[], bool] = lambda: False) -> None:
        """Drain until the loop closes the ring (or is ``gone``), finish, report. Never raises."""
        self.drainer.run(stop, gone)
        if self.repairing is not None:
            self.repairing.join()
        if self.live is not None:
            self.live.close()
        self.publish()
        self._ring.header[W_STATE] = WRITER_DONE
        self._log.info(
            "recorder_closed",
            cycles_written=self.writer.cycles_written,
            cycles_lost_write_error=self.writer.cycles_lost,
            errors=self.writer.errors,
            events_written=self.writer.events_written,
            events_lost=self.writer.events_lost,
        )
        self._after_pass()

    def _pass_done(self) -> None:
        self.publish()
        self._after_pass()

    def publish(self) -> None:
        """The writer's counters into the ring, where ``Recorder.stats`` reads them."""
        w, h, ring = self.writer, self._ring.header, self._ring
        for path in w.files[self._published_files :]:
            ring.publish_file(int(path.stem.rsplit("-", 1)[1]))
        self._published_files = len(w.files)
        if int(h[W_ERRORS]) != self._base[W_ERRORS] + w.errors:
            ring.publish_error(w.last_error)
        base = self._base
        h[W_CYCLES_WRITTEN] = base[W_CYCLES_WRITTEN] + w.cycles_written
        h[W_CYCLES_LOST] = base[W_CYCLES_LOST] + w.cycles_lost
        h[W_ERRORS] = base[W_ERRORS] + w.errors
        h[W_EVENTS_WRITTEN] = base[W_EVENTS_WRITTEN] + w.events_written
        h[W_EVENTS_LOST] = base[W_EVENTS_LOST] + w.events_lost
        h[W_FILE_OPEN] = int(w.file is not None)
        live = self.live
        if live is not None:
            h[W_LIVE_PORT] = live.port or self._job.config.live.port
            h[W_LIVE_SENT] = live.sent
            h[W_LIVE_DROPPED] = live.dropped
