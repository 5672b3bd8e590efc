"""Starts the control-plane process, replaces it when it dies or stops answering, ends it.

Runs on the daemon's main thread, never the loop's: starting a process takes milliseconds. The
loop notices a lost plane on its own, at its next cycle (the link's end-of-file, or no heartbeat
for ``runtime.control_plane_timeout_s``), and reacts as configured; this side then kills what is
left of that process and starts a new one, at most once every :data:`RESPAWN_BACKOFF_S`. The new
plane binds the control socket again and takes over the log writer where the old one's durable
part ends (``record.ring``), in a new file of the same run.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import subprocess
import sys
import time

import structlog

from irb6_hil.errors import ControlSocketError
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.plane_link import (
    INIT,
    MAX_MESSAGE_BYTES,
    PlaneInit,
    PlaneLink,
    link_pair,
    raise_if_failed,
)

_log = structlog.get_logger("irb6_hil.runtime.plane")
START_TIMEOUT_S = 30.0  # imports on a loaded machine, and binding the socket
RESPAWN_BACKOFF_S = 1.0
STOP_TIMEOUT_S = 10.0  # after QUIT: the writer finishing a file on a slow disk


class PlaneSupervisor:
    """The daemon's side of its control-plane process."""

    def __init__(
        self, config: RuntimeConfig, link: PlaneLink, *, log_level: str, log_format: str
    ) -> None:
        self._config = config
        self._link = link
        self._log_level = log_level
        self._log_format = log_format
        self._process: subprocess.Popen[bytes] | None = None
        self._losses_handled = 0
        self._next_start = 0.0
        self.starts = 0

    @property
    def pid(self) -> int | None:
        """The current plane's process id."""
        return self._process.pid if self._process is not None else None

    def start(self) -> None:
        """Start a plane and wait until it serves; ControlSocketError if it cannot."""
        loop_end, plane_end = link_pair()
        try:
            process = subprocess.Popen(
                [sys.executable, "-m", "irb6_hil.runtime.plane", str(plane_end.fileno())],
                pass_fds=(plane_end.fileno(),),
                close_fds=True,
                env=_plane_environment(),
            )
        except OSError as err:
            loop_end.close()
            raise ControlSocketError(f"cannot start the control-plane process: {err}") from err
        finally:
            plane_end.close()
        self._process = process
        init = PlaneInit(self._config, self._log_level, self._log_format, os.getpid())
        try:
            loop_end.sendall(INIT + pickle.dumps(init))
            readable, _, _ = select.select([loop_end], [], [], START_TIMEOUT_S)
            first = loop_end.recv(MAX_MESSAGE_BYTES) if readable else b""
            raise_if_failed(first)
        except (OSError, ControlSocketError) as err:
            loop_end.close()
            self._end_process(process)
            raise ControlSocketError(f"control-plane process: {err}") from err
        self.starts += 1
        self._link.adopt(loop_end)
        _log.info("plane.started", pid=process.pid, loop_pid=os.getpid(), starts=self.starts)

    def watch(self) -> None:
        """Called every ~0.1 s on the main thread: replace a plane the loop has lost."""
        link = self._link
        if link.losses == self._losses_handled or link.lost is None:
            return
        now = time.monotonic()
        if now < self._next_start:
            return
        self._next_start = now + RESPAWN_BACKOFF_S
        if self._process is not None:
            code = self._end_process(self._process)
            _log.error("plane.lost", reason=link.lost, pid=self._process.pid, exit_code=code)
        try:
            self.start()
        except ControlSocketError as err:
            _log.error("plane.restart_failed", error=str(err))
            return
        self._losses_handled = link.losses

    def stop(self) -> None:
        """After the loop has ended (and sent QUIT): wait for the plane to exit."""
        process = self._process
        if process is None:
            return
        try:
            code: int | None = process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            _log.error("plane.stop_timeout", pid=process.pid, timeout_s=STOP_TIMEOUT_S)
            code = self._end_process(process)
        if code not in (0, None):
            _log.warning("plane.exit_code", pid=process.pid, exit_code=code)

    @staticmethod
    def _end_process(process: subprocess.Popen[bytes]) -> int | None:
        """Kill (a plane that was lost or will not stop) and reap."""
        if process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                process.send_signal(signal.SIGKILL)
        try:
            return process.wait(5.0)
        except subprocess.TimeoutExpired:
            return None


def _plane_environment() -> dict[str, str]:
    """This process's environment without systemd's notification variables: only the loop's
    process (the unit's main process) may say READY=1 or feed the watchdog."""
    drop = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")
    return {k: v for k, v in os.environ.items() if k not in drop}
