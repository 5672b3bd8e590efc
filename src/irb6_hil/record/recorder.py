"""The MCAP flight recorder's loop side: a shared-memory ring the loop copies each cycle into.

Loop thread (real-time): :meth:`Recorder.record` copies the record's two flat buffers into a ring
slot and snapshots its scalars in one ``attrgetter`` call, a few microseconds; :meth:`Recorder.log`
copies an event into the ring's event bytes. Neither blocks, touches the disk or raises. When the
ring is full the cycle is dropped and counted; the next cycle that fits carries the count, and the
writer turns it into a gap record. The writer half (``record.writer_side``), on its own thread or
in another process: every ~20 ms it takes all filled slots, encodes and writes them, closes a
chunk (zstd) at least every ``flush_interval_s`` and fsyncs, rotates files, and survives disk
errors (see ``record.writer``).
"""

from __future__ import annotations

import json
import operator
import platform
import threading
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import mcap
import structlog

from irb6_hil import __version__
from irb6_hil.errors import ConfigError, Irb6Error
from irb6_hil.record.config import RecordConfig
from irb6_hil.record.cycle_record import SCALAR_ATTRS, CycleRecord, RecordLayout
from irb6_hil.record.mcap_file import FileHeader, Opener, open_binary
from irb6_hil.record.ring import (
    CLOSED,
    EV_DROPPED,
    FINAL_LOST,
    HEAD,
    LOSS,
    QUEUE_LOST,
    RECORD_ERRORS,
    RELEASED,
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
    WRITER_RUNNING,
    RecordRing,
)
from irb6_hil.record.signals import LOG_ERROR, LOG_INFO, LOG_WARNING, META_CLOCK_OFFSET, META_FLUSH
from irb6_hil.record.writer_side import WriterJob, WriterSide

MIN_QUEUE_S = 10.0


class RecorderError(Irb6Error):
    """The recorder could not start (run directory, first file, config file)."""


def run_directory(config: RecordConfig, now: datetime | None = None) -> Path:
    """Where a run started now writes its files."""
    base = Path(config.directory)
    if not config.per_run_directory:
        return base
    stamp = (now or datetime.now(UTC)).strftime("%Y%m%d-%H%M%S")
    return base / stamp


MAX_RUNS_PER_SECOND = 100


def claim_run_directory(config: RecordConfig, now: datetime | None = None) -> Path:
    """Create this run's directory, exclusively: a run that finds the second's name taken (another
    daemon started in the same second) takes ``<stamp>-2``, ``-3``, ... so that no two runs ever
    share a directory. Without ``per_run_directory`` the base directory is shared, as configured.
    """
    path = run_directory(config, now)
    if not config.per_run_directory:
        path.mkdir(parents=True, exist_ok=True)
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, MAX_RUNS_PER_SECOND + 1):
        candidate = path if n == 1 else path.with_name(f"{path.name}-{n}")
        try:
            candidate.mkdir()  # atomic: exactly one creator succeeds
        except FileExistsError:
            continue
        return candidate
    raise FileExistsError(f"{MAX_RUNS_PER_SECOND} runs already started in {path.name}")


class WriterHost(Protocol):
    """Runs a recorder's writer half somewhere else (the daemon's control-plane process)."""

    def start_writer(self, job: WriterJob, ring: RecordRing) -> None:
        """Hand the job and the ring over; return once the first file is open (or raise
        RecorderError saying why not)."""

    def writer_alive(self) -> bool:
        """False once the writer is known to be gone (its process died)."""

    @property
    def losses(self) -> int:
        """How many times a writer was lost so far (each one a loss for record.on_loss)."""


class Recorder:
    """Records every cycle to numbered MCAP files. Construct and :meth:`open` at start-up.

    ``record``, ``log*``, ``loss_trip_requested`` are for the loop thread; ``stats`` may be called
    from any thread; ``open`` and ``close`` block and belong to start-up and shutdown;
    ``wait_for_room`` blocks too: for producers faster than real time, never the daemon's loop.

    The queue is a :class:`~irb6_hil.record.ring.RecordRing` in shared memory. Its writer half
    (:class:`~irb6_hil.record.writer_side.WriterSide`) runs on a thread of this process, or, given
    a ``writer_host``, wherever that host puts it (the daemon: its control-plane process).

    Records and events carry times on ``loop_clock_ns``, the clock of the loop's deadlines (the
    daemon's: CLOCK_MONOTONIC). ``open`` takes CLOCK_REALTIME minus that clock once, and every log
    time is the loop time plus this offset (``log_time_offset_ns``, also in the run metadata):
    wall-clock at each deadline, one period apart. A simulated loop passes its own clock (its
    time now, when the recorder opens).
    """

    def __init__(
        self,
        config: RecordConfig,
        layout: RecordLayout | None = None,
        *,
        rate_hz: float,
        run_dir: Path | None = None,
        resolved_config_json: str = "{}",
        config_file: Path | None = None,
        run_metadata: Mapping[str, str] | None = None,
        opener: Opener = open_binary,
        clock: Callable[[], float] = time.monotonic,
        loop_clock_ns: Callable[[], int] = time.monotonic_ns,
        writer_host: WriterHost | None = None,
    ) -> None:
        if config.queue_cycles < MIN_QUEUE_S * rate_hz:
            raise ConfigError(
                f"record.queue_cycles: {config.queue_cycles} holds less than {MIN_QUEUE_S:g} s "
                f"at {rate_hz:g} Hz (need {int(MIN_QUEUE_S * rate_hz)})"
            )
        self.config = config
        self.layout = layout or RecordLayout()
        self._claim_run_dir = run_dir is None  # the name is taken (created) in open()
        self.run_dir = run_dir if run_dir is not None else run_directory(config)
        self._rate_hz = rate_hz
        self._resolved_config_json = resolved_config_json
        self._config_file = config_file
        self._run_metadata = dict(run_metadata or {})
        self._opener = opener
        self._clock = clock
        self._loop_clock_ns = loop_clock_ns
        self._host = writer_host
        self.log_time_offset_ns = 0  # set by open()
        self._stop_on_loss = config.on_loss == "stop"
        self._capacity = config.queue_cycles
        self._ring = RecordRing.create(self.layout, self._capacity)
        self._header = self._ring.header
        self._snapshot = operator.attrgetter(*SCALAR_ATTRS)
        self._no_loss = (0, 0, 0, 0)
        self._lost_run = 0
        self._lost_first: tuple[int, int] = (0, 0)
        self._lost_last = 0
        self._loss_local = False  # a full queue with on_loss: stop
        self._loss_seen = 0  # the ring's loss count when last cleared
        self._host_losses_seen = 0
        self._last_log_time = 0
        self._last_record: CycleRecord | None = None
        self._unbound_error: str | None = None
        self._side: WriterSide | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        # Notified by the writer thread after each pass. Only wait_for_room takes it, so the loop
        # thread's record() stays lock-free.
        self._room = threading.Condition()
        self._open = False
        self._closed = False
        self._log = structlog.get_logger("irb6_hil.record")

    # -- start-up and shutdown -------------------------------------------------------------------

    def new_record(self) -> CycleRecord:
        """A record with this recorder's layout, for the loop to own and fill every cycle."""
        return CycleRecord.allocate(self.layout)

    def open(self) -> None:
        """Create the run directory, open the first file and start the writer half."""
        if self._open:
            return
        # One offset for the whole run: log times are wall-clock at each deadline, and steps
        # between cycles stay exactly the loop's period (a clock step while running moves nothing).
        self.log_time_offset_ns = time.time_ns() - self._loop_clock_ns()
        try:
            if self._claim_run_dir:
                self.run_dir = claim_run_directory(self.config)
            else:
                self.run_dir.mkdir(parents=True, exist_ok=True)
            config_bytes = self._config_file.read_bytes() if self._config_file else None
        except OSError as err:
            reason = err.strerror or str(err)
            raise RecorderError(f"{self.run_dir}: cannot prepare the log: {reason}") from err
        header = FileHeader(
            run_metadata=self._metadata(),
            resolved_config_json=self._resolved_config_json,
            config_file_name=self._config_file.name if self._config_file else "",
            config_file_bytes=config_bytes,
            library=f"irb6-hil {__version__}; mcap {mcap.__version__}",
        )
        job = WriterJob(self.config, self.layout, self.run_dir, header, self.log_time_offset_ns)
        if self._host is not None:
            self._host.start_writer(job, self._ring)
            self._open = True
            return
        side = WriterSide(job, self._ring, opener=self._opener, clock=self._clock,
                          after_pass=self._notify_room, periodic=self._check_record)  # fmt: skip
        if not side.open():
            if side.live is not None:
                side.live.close()
            raise RecorderError(
                f"{self.run_dir}: cannot open the first log file: {side.writer.last_error}"
            )
        self._side = side
        self._thread = threading.Thread(
            target=side.run, args=(self._stopping,), name="irb6-recorder", daemon=True
        )
        self._open = True
        self._thread.start()

    def _metadata(self) -> dict[str, str]:
        meta = {
            "software": "irb6-hil",
            "version": __version__,
            "python": platform.python_version(),
            "host": platform.node(),
            "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "run_id": self.run_dir.name,
            "rate_hz": repr(self._rate_hz),
            "n_motors": str(self.layout.n_motors),
            "n_joints": str(self.layout.n_joints),
            META_CLOCK_OFFSET: str(self.log_time_offset_ns),
            META_FLUSH: repr(self.config.flush_interval_s),
        }
        meta.update(self._run_metadata)
        return meta

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued, finish the file, stop the writer. May be called twice."""
        if self._closed or not self._open:
            self._closed = True
            return
        self._closed = True
        self._check_record()
        h = self._header
        if self._lost_run:  # the queue was still full when the loop stopped recording
            first_cycle, first_time = self._lost_first
            h[FINAL_LOST : FINAL_LOST + 4] = (self._lost_run, first_cycle, first_time,
                                              self._lost_last)  # fmt: skip
            self._lost_run = 0
        h[CLOSED] = 1
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._log.error("recorder_close_timeout", timeout_s=timeout_s)
            return
        self._await_remote_writer(timeout_s)

    def _await_remote_writer(self, timeout_s: float) -> None:
        """Wait for the writer elsewhere to finish the file (shutdown: a short sleep loop)."""
        deadline = time.monotonic() + timeout_s
        host = self._host
        while int(self._header[W_STATE]) == WRITER_RUNNING:
            if host is not None and not host.writer_alive():
                self._log.error("recorder_writer_gone", queued=self.queue_depth)
                return
            if time.monotonic() >= deadline:
                self._log.error("recorder_close_timeout", timeout_s=timeout_s)
                return
            time.sleep(0.01)

    def __enter__(self) -> Recorder:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def ring(self) -> RecordRing:
        """The shared queue (for a writer host, and for tests)."""
        return self._ring

    # -- loop thread -----------------------------------------------------------------------------

    def record(self, rec: CycleRecord) -> bool:
        """Queue one cycle. Real-time: copies two small buffers, never blocks or raises.

        Returns False when the cycle was not queued (full queue, recorder closed, wrong layout).
        """
        if self._closed or not self._open:
            return False
        ring = self._ring
        if ring.free_slots() <= 0:
            if self._lost_run == 0:
                self._lost_first = (rec.cycle_index, rec.log_time_ns)
            self._lost_run += 1
            self._lost_last = rec.cycle_index
            self._header[QUEUE_LOST] += 1
            if self._stop_on_loss:
                self._loss_local = True
            return False
        lost = self._lost_run
        try:
            if lost:
                first_cycle, first_time = self._lost_first
                ring.put(rec, self._snapshot(rec), (lost, first_cycle, first_time, self._lost_last))
            else:
                ring.put(rec, self._snapshot(rec), self._no_loss)
        except ValueError:  # a record of another layout: count it, never raise into the loop
            self._header[RECORD_ERRORS] += 1
            return False
        self._lost_run = 0
        self._last_log_time = rec.log_time_ns
        self._last_record = rec
        return True

    @property
    def loss_trip_requested(self) -> bool:
        """True when cycles were lost and record.on_loss is 'stop' (until ``clear_loss_trip``)."""
        if not self._stop_on_loss:
            return False
        host = self._host
        return (
            self._loss_local
            or int(self._header[LOSS]) != self._loss_seen
            or (host is not None and host.losses != self._host_losses_seen)
        )

    def clear_loss_trip(self) -> None:
        """Forget a loss after the supervisor handled it (reset)."""
        self._loss_local = False
        self._loss_seen = int(self._header[LOSS])
        if self._host is not None:
            self._host_losses_seen = self._host.losses

    def wait_for_room(self, timeout_s: float = 60.0) -> bool:
        """Block until the queue can take one more cycle; False after ``timeout_s`` or if closed.

        For runs faster than real time (offline stepping, replay, ``sim --record``), never the
        daemon's loop: they have no deadline to keep, and they can produce the queue's 10 s of
        cycles in under a second, so one slow write on the writer thread (an fsync on a busy disk)
        would otherwise cost cycles of a log that replay must see whole.
        """

        def room() -> bool:
            return self._closed or self._ring.free_slots() > 0

        with self._room:
            self._room.wait_for(room, timeout_s)
        return not self._closed and self._ring.free_slots() > 0

    def _notify_room(self) -> None:
        with self._room:
            self._room.notify_all()

    def log(
        self,
        level: int,
        message: str,
        *,
        name: str = "irb6-hil",
        log_time_ns: int | None = None,
        file: str = "",
        line: int = 0,
    ) -> None:
        """Queue a foxglove.Log event (level 1 debug .. 5 fatal). Real-time: a copy into the
        ring's event bytes; a full ring or an over-long event is counted as lost."""
        when = self._last_log_time if log_time_ns is None else log_time_ns
        self._ring.put_event((when, level, message, name, file, line))

    def log_trip(
        self, reason: str, category: int, message: str, log_time_ns: int | None = None
    ) -> None:
        """A safety trip: ERROR event named ``safety``, ``<reason> (category <n>): <message>``."""
        self.log(LOG_ERROR, f"{reason} (category {category}): {message}", name="safety",
                 log_time_ns=log_time_ns)  # fmt: skip

    def log_state(self, old: str, new: str, log_time_ns: int | None = None) -> None:
        """A supervisor state change as an INFO event named ``supervisor``: ``<old> -> <new>``."""
        self.log(LOG_INFO, f"{old} -> {new}", name="supervisor", log_time_ns=log_time_ns)

    def log_command(
        self,
        command: str,
        args: Mapping[str, Any],
        log_time_ns: int | None = None,
        refused: str = "",
    ) -> None:
        """An operator command (start, stop, reset, recover, tare) as an event named ``command``:
        INFO, or WARNING with ``refused`` (the refusal's message) when it was refused.

        The message is JSON ``{"command": ..., "args": ..., "refused": ...}`` (``refused`` only
        for a refusal) so that replay can re-apply it between the same two cycles: a refused
        command may still have acted (a start whose drives would not enable stops the
        supervisor). Called between cycles, like ``ControlCycle.command``.
        """
        data: dict[str, Any] = {"command": command, "args": dict(args)}
        if refused:
            data["refused"] = refused
        text = json.dumps(data, sort_keys=True, default=str)
        self.log(LOG_WARNING if refused else LOG_INFO, text, name="command",
                 log_time_ns=log_time_ns)  # fmt: skip

    # -- status ----------------------------------------------------------------------------------

    @property
    def queue_depth(self) -> int:
        """Cycles queued and not yet settled by the writer (any thread may read it)."""
        return int(self._header[HEAD] - self._header[RELEASED])

    @property
    def queue_capacity(self) -> int:
        """Cycles the queue holds."""
        return self._capacity

    @property
    def files(self) -> list[Path]:
        """The files written so far, in order."""
        prefix = self.config.file_prefix
        return [self.run_dir / f"{prefix}-{i:04d}.mcap" for i in self._ring.file_indices()]

    def stats(self) -> dict[str, Any]:
        """Counters as plain JSON values."""
        h = self._header
        lost_queue = int(h[QUEUE_LOST])
        lost_write = int(h[W_CYCLES_LOST])
        unbound = self._unbound_error is not None
        last_error = self._unbound_error if unbound else self._ring.last_error()
        return {
            "cycles_queued": int(h[HEAD]),
            "cycles_written": int(h[W_CYCLES_WRITTEN]),
            "cycles_lost": lost_queue + lost_write,
            "cycles_lost_queue_full": lost_queue,
            "cycles_lost_write_error": lost_write,
            "queue_depth": self.queue_depth,
            "queue_capacity": self._capacity,
            "errors": int(h[W_ERRORS]) + int(h[RECORD_ERRORS]) + int(unbound),
            "last_error": last_error,
            "events_written": int(h[W_EVENTS_WRITTEN]),
            "events_lost": int(h[W_EVENTS_LOST]) + int(h[EV_DROPPED]),
            "files": [str(p) for p in self.files],
            "file_open": bool(h[W_FILE_OPEN]),
            "live": self._live_stats(),
        }

    def _live_stats(self) -> dict[str, Any] | None:
        h = self._header
        if not h[W_LIVE_PORT]:
            return None
        return {"port": int(h[W_LIVE_PORT]), "sent": int(h[W_LIVE_SENT]),
                "dropped": int(h[W_LIVE_DROPPED])}  # fmt: skip

    def _check_record(self) -> None:
        """Arrays assigned instead of filled record stale values: report it once (not per
        cycle: the writer thread calls this about once a second, and close once)."""
        rec = self._last_record
        if rec is None or self._unbound_error is not None:
            return
        bad = rec.unbound_arrays()
        if bad:
            self._unbound_error = f"CycleRecord arrays reassigned, not filled: {', '.join(bad)}"
            self._log.error("recorder_record_unbound", fields=bad)
