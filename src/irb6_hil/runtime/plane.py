"""The control-plane process: the control socket, task checking and the log writer, beside the loop.

Run as ``python -m irb6_hil.runtime.plane FD`` by :class:`~irb6_hil.runtime.plane_supervisor.
PlaneSupervisor`, with ``FD`` its end of the link (:mod:`irb6_hil.runtime.plane_link`). Nothing
this process does (parsing requests, encoding status, a slow disk under the MCAP writer, a
viewer on the live feed) can hold the loop's interpreter lock: the loop's process runs the data
path and little else.

Threads: the main thread reads the link (status snapshots, replies, writer jobs), sends the
heartbeat and trims the C heap (``runtime.realtime.heap_trim_interval_s``); the control socket
server has its own; a writer job runs on another. It watches the loop both ways: the link's
end-of-file means the loop's process is gone (then it writes out everything the loop had queued in
the ring, finishes the file, says so and exits 1), and a loop that publishes no status for
:data:`STALL_S` is reported as stalled in every status reply.

Signals: the loop's process leads every stop. SIGTERM, SIGINT and SIGHUP reach this process too
(systemd signals the whole unit; a terminal, its process group), and are ignored here: the loop
ends its controlled stop, then tells this process to finish with ``Q``.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import socket
import sys
import threading
import time
from typing import Any

import structlog

from irb6_hil.errors import ControlSocketError
from irb6_hil.logging_setup import configure_logging, shutdown_logging
from irb6_hil.record.ring import RecordRing
from irb6_hil.record.writer_side import WriterSide
from irb6_hil.runtime.control_socket import ControlSocketServer
from irb6_hil.runtime.plane_commands import ForwardingQueue
from irb6_hil.runtime.plane_link import (
    BEAT,
    FAILED,
    HEARTBEAT_S,
    INIT,
    MAX_MESSAGE_BYTES,
    QUIT,
    REPLY,
    SERVING,
    STATUS,
    TAKEN,
    WRITER,
    PlaneInit,
    WriterMessage,
)
from irb6_hil.runtime.realtime import HeapTrimmer, set_thread_name

_log = structlog.get_logger("irb6_hil.runtime.plane")
STALL_S = 1.0  # no status from the loop for this long: reported as stalled


class ControlPlane:
    """One control-plane process's work, from the INIT message to its exit code."""

    def __init__(self, sock: socket.socket, init: PlaneInit) -> None:
        self._sock = sock
        self._init = init
        # until the loop's first status: what the thread server answers before the first cycle
        self._status_data = json.dumps(
            {"state": "STARTING", "runtime": {"ready": False, "pid": init.loop_pid}}
        ).encode()
        self._status_at = time.monotonic()
        self._status_seen = False
        self._stall_reported = False
        self._writers: list[tuple[WriterSide, threading.Thread]] = []
        self._writers_stop = threading.Event()
        self._loop_gone = False
        cfg = init.runtime
        # the log writer's malloc arena creeps up unless trimmed; trimming here, where the writer
        # runs, keeps malloc_trim's arena locks out of the loop's process
        self._trimmer = HeapTrimmer(cfg.realtime.heap_trim_interval_s)
        self.queue = ForwardingQueue(self._send, cfg.control_socket.max_queued_commands,
                                     cfg.control_socket.reply_timeout_s)  # fmt: skip
        self.server = ControlSocketServer(cfg, self.status, self.queue)

    def _send(self, message: bytes) -> bool:
        try:
            self._sock.send(message, socket.MSG_DONTWAIT)
        except OSError:  # full (the loop is behind) or gone: the command is refused as busy
            return False
        return True

    def status(self) -> dict[str, Any]:
        """The loop's last published status, with this process's view of the loop added."""
        reply: dict[str, Any] = json.loads(self._status_data)
        age_s = time.monotonic() - self._status_at
        reply["control_plane"] = {
            "pid": os.getpid(),
            "loop_pid": self._init.loop_pid,
            "loop_alive": not self._loop_gone,
            "loop_status_age_s": round(age_s, 3),
            "loop_stalled": self._status_seen and age_s > STALL_S,
            "requests": self.server.requests,
            "commands_answered": self.queue.applied,
            "heap_trims": self._trimmer.trims,
        }
        return reply

    def run(self) -> int:
        """Serve until the loop says QUIT (0) or is gone (1)."""
        try:
            self.server.start()
        except ControlSocketError as err:
            self._sock.send(FAILED + str(err).encode())
            return 2
        self._sock.send(SERVING)
        code = self._read_link()
        self.server.stop()
        self._writers_stop.set()
        for _, thread in self._writers:
            thread.join()
        return code

    def _read_link(self) -> int:
        self._sock.settimeout(HEARTBEAT_S)
        next_beat = 0.0
        while True:
            now = time.monotonic()
            if now >= next_beat:
                next_beat = now + HEARTBEAT_S
                self._send(BEAT)
            self._watch_loop(now)
            self._trimmer.maybe_trim()
            try:
                data, fds, _, _ = socket.recv_fds(self._sock, MAX_MESSAGE_BYTES, 1)
            except TimeoutError:
                continue
            except OSError as err:
                data, fds = b"", []
                _log.error("plane.link_failed", error=str(err))
            if not data:
                return self._loop_lost()
            kind = data[:1]
            if kind == STATUS:
                self._status_data, self._status_at = data[1:], time.monotonic()
                # a loop that is stopping closes its drivers and log without cycling: no stall
                self._status_seen = b'"stopping":true' not in data
            elif kind == TAKEN:
                self.queue.taken(json.loads(data[1:]))
            elif kind == REPLY:
                self.queue.answer(json.loads(data[1:]))
            elif kind == WRITER:
                self._start_writer(pickle.loads(data[1:]), fds)
            elif kind == QUIT:
                _log.info("plane.loop_finished")
                return 0

    def _watch_loop(self, now: float) -> None:
        stalled = self._status_seen and now - self._status_at > STALL_S
        if stalled and not self._stall_reported:
            _log.error("plane.loop_stalled", seconds=round(now - self._status_at, 3),
                       loop_pid=self._init.loop_pid)  # fmt: skip
        elif not stalled and self._stall_reported:
            _log.info("plane.loop_resumed", loop_pid=self._init.loop_pid)
        self._stall_reported = stalled

    def _loop_lost(self) -> int:
        """The loop's process is gone: write out what it queued, stop serving, exit 1."""
        self._loop_gone = True
        _log.critical("plane.loop_lost", loop_pid=self._init.loop_pid,
                      detail="the loop's process ended without finishing: the log is written "
                      "out from the shared ring; systemd sees the main process end")  # fmt: skip
        self.queue.fail_all("the control loop's process has ended")
        return 1

    def _start_writer(self, message: WriterMessage, fds: list[int]) -> None:
        if len(fds) != 1:
            _log.error("plane.writer_without_ring", fds=len(fds))
            for fd in fds:
                os.close(fd)
            return
        ring = RecordRing.attach(message.shape, fds[0])
        side = WriterSide(message.job, ring, resume=message.resume)
        if not side.open():
            _log.error("plane.writer_failed", error=side.writer.last_error)
            return
        if message.resume:
            _log.warning("plane.writer_resumed", run_dir=str(message.job.run_dir))
        thread = threading.Thread(target=self._write, args=(side,), name="irb6-recorder")
        self._writers.append((side, thread))
        thread.start()

    def _write(self, side: WriterSide) -> None:
        set_thread_name("irb6-recorder")
        side.run(self._writers_stop, gone=lambda: self._loop_gone)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the control-plane process."""
    args = sys.argv[1:] if argv is None else argv
    sock = socket.socket(fileno=int(args[0]))
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    set_thread_name("irb6-plane")
    first = sock.recv(MAX_MESSAGE_BYTES)
    if first[:1] != INIT:
        return 2
    init: PlaneInit = pickle.loads(first[1:])
    configure_logging(init.log_level, init.log_format)  # type: ignore[arg-type]
    try:
        return ControlPlane(sock, init).run()
    finally:
        shutdown_logging()


if __name__ == "__main__":
    sys.exit(main())
