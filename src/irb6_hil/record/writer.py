"""The recorder's writer-thread side: encode batches, write them, flush, rotate, survive disk
errors.

Nothing here runs on the loop thread. Every OSError from the file is caught here, reported
(structlog event, counters, a gap record once a file can be written again) and turns into lost
cycles, never into an exception in the loop.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt
import structlog

from irb6_hil.record.codec import ChannelEncoder, dumps
from irb6_hil.record.config import RecordConfig
from irb6_hil.record.cycle_record import SCALAR_ATTRS, RecordLayout
from irb6_hil.record.live import LiveFeed, LiveViewError
from irb6_hil.record.mcap_file import FileHeader, LogFile, Opener
from irb6_hil.record.signals import CHANNELS, EVENTS, GAP

CYCLE = SCALAR_ATTRS.index("cycle_index")
LOG_TIME = SCALAR_ATTRS.index("log_time_ns")
ENCODE_ROWS = 16  # cycles encoded per step; the writer yields the GIL between steps
Event = tuple[int, int, str, str, str, int]  # loop time (ns), level, message, name, file, line


@dataclass(slots=True)
class Gap:
    """A run of consecutive lost cycles."""

    lost: int
    first_cycle: int
    last_cycle: int
    first_log_time_ns: int
    reason: str

    def message(self) -> bytes:
        """The gap channel's JSON."""
        return dumps(
            {
                "lost": self.lost,
                "first_cycle": self.first_cycle,
                "last_cycle": self.last_cycle,
                "reason": self.reason,
            }
        )


@dataclass(slots=True)
class _Span:
    """Cycles added to the file since its last successful flush."""

    count: int = 0
    first_cycle: int = 0
    first_log_time_ns: int = 0
    last_cycle: int = 0
    last_log_time_ns: int = 0

    def add(self, cycle: int, log_time_ns: int) -> None:
        if self.count == 0:
            self.first_cycle, self.first_log_time_ns = cycle, log_time_ns
        self.count += 1
        self.last_cycle, self.last_log_time_ns = cycle, log_time_ns


class BatchWriter:
    """Owns the open file, the numbering of files, and the writer-side counters.

    Cycles and events arrive stamped with the loop's clock; every log time written is that plus
    ``log_time_offset_ns`` (wall-clock, see ``Recorder``).
    """

    def __init__(
        self,
        *,
        config: RecordConfig,
        layout: RecordLayout,
        run_dir: Path,
        header: FileHeader,
        opener: Opener,
        clock: Callable[[], float],
        on_loss: Callable[[], None],
        log_time_offset_ns: int = 0,
        live: LiveFeed | None = None,
        first_index: int = 1,
    ) -> None:
        self._config = config
        self._live = live  # the live view, fed what is written (thinned out by the feed)
        self._offset_ns = log_time_offset_ns
        self._layout = layout
        self._run_dir = run_dir
        self._header = header
        self._opener = opener
        self._clock = clock
        self._on_loss = on_loss
        float_slices, int_slices = layout.array_slices()
        self.encoders = [ChannelEncoder(c, layout, float_slices, int_slices) for c in CHANNELS]
        self._log = structlog.get_logger("irb6_hil.record").bind(run_dir=str(run_dir))
        self.file: LogFile | None = None
        self.files: list[Path] = []
        self._next_index = first_index
        self._retry_at = 0.0
        self._unflushed = _Span()
        self._pending_gaps: list[Gap] = []
        self._gaps_in_chunk: list[Gap] = []
        self._max_bytes = int(config.max_file_mb * 1e6)
        self._max_span_ns = int(config.max_file_s * 1e9)
        self._flush_span_ns = int(config.flush_interval_s * 1e9)
        self._last_flush = clock()
        self.cycles_written = 0
        self.cycles_lost = 0
        self.events_written = 0
        self.events_lost = 0
        # Events and rows are settled once flushed to the file or counted lost: the ring
        # frees their space only then (record.ring)
        self.events_settled = 0
        self._events_unflushed = 0
        self.errors = 0
        self.last_error: str | None = None

    # -- files -----------------------------------------------------------------------------------

    def open_next(self) -> bool:
        """Open the next numbered file, write pending gap records; False (reported) on OSError."""
        path = self._run_dir / f"{self._config.file_prefix}-{self._next_index:04d}.mcap"
        index = self._next_index
        self._next_index += 1
        created: list[Path] = []

        def opener(target: Path) -> IO[bytes]:
            stream = self._opener(target)
            created.append(target)  # from here on the file is ours to remove on failure
            return stream

        try:
            self.file = LogFile(
                path=path,
                index=index,
                opener=opener,
                header=self._header,
                encoders=self.encoders,
                layout=self._layout,
                create_time_ns=time.time_ns(),
            )
        except OSError as err:
            self.file = None
            self._report(err, path, "recorder_open_failed")
            if created:  # never a file this writer did not create (another daemon's live log)
                with contextlib.suppress(OSError):  # leave no empty or half-headed file behind
                    path.unlink(missing_ok=True)
            return False
        self.files.append(path)
        self._log.info("recorder_file_opened", path=str(path))
        gaps, self._pending_gaps = self._pending_gaps, []
        for gap in gaps:
            self._write_gap(gap)
        return True

    def _write_gap(self, gap: Gap) -> None:
        assert self.file is not None
        self.file.add(self.file.channel_ids[GAP], gap.first_log_time_ns, gap.message(), 0)
        self._gaps_in_chunk.append(gap)

    def _fail(self, err: OSError) -> None:
        """The open file failed: give it up, count what it had not flushed, retry later."""
        path = self.file.path if self.file is not None else self._run_dir
        if self.file is not None:
            self.file.abandon()
            self.file = None
        span = self._unflushed
        self._unflushed = _Span()
        self.events_lost += self._events_unflushed  # they were in the abandoned chunk
        self._settle_events()
        self._pending_gaps.extend(self._gaps_in_chunk)
        self._gaps_in_chunk = []
        if span.count:
            self.cycles_lost += span.count
            self._add_gap(Gap(span.count, span.first_cycle, span.last_cycle,
                              span.first_log_time_ns, "write_error"))  # fmt: skip
            self._on_loss()
        self._report(err, path, "recorder_write_failed", lost=span.count)

    def _report(self, err: OSError, path: Path, event: str, **extra: Any) -> None:
        self.errors += 1
        self.last_error = f"{path}: {err.strerror or err}"
        self._retry_at = self._clock() + self._config.retry_interval_s
        self._log.error(event, path=str(path), error=str(err), errno=err.errno, **extra)

    def _add_gap(self, gap: Gap) -> None:
        last = self._pending_gaps[-1] if self._pending_gaps else None
        if (
            last is not None
            and last.reason == gap.reason
            and last.last_cycle + 1 == gap.first_cycle
        ):
            last.lost += gap.lost
            last.last_cycle = gap.last_cycle
        else:
            self._pending_gaps.append(gap)

    def queue_loss(
        self, lost: int, first_cycle: int, last_cycle: int, first_log_time_ns: int
    ) -> None:
        """Cycles the loop dropped on a full queue with no later cycle to carry them (at close);
        ``first_log_time_ns`` on the loop's clock."""
        first_log_time_ns += self._offset_ns
        self._add_gap(Gap(lost, first_cycle, last_cycle, first_log_time_ns, "queue_full"))
        if self.file is None:
            return
        gaps, self._pending_gaps = self._pending_gaps, []
        try:
            for gap in gaps:
                self._write_gap(gap)
        except OSError as err:
            self._fail(err)

    @property
    def rows_settled(self) -> int:
        """Cycles given to this writer that are in a flushed chunk or counted lost."""
        return self.cycles_written + self.cycles_lost

    def _settle_events(self) -> None:
        self.events_settled += self._events_unflushed
        self._events_unflushed = 0

    def _lose(self, cycle: int, log_time_ns: int) -> None:
        self.cycles_lost += 1
        self._add_gap(Gap(1, cycle, cycle, log_time_ns, "write_error"))

    # -- per batch -------------------------------------------------------------------------------

    def write_batch(
        self,
        floats: npt.NDArray[np.float64],
        ints: npt.NDArray[np.int64],
        metas: Sequence[tuple[Any, ...]],
        events: list[Event],
    ) -> None:
        """Encode and write a batch of cycles with the events that arrived with them."""
        events.sort(key=lambda e: e[0])
        ev = 0
        lost_before = self.cycles_lost
        for start in range(0, len(metas), ENCODE_ROWS):
            rows = metas[start : start + ENCODE_ROWS]
            scalars = [m[0] for m in rows]
            encoded: list[list[bytes]] | None = None
            if self.file is not None:
                sub = slice(start, start + ENCODE_ROWS)
                encoded = [e.encode(floats[sub], ints[sub], scalars) for e in self.encoders]
            for r, meta in enumerate(rows):
                t = int(meta[0][LOG_TIME])
                while ev < len(events) and events[ev][0] <= t:
                    self._write_event(events[ev])
                    ev += 1
                self._write_row(meta, encoded, r)
            os.sched_yield()  # releases the GIL: let a waiting loop thread take it
        for event in events[ev:]:
            self._write_event(event)
        if self.cycles_lost > lost_before:
            self._on_loss()

    def _write_row(self, meta: tuple[Any, ...], encoded: list[list[bytes]] | None, r: int) -> None:
        scalars = meta[0]
        cycle, t = int(scalars[CYCLE]), int(scalars[LOG_TIME]) + self._offset_ns
        if meta[1]:  # cycles the loop dropped on a full queue, just before this one
            first_time = meta[3] + self._offset_ns
            self._add_gap(Gap(meta[1], meta[2], meta[4], first_time, "queue_full"))
        if self.file is None or encoded is None:
            self._lose(cycle, t)
            return
        added = False
        try:
            file = self.file
            if (
                file.first_log_time_ns is not None
                and t - file.first_log_time_ns >= self._max_span_ns
            ):
                self.rotate()
                if self.file is None:
                    self._lose(cycle, t)
                    return
                file = self.file
            gaps, self._pending_gaps = self._pending_gaps, []
            for gap in gaps:
                self._write_gap(gap)
            ids = file.channel_ids
            for encoder, messages in zip(self.encoders, encoded, strict=True):
                file.add(ids[encoder.channel.topic], t, messages[r], cycle)
            if self._live is not None:
                self._feed_live(t, encoded, r)
            self._unflushed.add(cycle, t)
            added = True
            if t - self._unflushed.first_log_time_ns >= self._flush_span_ns:
                self.flush()
        except OSError as err:
            self._fail(err)
            if not added:  # failed part-way through this cycle's messages
                self._lose(cycle, t)

    def _feed_live(self, log_time_ns: int, encoded: list[list[bytes]], row: int) -> None:
        """Hand this cycle's messages to the live view; a server that failed is logged once."""
        live = self._live
        assert live is not None
        try:
            if not live.poll_ready():
                return
        except LiveViewError as err:
            self._live = None
            self._log.error("record.live_failed", error=str(err))
            return
        for encoder, messages in zip(self.encoders, encoded, strict=True):
            live.publish(encoder.channel.topic, log_time_ns, messages[row])

    def _write_event(self, event: Event) -> None:
        if self.file is None:
            self.events_lost += 1
            self.events_settled += 1
            return
        loop_time, level, message, name, file_name, line = event
        log_time = loop_time + self._offset_ns
        data = dumps(
            {
                "timestamp": {"sec": log_time // 1_000_000_000, "nsec": log_time % 1_000_000_000},
                "level": level,
                "message": message,
                "name": name,
                "file": file_name,
                "line": line,
            }
        )
        try:
            self.file.add(self.file.channel_ids[EVENTS], log_time, data, 0)
            self.events_written += 1
            self._events_unflushed += 1
        except OSError as err:
            self._fail(err)
            self.events_lost += 1
            self.events_settled += 1

    # -- timer driven ----------------------------------------------------------------------------

    def flush(self) -> None:
        """Close the chunk, write and (per config) fsync it; rotate past the size limit."""
        self._last_flush = self._clock()
        if self.file is None:
            return
        try:
            self.file.flush(self._config.fsync)
        except OSError as err:
            self._fail(err)
            return
        self.cycles_written += self._unflushed.count
        self._unflushed = _Span()
        self._settle_events()
        self._gaps_in_chunk = []
        if self.file.bytes_at_flush >= self._max_bytes:
            self.rotate()

    def tick(self) -> None:
        """Called by the writer thread after each batch: flush on time, retry a failed file."""
        now = self._clock()
        if now - self._last_flush >= self._config.flush_interval_s:
            self.flush()
        if self.file is None and now >= self._retry_at:
            self.open_next()

    def rotate(self) -> None:
        """Finish the current file and start the next one."""
        self.finish()
        self.open_next()

    def finish(self) -> None:
        """Write the summary of the current file and close it."""
        if self.file is None:
            return
        try:
            self.file.finish(self._config.fsync)
        except OSError as err:
            self._fail(err)
            return
        self.file = None
        self.cycles_written += self._unflushed.count
        self._unflushed = _Span()
        self._settle_events()
        self._gaps_in_chunk = []
