"""The control plane's command queue: what the socket server submits goes to the loop's process.

The control socket server (:mod:`irb6_hil.runtime.control_socket`) is the same in both
placements; here its :class:`CommandQueue` forwards each command over the link at once and hands
the loop's reply back when it arrives. Every command carries a deadline: the loop refuses one it
takes after that (``expired``), so a command whose client was told "no answer" is never applied
later. The deadline is ``reply_timeout_s`` minus :data:`DEADLINE_MARGIN_NS`, so the loop's word
that it has taken a command (``taken``) arrives before the server would give up on it; from then
on the server waits for the reply, however long the command takes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from irb6_hil.runtime.commands import CommandQueue, PendingCommand
from irb6_hil.runtime.plane_link import COMMAND, MAX_MESSAGE_BYTES, encode_json

DEADLINE_MARGIN_NS = 250_000_000


class ForwardingQueue(CommandQueue):
    """Submitted commands go straight to the loop; replies come back through :meth:`answer`."""

    def __init__(self, send: Callable[[bytes], bool], max_len: int, reply_timeout_s: float) -> None:
        super().__init__(max_len)
        self._send = send
        self._max_waiting = max_len
        self._deadline_ns = max(int(reply_timeout_s * 1e9) - DEADLINE_MARGIN_NS, 1)
        self._waiting: dict[int, PendingCommand] = {}
        self._lock = threading.Lock()
        self._next_id = 1

    def submit(self, name: str, args: dict[str, Any]) -> PendingCommand | None:
        """Send one command to the loop (socket thread). None if too many wait or the link is
        full; a command too large for the link is answered with an error at once."""
        with self._lock:
            if len(self._waiting) >= self._max_waiting:
                return None
            command_id, self._next_id = self._next_id, self._next_id + 1
            pending = PendingCommand(name, args)
            message = encode_json(COMMAND, {
                "id": command_id, "cmd": name, "args": args,
                "deadline_ns": time.monotonic_ns() + self._deadline_ns,
            })  # fmt: skip
            if len(message) > MAX_MESSAGE_BYTES:
                pending.reply = {"ok": False, "error": f"{name}: {len(message)} bytes, more than "
                                 f"the loop takes ({MAX_MESSAGE_BYTES})"}  # fmt: skip
                pending.done = True
                return pending
            self._waiting[command_id] = pending
        if not self._send(message):
            with self._lock:
                self._waiting.pop(command_id, None)
            return None
        return pending

    def taken(self, message: Mapping[str, Any]) -> None:
        """The loop has begun applying a command (link thread): its waiter now waits for the
        reply instead of giving up at reply_timeout_s, as with the loop in this process."""
        command_id = message.get("id")
        with self._lock:
            pending = self._waiting.get(command_id) if isinstance(command_id, int) else None
        if pending is not None:
            with pending.lock:
                pending.taken = not pending.cancelled

    def answer(self, message: Mapping[str, Any]) -> None:
        """A reply from the loop (link thread); a late one, whose waiter gave up, is dropped."""
        command_id, reply = message.get("id"), message.get("reply")
        with self._lock:
            pending = self._waiting.pop(command_id, None) if isinstance(command_id, int) else None
        if pending is None or not isinstance(reply, dict) or not pending.answer(reply):
            return
        self.applied += 1
        self.wake()

    def fail_all(self, error: str) -> None:
        """Answer every command still waiting with ``error`` (the loop is gone or ending)."""
        with self._lock:
            waiting, self._waiting = list(self._waiting.values()), {}
        for pending in waiting:
            pending.answer({"ok": False, "error": error})
        self.wake()
