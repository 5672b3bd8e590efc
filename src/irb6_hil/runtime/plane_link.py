"""The link between the loop's process and the control-plane process, and the loop's end of it.

One ``AF_UNIX`` ``SOCK_SEQPACKET`` socket pair: every message arrives whole or not at all, is
at most :data:`MAX_MESSAGE_BYTES` long, and its first byte says what it is.

loop -> plane: ``I`` start-up (pickled :class:`PlaneInit`), ``S`` status snapshot (JSON),
``T`` a command taken (JSON ``{"id"}``: its reply will come, however long it takes), ``R`` its
reply (JSON ``{"id", "reply"}``), ``W`` a recorder's writer job (pickled, with the
ring's fd), ``Q`` the loop has ended: finish and exit.

plane -> loop: ``K`` serving (or ``E`` + why not, then it exits), ``C`` a command (JSON
``{"id", "cmd", "args", "deadline_ns"}``), ``H`` heartbeat, every :data:`HEARTBEAT_S`.

Only the loop's own messages are pickled, and only the plane unpickles: what the plane sends the
loop is JSON, checked field by field here, because the plane is the process that talks to
clients. The loop's end never blocks: one non-blocking ``recvmsg_into`` into a preallocated
buffer per message, one non-blocking ``send`` per status or reply.
"""

from __future__ import annotations

import contextlib
import json
import pickle
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import orjson
import structlog
from pydantic import BaseModel

from irb6_hil.errors import ControlSocketError
from irb6_hil.logging_setup import ThrottledEvent
from irb6_hil.record.recorder import RecorderError
from irb6_hil.record.ring import W_STATE, WRITER_FAILED, WRITER_NONE, RecordRing
from irb6_hil.record.writer_side import WriterJob
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.protocol import LOOP_COMMANDS, json_default

INIT, STATUS, TAKEN, REPLY, WRITER, QUIT = b"I", b"S", b"T", b"R", b"W", b"Q"
SERVING, FAILED, COMMAND, BEAT = b"K", b"E", b"C", b"H"
# Below the kernel's default socket buffer (212992 bytes), which bounds one SEQPACKET message.
MAX_MESSAGE_BYTES = 160 * 1024
HEARTBEAT_S = 0.1
STATUS_INTERVAL_NS = 20_000_000  # status published at most 50 times a second (and after commands)
WRITER_START_TIMEOUT_S = 30.0  # the plane's start-up on a loaded machine included
Apply = Callable[[str, Mapping[str, Any]], dict[str, Any]]

_log = structlog.get_logger("irb6_hil.runtime.plane")


@dataclass(frozen=True, slots=True)
class PlaneInit:
    """What the control-plane process needs to start serving."""

    runtime: RuntimeConfig
    log_level: str
    log_format: str
    loop_pid: int


@dataclass(frozen=True, slots=True)
class WriterMessage:
    """A recorder's writer job; ``resume``: a writer before this one died, start at its release."""

    job: WriterJob
    shape: Any  # record.ring.RingShape
    resume: bool


def link_pair() -> tuple[socket.socket, socket.socket]:
    """(loop end, plane end); both close on exec, the plane's end is passed to it explicitly."""
    loop_end, plane_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    return loop_end, plane_end


def encode_json(kind: bytes, payload: Any) -> bytes:
    """A JSON message; NaN and infinities become null, numpy values plain numbers, a validated
    model (the task of a start) its mapping, which the loop validates again."""
    return kind + orjson.dumps(payload, default=_plain, option=orjson.OPT_SERIALIZE_NUMPY)


def _plain(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    return json_default(value)


class PlaneLink:
    """The loop's end. ``poll``, ``publish``, ``release`` and the writer host's methods run on the
    loop thread; ``adopt`` (a new plane's socket) comes from the supervising thread."""

    def __init__(self, config: RuntimeConfig, clock_ns: Callable[[], int] = time.monotonic_ns):
        self._clock_ns = clock_ns
        self._timeout_ns = int(config.control_plane_timeout_s * 1e9)
        self._sock: socket.socket | None = None
        self._next: socket.socket | None = None  # handed over by adopt(), taken by the loop
        self._buffer = bytearray(MAX_MESSAGE_BYTES + 1)
        self._view = memoryview(self._buffer)
        self._replies: list[bytes] = []
        self._last_heard_ns = 0
        self._next_status_ns = 0
        self._writer: tuple[WriterJob, RecordRing] | None = None
        self._bad_log = ThrottledEvent(_log, "plane.bad_message", 5.0, level="error")
        self.lost: str | None = "the control-plane process has not started"
        self.losses = 0  # planes lost so far
        self.applied = 0
        self.status_dropped = 0
        self.expired = 0

    # -- the supervising thread ------------------------------------------------------------------

    def adopt(self, sock: socket.socket) -> None:
        """A new plane is serving on ``sock``; the loop takes it at its next ``poll``."""
        self._next = sock

    # -- the loop thread -------------------------------------------------------------------------

    def poll(self, apply: Apply, limit: int) -> int:
        """Apply up to ``limit`` commands that arrived; note heartbeats and a lost plane."""
        now = self._clock_ns()
        if self._next is not None:
            self._take_over(now)
        sock = self._sock
        if sock is None or self.lost is not None:
            return 0
        applied = 0
        while applied < limit:
            try:
                size, _, flags, _ = sock.recvmsg_into([self._view], 0, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            except OSError as err:
                self._lose(f"the link to the control-plane process failed: {err}")
                return applied
            if size == 0:
                self._lose("the control-plane process ended")
                return applied
            self._last_heard_ns = now
            if flags & socket.MSG_TRUNC:
                self._bad_log(error=f"a message longer than {MAX_MESSAGE_BYTES} bytes")
            elif self._buffer[0] == COMMAND[0]:
                applied += self._command(apply, bytes(self._view[1:size]), now)
        if now - self._last_heard_ns > self._timeout_ns:
            timeout_s = self._timeout_ns / 1e9
            self._lose(f"no word from the control-plane process for {timeout_s:g} s")
        self.applied += applied
        return applied

    def _command(self, apply: Apply, data: bytes, now: int) -> int:
        try:
            message = json.loads(data)
            command_id, name = message["id"], message["cmd"]
            args, deadline_ns = message["args"], message["deadline_ns"]
            if not (isinstance(command_id, int) and isinstance(deadline_ns, int)):
                raise TypeError("id and deadline_ns must be integers")
            if name not in LOOP_COMMANDS or not isinstance(args, dict):
                raise TypeError(f"not a loop command: {str(name)[:32]!r}")
        except (ValueError, KeyError, TypeError) as err:
            self._bad_log(error=str(err)[:200])
            return 0
        if now > deadline_ns:  # its waiter has given up, or is about to: never apply it late
            self.expired += 1
            reply: dict[str, Any] = {"ok": False, "error": "expired before the loop took it"}
        else:
            # the waiter must not give up on a command being applied (a reset that waits for a
            # drive): say so before applying it, as the thread server sees ``taken``
            self._send(encode_json(TAKEN, {"id": command_id}), count_drop=False)
            reply = apply(name, args)
        self._replies.append(encode_json(REPLY, {"id": command_id, "reply": reply}))
        return 1

    def publish(self, status: Callable[[], dict[str, Any]]) -> None:
        """Send the status at most every STATUS_INTERVAL_NS, and at once when replies wait (so a
        client reading a reply and then the status sees the command's effect)."""
        now = self._clock_ns()
        if self._sock is None or self.lost is not None:
            return
        if not self._replies and now < self._next_status_ns:
            return
        self._next_status_ns = now + STATUS_INTERVAL_NS
        self._send(encode_json(STATUS, status()), count_drop=True)
        replies, self._replies = self._replies, []
        for reply in replies:
            self._send(reply, count_drop=False)

    def _send(self, message: bytes, count_drop: bool) -> None:
        assert self._sock is not None
        try:
            self._sock.send(message, socket.MSG_DONTWAIT)
        except BlockingIOError:  # the plane does not read: a status is dropped, a reply lost
            if count_drop:
                self.status_dropped += 1
            else:
                self._bad_log(error="a reply did not fit in the link: the client will time out")
        except OSError as err:
            self._lose(f"the link to the control-plane process failed: {err}")

    def _lose(self, reason: str) -> None:
        if self.lost is None:
            self.lost = reason
            self.losses += 1
            self._replies.clear()

    def _take_over(self, now: int) -> None:
        """Switch to the new plane's socket; a writer job goes to it again, resuming."""
        old, self._sock, self._next = self._sock, self._next, None
        if old is not None:
            old.close()
        self.lost = None
        self._last_heard_ns = now
        self._next_status_ns = 0
        if self._writer is not None:
            job, ring = self._writer
            self._send_writer(job, ring, resume=True)

    def close(self) -> None:
        """Tell the plane the loop has ended (it finishes, then exits). After the last cycle."""
        # the newest plane: one adopted but not yet taken over (the loop ended before its first
        # cycle, a cycle that failed to open) must be told too, or it would wait for the loop
        sock = self._next if self._next is not None else self._sock
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.send(QUIT, socket.MSG_DONTWAIT)

    def dispose(self) -> None:
        """Close this end, once the plane has exited (closing it while messages wait unread
        would reset the link before the plane reads QUIT)."""
        for sock in (self._sock, self._next):
            if sock is not None:
                sock.close()
        self._sock = self._next = None

    # -- the recorder's writer host (loop thread, at start-up) ----------------------------------

    def start_writer(self, job: WriterJob, ring: RecordRing) -> None:
        """Hand the recorder's writer job to the plane; wait until its first file is open."""
        if self._next is not None:
            self._take_over(self._clock_ns())
        if self._sock is None or self.lost is not None:
            raise RecorderError(f"cannot start the log writer: {self.lost}")
        self._writer = (job, ring)
        self._send_writer(job, ring, resume=False)
        deadline = time.monotonic() + WRITER_START_TIMEOUT_S
        while int(ring.header[W_STATE]) == WRITER_NONE:
            if time.monotonic() >= deadline:
                raise RecorderError(
                    f"the log writer did not start within {WRITER_START_TIMEOUT_S:g} s"
                )
            time.sleep(0.005)  # start-up only, before the first cycle
        if int(ring.header[W_STATE]) == WRITER_FAILED:
            raise RecorderError(f"{job.run_dir}: cannot open the first log file: "
                                f"{ring.last_error()}")  # fmt: skip

    def _send_writer(self, job: WriterJob, ring: RecordRing, *, resume: bool) -> None:
        assert self._sock is not None
        ring.header[W_STATE] = WRITER_NONE
        data = WRITER + pickle.dumps(WriterMessage(job, ring.shape, resume))
        if len(data) > MAX_MESSAGE_BYTES:
            raise RecorderError(f"the log's header is too large ({len(data)} bytes)")
        try:
            socket.send_fds(self._sock, [data], [ring.fd])
        except OSError as err:
            self._lose(f"the link to the control-plane process failed: {err}")

    def writer_alive(self) -> bool:
        """False while no plane (so no writer) is known to be running."""
        return self.lost is None


def raise_if_failed(message: bytes) -> None:
    """The plane's first message: SERVING, or FAILED and why (as the thread server would raise)."""
    if message[:1] == FAILED:
        raise ControlSocketError(message[1:].decode(errors="replace"))
    if message[:1] != SERVING:
        raise ControlSocketError("the control-plane process did not start")
