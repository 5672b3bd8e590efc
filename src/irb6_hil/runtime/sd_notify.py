"""A minimal sd_notify client: datagrams to ``$NOTIFY_SOCKET`` (a path or an abstract '@' name).

No-op when the variable is unset (not started by systemd). The socket is non-blocking, so a full
receive queue drops a message instead of stalling the loop thread; the first failure is logged once.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

import structlog

_log = structlog.get_logger("irb6_hil.runtime.sd_notify")


class SdNotifier:
    """Sends READY=1, STATUS=..., WATCHDOG=1, STOPPING=1 to the service manager."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        raw = env.get("NOTIFY_SOCKET", "")
        self._address: str | bytes | None = None
        self._sock: socket.socket | None = None
        self._warned = False
        self.watchdog_interval_ns = 0
        if raw and raw[0] in "/@":
            self._address = ("\0" + raw[1:]).encode() if raw[0] == "@" else raw
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            sock.setblocking(False)
            self._sock = sock
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            self.watchdog_interval_ns = int(usec) * 1000

    @property
    def enabled(self) -> bool:
        """True when a service manager listens."""
        return self._sock is not None

    def notify(self, message: str) -> bool:
        """Send one notification (``KEY=VALUE`` lines). Real-time: one non-blocking sendto."""
        sock = self._sock
        if sock is None or self._address is None:
            return False
        try:
            sock.sendto(message.encode(), self._address)
        except OSError as err:
            if not self._warned:
                self._warned = True
                _log.warning("sd_notify.failed", error=str(err), message=message.split("=", 1)[0])
            return False
        return True

    def ready(self, status: str) -> bool:
        """Start-up is complete."""
        return self.notify(f"READY=1\nSTATUS={status}")

    def status(self, status: str) -> bool:
        """A one-line status that `systemctl status` shows."""
        return self.notify(f"STATUS={status}")

    def watchdog(self) -> bool:
        """Keep-alive ping; only send it while the loop is healthy."""
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        """Shutdown has begun."""
        return self.notify("STOPPING=1")

    def close(self) -> None:
        """Close the socket. May be called twice."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
