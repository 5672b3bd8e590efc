"""The recorder's consumer: takes what the loop queued in the ring, writes it, releases it.

One :class:`RingDrainer` per writer. It runs on a thread of the loop's process (offline work,
tests, embedding) or in the control-plane process (the daemon), unchanged: all it shares with the
loop is the ring. It releases ring space only for what its :class:`BatchWriter` has settled
(flushed to the file or counted lost), so a drainer started on the ring of a dead one resumes
where the file's durable part ends.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

import structlog

from irb6_hil.record.ring import (
    CLOSED,
    CONSUMER_BEAT,
    EV_HEAD,
    EV_RELEASED,
    FINAL_LOST,
    HEAD,
    RELEASED,
    RecordRing,
)
from irb6_hil.record.writer import BatchWriter

POLL_S = 0.02


class RingDrainer:
    """Moves cycles and events from ``ring`` to ``writer`` every ``POLL_S``."""

    def __init__(
        self,
        ring: RecordRing,
        writer: BatchWriter,
        *,
        after_pass: Callable[[], None] = lambda: None,
        periodic: Callable[[], None] = lambda: None,
        clock: Callable[[], float],
    ) -> None:
        self._ring = ring
        self._writer = writer
        self._after_pass = after_pass  # after each pass: publish, wake a producer waiting for room
        self._periodic = periodic  # about once a second, on the drainer's thread
        self._clock = clock
        self._taken = int(ring.header[RELEASED])
        self._rows_base = self._taken
        self._ev_taken = int(ring.header[EV_RELEASED])
        self._ev_ends: deque[int] = deque()  # byte position after each event given to the writer
        self._ev_settled = 0
        self._ev_released = self._ev_taken
        self._log = structlog.get_logger("irb6_hil.record")

    @property
    def empty(self) -> bool:
        """Nothing queued that this drainer has not taken."""
        h = self._ring.header
        return self._taken == int(h[HEAD]) and self._ev_taken == int(h[EV_HEAD])

    def run(self, stop: threading.Event, gone: Callable[[], bool] = lambda: False) -> None:
        """Drain until ``stop`` is set (or ``gone()``: the producer died) and the ring is empty
        or closed and empty; then finish the file. Never raises."""
        checked_at = self._clock()
        while True:
            stopping = stop.wait(POLL_S) or gone() or bool(self._ring.header[CLOSED])
            self._guarded(self.drain_once)
            if self._clock() - checked_at >= 1.0:
                checked_at = self._clock()
                self._guarded(self._periodic)
            if stopping and self.empty:
                break
        self._guarded(self._periodic)
        self._guarded(self.finish)

    def _guarded(self, action: Callable[[], None]) -> None:
        try:
            action()
        except Exception as err:  # the writer side must never die silently
            self._writer.errors += 1
            self._writer.last_error = f"internal: {err!r}"
            self._log.exception("recorder_internal_error")

    def drain_once(self) -> None:
        """Write what is queued, flush on time, release what is settled."""
        ring, writer = self._ring, self._writer
        batch = ring.take(self._taken, self._ev_taken)
        self._taken += len(batch.metas)
        if batch.event_ends:
            self._ev_taken = batch.event_ends[-1]
            self._ev_ends.extend(batch.event_ends)
        lost_queue = sum(m[1] for m in batch.metas)
        if lost_queue:
            self._log.warning("recorder_queue_full", lost=lost_queue, capacity=ring.shape.capacity)
        if batch.metas or batch.events:
            writer.write_batch(batch.floats, batch.ints, batch.metas, batch.events)
        writer.tick()
        self._release()
        ring.header[CONSUMER_BEAT] += 1
        self._after_pass()

    def _release(self) -> None:
        writer = self._writer
        while self._ev_settled < writer.events_settled and self._ev_ends:
            self._ev_released = self._ev_ends.popleft()
            self._ev_settled += 1
        cycles = self._rows_base + writer.rows_settled
        self._ring.release(cycles, self._ev_released)

    def finish(self) -> None:
        """The end of the run: the loss still open at close, then the file's summary."""
        h = self._ring.header
        lost, first_cycle, first_time, last_cycle = (int(v) for v in h[FINAL_LOST : FINAL_LOST + 4])
        if lost:
            self._log.warning("recorder_queue_full", lost=lost, capacity=self._ring.shape.capacity)
            self._writer.queue_loss(lost, first_cycle, last_cycle, first_time)
            h[FINAL_LOST] = 0
        self._writer.finish()
        self._release()
