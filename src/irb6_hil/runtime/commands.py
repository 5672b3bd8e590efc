"""The hand-over of control-socket commands from the socket thread to the loop thread.

The socket thread submits a :class:`PendingCommand` and waits for it (with a timeout) without ever
touching the cycle; the loop thread drains the queue between two cycles, never blocking, applies
each command through a callable and wakes the socket thread. A command whose waiter gave up before
the loop took it is dropped instead of being applied late.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

Apply = Callable[[str, Mapping[str, Any]], dict[str, Any]]


@dataclass(slots=True)
class PendingCommand:
    """One command on its way to the loop thread and its reply on the way back."""

    name: str
    args: dict[str, Any]
    lock: threading.Lock = field(default_factory=threading.Lock)
    taken: bool = False  # the loop thread has started applying it
    cancelled: bool = False  # the waiter gave up before the loop took it
    done: bool = False
    reply: dict[str, Any] | None = None

    def answer(self, reply: dict[str, Any]) -> bool:
        """Give the waiter ``reply`` without applying the command (shutdown, a reply from
        elsewhere); False, and nothing set, if the waiter has given up."""
        with self.lock:
            if self.cancelled:
                return False
            self.taken = True
            self.reply = reply
            self.done = True
            return True

    def cancel(self) -> bool:
        """Withdraw the command; False if the loop has already taken it (the reply will come)."""
        with self.lock:
            if self.taken:
                return False
            self.cancelled = True
            return True


class CommandQueue:
    """A bounded queue of commands plus a wake-up pipe the socket thread can select on."""

    def __init__(self, max_len: int = 16) -> None:
        self._max_len = max_len
        self._items: deque[PendingCommand] = deque()
        self._read_fd, self._write_fd = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._answered: list[PendingCommand] = []  # applied, reply not yet released
        self.applied = 0
        self.dropped = 0

    @property
    def wake_fd(self) -> int:
        """Readable after the loop thread has finished a command."""
        return self._read_fd

    def submit(self, name: str, args: dict[str, Any]) -> PendingCommand | None:
        """Queue a command (any thread but the loop's). None if the queue is full."""
        if len(self._items) >= self._max_len:
            return None
        pending = PendingCommand(name, args)
        self._items.append(pending)
        return pending

    def drain(self, apply: Apply, limit: int) -> int:
        """Apply up to ``limit`` queued commands. Loop thread only; never waits for the socket.

        The replies go out at :meth:`release`, which the loop calls once it has published the
        status the commands changed: a client that reads a reply and then asks for the status
        sees the command's effect."""
        count = 0
        items = self._items
        while count < limit and items:
            pending = items.popleft()
            with pending.lock:
                if pending.cancelled:
                    self.dropped += 1
                    continue
                pending.taken = True
            pending.reply = apply(pending.name, pending.args)
            self._answered.append(pending)
            count += 1
        self.applied += count
        return count

    def release(self) -> None:
        """Hand the replies of the commands drained so far to their waiters. Loop thread."""
        if not self._answered:
            return
        for pending in self._answered:
            pending.done = True
        self._answered.clear()
        self._wake()

    def clear_wake(self) -> None:
        """Empty the wake-up pipe (socket thread)."""
        try:
            while os.read(self._read_fd, 4096):
                pass
        except BlockingIOError:
            pass

    def fail_all(self, error: str) -> None:
        """Answer every queued command with an error (at shutdown, once the loop has ended)."""
        self.release()
        while self._items:
            self._items.popleft().answer({"ok": False, "error": error})
        self._wake()

    def close(self) -> None:
        """Close the pipe. May be called twice."""
        for fd in (self._read_fd, self._write_fd):
            if fd >= 0:
                os.close(fd)
        self._read_fd = self._write_fd = -1

    def wake(self) -> None:
        """Make the wake-up pipe readable (any thread)."""
        self._wake()

    def _wake(self) -> None:
        # a full pipe means a wake-up is already pending; a closed one, shutdown
        with contextlib.suppress(OSError):
            os.write(self._write_fd, b"\0")
