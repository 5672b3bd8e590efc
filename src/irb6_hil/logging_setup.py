"""Logging with structlog: JSON lines for journald, readable lines on a terminal.

``configure_logging`` routes structlog and the standard library's ``logging`` (python-can, canopen)
through one renderer. Lines are written to stderr by a background thread from a bounded queue, so
a thread that logs (the loop thread included) never waits on a pipe or on journald; when the queue
is full a line is dropped and counted, and the count is written once there is room again.
:class:`ThrottledEvent` keeps a repeated event (an overrun) to at most one line per interval.
"""

from __future__ import annotations

import atexit
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Literal, TextIO

import structlog

LogFormat = Literal["auto", "json", "console"]
_QUEUE_LINES = 4096


class QueuedStream:
    """A write-only text stream whose ``write`` enqueues and never blocks; a thread drains it."""

    def __init__(self, target: TextIO, max_lines: int = _QUEUE_LINES) -> None:
        self._target = target
        self._queue: queue.Queue[str | None] = queue.Queue(maxsize=max_lines)
        self.dropped = 0
        self._thread = threading.Thread(target=self._drain, name="irb6-log-writer", daemon=True)
        self._thread.start()

    def write(self, text: str) -> int:
        """Queue ``text``; drop it (and count it) if the queue is full."""
        try:
            self._queue.put_nowait(text)
        except queue.Full:
            self.dropped += 1
        return len(text)

    def flush(self) -> None:
        """Nothing to do here: the writer thread flushes after each line."""

    def isatty(self) -> bool:
        """Whether the real target is a terminal."""
        return self._target.isatty()

    def close(self, timeout_s: float = 2.0) -> None:
        """Write what is queued, then stop the writer thread. May be called twice."""
        if self._thread.is_alive():
            try:
                self._queue.put(None, timeout=timeout_s)
            except queue.Full:
                return
            self._thread.join(timeout_s)

    def _drain(self) -> None:
        reported = 0
        while True:
            text = self._queue.get()
            if text is None:
                return
            try:
                if self.dropped != reported:
                    lost = self.dropped - reported
                    reported = self.dropped
                    self._target.write(f"[irb6-hil: {lost} log lines dropped, queue full]\n")
                self._target.write(text)
                self._target.flush()
            except (OSError, ValueError):  # stderr closed or broken: nowhere left to report
                return


_active_stream: QueuedStream | None = None


def _shared_processors() -> list[Any]:
    return [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        structlog.stdlib.add_logger_name,
    ]


def configure_logging(
    level: str = "info",
    fmt: LogFormat = "auto",
    stream: TextIO | None = None,
    background: bool = True,
) -> None:
    """Configure structlog and stdlib logging once for the process.

    ``fmt="auto"`` picks JSON lines unless the stream is a terminal. ``background`` writes through
    a :class:`QueuedStream` thread (start it from the main thread, before real-time set-up).
    """
    global _active_stream
    target = sys.stderr if stream is None else stream
    use_json = fmt == "json" or (fmt == "auto" and not target.isatty())
    numeric_level = logging.getLevelName(level.upper())
    if not isinstance(numeric_level, int):
        raise ValueError(f"unknown log level {level!r}")
    out: TextIO | QueuedStream = target
    if background:
        if _active_stream is not None:
            _active_stream.close()
        _active_stream = QueuedStream(target)
        out = _active_stream
        atexit.register(shutdown_logging)
    renderer: Any
    if use_json:
        renderer = structlog.processors.JSONRenderer()
        tracebacks = structlog.tracebacks.ExceptionDictTransformer(show_locals=False)
        tail: list[Any] = [structlog.processors.ExceptionRenderer(tracebacks), renderer]
    else:
        renderer = structlog.dev.ConsoleRenderer(colors=target.isatty())
        tail = [renderer]
    structlog.configure(
        processors=[
            structlog.stdlib.filter_by_level,
            *_shared_processors(),
            structlog.processors.StackInfoRenderer(),
            structlog.stdlib.ProcessorFormatter.wrap_for_formatter,
        ],
        logger_factory=structlog.stdlib.LoggerFactory(),
        wrapper_class=structlog.stdlib.BoundLogger,
        cache_logger_on_first_use=True,
    )
    handler = logging.StreamHandler(out)
    handler.setFormatter(
        structlog.stdlib.ProcessorFormatter(
            processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, *tail],
            foreign_pre_chain=_shared_processors(),
        )
    )
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(numeric_level)


def shutdown_logging() -> None:
    """Write out queued lines and stop the writer thread (at exit; may be called twice)."""
    global _active_stream
    if _active_stream is not None:
        _active_stream.close()
        _active_stream = None


class ThrottledEvent:
    """Log an event at most once per ``interval_s``; suppressed occurrences are counted.

    Call it like a log method: ``overrun(skipped=3)``. The first occurrence is logged at once; the
    ones inside the interval only bump ``suppressed``. ``poll()`` (cheap, once a cycle) logs a
    summary (the last fields, ``suppressed=N``, ``summary=True``) once the interval has passed,
    so a burst is never lost when it stops. Real-time: one clock read and a compare when idle.
    """

    __slots__ = (
        "_clock",
        "_event",
        "_interval_ns",
        "_last_fields",
        "_log",
        "_next_ns",
        "suppressed",
    )

    def __init__(
        self,
        logger: Any,
        event: str,
        interval_s: float = 1.0,
        level: str = "warning",
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self._log: Callable[..., Any] = getattr(logger, level)
        self._event = event
        self._interval_ns = int(interval_s * 1e9)
        self._clock = clock
        self._next_ns = -(2**62)
        self.suppressed = 0
        self._last_fields: dict[str, Any] = {}

    def __call__(self, **fields: Any) -> bool:
        """Record one occurrence; returns True if it was logged now."""
        now = self._clock()
        if now < self._next_ns:
            self.suppressed += 1
            self._last_fields = fields
            return False
        self._emit(now, fields)
        return True

    def poll(self) -> bool:
        """Log the suppressed count once the interval has passed; returns True if it logged."""
        if not self.suppressed:
            return False
        now = self._clock()
        if now < self._next_ns:
            return False
        self._emit(now, {**self._last_fields, "summary": True})
        return True

    def flush(self) -> bool:
        """Log the suppressed count now, whatever the interval (at shutdown)."""
        if not self.suppressed:
            return False
        self._emit(self._clock(), {**self._last_fields, "summary": True})
        return True

    def _emit(self, now: int, fields: dict[str, Any]) -> None:
        self._log(self._event, suppressed=self.suppressed, **fields)
        self.suppressed = 0
        self._next_ns = now + self._interval_ns
