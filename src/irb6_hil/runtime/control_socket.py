"""The daemon's control socket: a Unix stream socket speaking JSON lines, served on its own thread.

The wire format is in :mod:`irb6_hil.runtime.protocol`. ``status`` is answered on the socket
thread from what the loop published last; the other commands go through the
:class:`CommandQueue` to the loop thread. A task file is read and validated here, never on the
loop. Garbage, over-long lines, unknown commands and clients that vanish get an error reply or are
dropped; none of it reaches the loop thread. There is no network listener.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import selectors
import socket
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import structlog

from irb6_hil.errors import ConfigError, ControlSocketError
from irb6_hil.runtime.commands import CommandQueue, PendingCommand
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.protocol import KNOWN_COMMANDS, LOOP_COMMANDS, encode_reply, load_task_file
from irb6_hil.runtime.realtime import set_thread_name

_log = structlog.get_logger("irb6_hil.runtime.control_socket")
_LINGER_NS = 1_000_000_000
_LISTEN = object()
_WAKE = object()


@dataclass(slots=True)
class _Client:
    sock: socket.socket
    last_activity_ns: int
    inbox: bytearray = field(default_factory=bytearray)
    outbox: bytearray = field(default_factory=bytearray)
    pending: PendingCommand | None = None
    pending_id: Any = None
    pending_deadline_ns: int = 0
    eof: bool = False
    closing: bool = False  # close once the outbox is written
    events: int = selectors.EVENT_READ  # what the selector watches now; 0 = not registered
    linger_until_ns: int = 0  # closing: our side is shut, input is discarded until EOF or this


class ControlSocketServer:
    """Serves the control socket on one thread with a selector; ``start()`` and ``stop()``."""

    def __init__(
        self,
        config: RuntimeConfig,
        status: Callable[[], dict[str, Any]],
        commands: CommandQueue,
    ) -> None:
        self._path = config.socket_path
        self._mode = config.socket_mode
        self._cfg = config.control_socket
        self._status = status
        self._commands = commands
        self._selector = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._clients: dict[int, _Client] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.requests = 0
        self.errors = 0

    @property
    def path(self) -> str:
        """The socket's file path."""
        return self._path

    def start(self) -> None:
        """Bind the socket (mode set before ``listen``) and start the serving thread."""
        listener = self._bind()
        self._listener = listener
        self._selector.register(listener, selectors.EVENT_READ, _LISTEN)
        self._selector.register(self._commands.wake_fd, selectors.EVENT_READ, _WAKE)
        self._thread = threading.Thread(target=self._serve, name="irb6-control-socket", daemon=True)
        self._thread.start()
        _log.info("control_socket.listening", path=self._path, mode=f"{self._mode:04o}")

    def stop(self, timeout_s: float = 2.0) -> None:
        """Answer what is pending, close every connection, remove the socket file. Idempotent."""
        self._commands.fail_all("the daemon is shutting down")
        self._stop.set()
        self._commands.wake()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        for client in list(self._clients.values()):
            self._close(client)
        if self._listener is not None:
            self._selector.unregister(self._listener)
            self._listener.close()
            self._listener = None
            self._unlink_own_file()
        self._selector.close()

    # -- set-up ------------------------------------------------------------------------------

    def _bind(self) -> socket.socket:
        path = Path(self._path)
        try:
            path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
        except OSError as err:
            raise ControlSocketError(f"{path.parent}: cannot create: {err.strerror}") from err
        self._remove_stale(path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            sock.bind(self._path)
            os.chmod(self._path, self._mode)  # before listen(): nobody can connect yet
            info = os.stat(self._path)
            self._inode = (info.st_dev, info.st_ino)
            sock.listen(self._cfg.max_clients)
        except OSError as err:
            sock.close()
            raise ControlSocketError(f"{self._path}: cannot listen: {err.strerror}") from err
        sock.setblocking(False)
        return sock

    def _remove_stale(self, path: Path) -> None:
        try:
            info = path.lstat()
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(info.st_mode):
            raise ControlSocketError(f"{path} exists and is not a socket; refusing to replace it")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        probe.settimeout(0.5)
        try:
            probe.connect(str(path))
        except (ConnectionRefusedError, FileNotFoundError):
            path.unlink(missing_ok=True)
            _log.info("control_socket.stale_removed", path=str(path))
            return
        except OSError as err:
            raise ControlSocketError(f"{path}: cannot probe existing socket: {err}") from err
        finally:
            probe.close()
        raise ControlSocketError(f"{path}: another daemon is listening there")

    def _unlink_own_file(self) -> None:
        try:
            info = os.stat(self._path)
        except FileNotFoundError:
            return
        if (info.st_dev, info.st_ino) == self._inode:
            os.unlink(self._path)

    # -- serving -----------------------------------------------------------------------------

    def _serve(self) -> None:
        set_thread_name("irb6-socket")
        while not self._stop.is_set():
            try:
                events = self._selector.select(self._select_timeout())
            except OSError as err:  # EBADF at shutdown
                if self._stop.is_set():
                    return
                raise ControlSocketError(f"selector failed: {err}") from err
            for key, mask in events:
                if key.data is _LISTEN:
                    self._accept()
                elif key.data is _WAKE:
                    self._commands.clear_wake()
                else:
                    self._on_client_event(key.data, mask)
            self._housekeeping()
        self._housekeeping()  # deliver the replies that fail_all() gave at shutdown

    def _select_timeout(self) -> float | None:
        """Until the next pending reply, idle or linger deadline; None (block) with no clients,
        so an idle daemon's socket thread never wakes up and never competes for the GIL."""
        if not self._clients:
            return None
        idle_ns = int(self._cfg.idle_timeout_s * 1e9)
        due = min(
            min(c.pending_deadline_ns, c.linger_until_ns or c.pending_deadline_ns)
            if c.pending is not None
            else (c.linger_until_ns or c.last_activity_ns + idle_ns)
            for c in self._clients.values()
        )
        return max(due - time.monotonic_ns(), 0) / 1e9 + 0.001

    def _accept(self) -> None:
        assert self._listener is not None
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:  # EMFILE and friends: log, keep serving
                _log.warning("control_socket.accept_failed", error=str(err))
                return
            sock.setblocking(False)
            client = _Client(sock, time.monotonic_ns())
            self._clients[sock.fileno()] = client
            self._selector.register(sock, selectors.EVENT_READ, client)
            if len(self._clients) > self._cfg.max_clients:
                self._reply(client, {"ok": False, "error": "too many connections"}, close=True)

    def _on_client_event(self, client: _Client, mask: int) -> None:
        if mask & selectors.EVENT_WRITE:
            self._flush(client)
        if mask & selectors.EVENT_READ:
            self._read(client)
        if client.sock.fileno() >= 0:
            self._process_lines(client)

    def _read(self, client: _Client) -> None:
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._close(client)
            return
        client.last_activity_ns = time.monotonic_ns()
        if client.closing:  # discard what is still coming so that close() sends no reset
            if not data:
                client.eof = True
                if client.outbox:
                    self._update_events(client)
                else:
                    self._close(client)
            return
        if not data:
            client.eof = True
            self._update_events(client)
            if client.inbox and not client.inbox.endswith(b"\n"):
                client.inbox += b"\n"  # an unterminated last request is still answered
            return
        client.inbox += data

    def _process_lines(self, client: _Client) -> None:
        limit = self._cfg.max_request_bytes
        while client.pending is None and not client.closing:
            newline = client.inbox.find(b"\n", 0, limit + 1)
            if newline < 0:
                if len(client.inbox) > limit:
                    self.errors += 1
                    error = f"request longer than {limit} bytes"
                    self._reply(client, {"ok": False, "error": error}, close=True)
                    client.inbox.clear()
                elif client.eof and not client.outbox:
                    self._close(client)
                return
            line = bytes(client.inbox[:newline])
            del client.inbox[: newline + 1]
            if line.strip():
                self._handle_line(client, line)

    def _handle_line(self, client: _Client, line: bytes) -> None:
        self.requests += 1
        try:
            request = json.loads(line)
        except (UnicodeDecodeError, ValueError):
            self.errors += 1
            self._reply(client, {"ok": False, "error": "not a JSON object line"})
            return
        if not isinstance(request, dict):
            self.errors += 1
            self._reply(client, {"ok": False, "error": "a request must be a JSON object"})
            return
        request_id = request.pop("id", None)
        name = request.pop("cmd", None)
        if name == "status":
            self._send(client, self._status_line(request_id))
            return
        if name not in LOOP_COMMANDS:
            self.errors += 1
            known = ", ".join(KNOWN_COMMANDS)
            error = f"unknown command {name!r}; known: {known}"
            self._reply(client, {"ok": False, "error": error}, request_id)
            return
        try:
            args = self._command_args(name, request)
        except ConfigError as err:
            self._reply(client, {"ok": False, "error": str(err)}, request_id)
            return
        pending = self._commands.submit(name, args)
        if pending is None:
            self._reply(
                client, {"ok": False, "error": "busy: too many queued commands"}, request_id
            )
            return
        _log.info("control_socket.command", cmd=name)
        client.pending = pending
        client.pending_id = request_id
        timeout_ns = int(self._cfg.reply_timeout_s * 1e9)
        client.pending_deadline_ns = time.monotonic_ns() + timeout_ns

    @staticmethod
    def _command_args(name: str, request: dict[str, Any]) -> dict[str, Any]:
        if name == "start" and "task" in request:
            return {**request, **load_task_file(request.pop("task"))}
        return request

    def _status_line(self, request_id: Any) -> bytes:
        extra = {} if request_id is None else {"id": request_id}
        for _ in range(3):
            try:  # encoded here: a nested dict the loop changes meanwhile shows up as an error
                return encode_reply({**self._status(), "ok": True, **extra})
            except RuntimeError:  # "dictionary changed size during iteration": try again
                continue
        return encode_reply({"ok": False, "error": "status unavailable, try again", **extra})

    def _housekeeping(self) -> None:
        now = time.monotonic_ns()
        idle_ns = int(self._cfg.idle_timeout_s * 1e9)
        for client in list(self._clients.values()):
            pending = client.pending
            if pending is not None:
                if pending.done:
                    client.pending = None
                    self._reply(
                        client,
                        pending.reply or {"ok": False, "error": "no reply"},
                        client.pending_id,
                    )
                elif now >= client.pending_deadline_ns and pending.cancel():
                    client.pending = None
                    error = f"the control loop did not answer within {self._cfg.reply_timeout_s} s"
                    self._reply(client, {"ok": False, "error": error}, client.pending_id)
                if client.pending is None and client.sock.fileno() >= 0:
                    self._process_lines(client)
            else:
                lingered = client.linger_until_ns and now >= client.linger_until_ns
                if lingered or now - client.last_activity_ns > idle_ns:
                    self._close(client)

    def _reply(
        self, client: _Client, reply: dict[str, Any], request_id: Any = None, close: bool = False
    ) -> None:
        if request_id is not None:
            reply = {**reply, "id": request_id}
        self._send(client, encode_reply(reply), close)

    def _send(self, client: _Client, line: bytes, close: bool = False) -> None:
        client.outbox += line
        if close:
            client.closing = True
        self._flush(client)

    def _flush(self, client: _Client) -> None:
        if client.sock.fileno() < 0:
            return
        while client.outbox:
            try:
                sent = client.sock.send(client.outbox, socket.MSG_NOSIGNAL)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # EPIPE, ECONNRESET: the client has gone
                self._close(client)
                return
            del client.outbox[:sent]
        if len(client.outbox) > 4 * self._cfg.max_request_bytes + (1 << 20):
            self._close(client)  # a client that never reads
            return
        if not client.outbox and client.pending is None:
            if client.closing and not client.eof and not client.linger_until_ns:
                # half-close and drain: closing with unread input would reset the connection
                # and the peer could lose the error reply
                with contextlib.suppress(OSError):
                    client.sock.shutdown(socket.SHUT_WR)
                client.linger_until_ns = time.monotonic_ns() + _LINGER_NS
            elif client.closing or (client.eof and not client.inbox):
                self._close(client)
                return
        self._update_events(client)

    def _update_events(self, client: _Client) -> None:
        events = 0 if client.eof else selectors.EVENT_READ
        events |= selectors.EVENT_WRITE if client.outbox else 0
        if events == client.events:
            return
        if client.events == 0:
            self._selector.register(client.sock, events, client)
        elif events == 0:
            self._selector.unregister(client.sock)
        else:
            self._selector.modify(client.sock, events, client)
        client.events = events

    def _close(self, client: _Client) -> None:
        fileno = client.sock.fileno()
        if fileno < 0:
            return
        if client.pending is not None:
            client.pending.cancel()
            client.pending = None
        self._clients.pop(fileno, None)
        if client.events:
            self._selector.unregister(client.sock)
            client.events = 0
        try:
            client.sock.close()
        except OSError as err:
            if err.errno != errno.EBADF:
                raise
