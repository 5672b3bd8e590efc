"""Shared helpers for the runtime tests (pytest puts this folder on sys.path)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from irb6_hil.config.loader import validate
from irb6_hil.errors import ControlSocketError
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.control_client import ControlClient
from irb6_hil.runtime.daemon import Daemon, DaemonOptions, DaemonResult
from irb6_hil.runtime.sd_notify import SdNotifier


def runtime_config(tmp_path: Path | None = None, **overrides: Any) -> RuntimeConfig:
    """A RuntimeConfig for tests: socket under tmp_path, no mlockall, SCHED_FIFO where permitted,
    the control socket on a thread of the test's process (the daemon subprocess tests run the
    default, a control-plane process)."""
    data: dict[str, Any] = {"realtime": {"mlockall": False}, "control_plane": "thread"}
    if tmp_path is not None:
        data["socket_path"] = str(tmp_path / "ctl.sock")
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return validate(RuntimeConfig, data, "test")


def wait_for(predicate: Callable[[], bool], timeout_s: float, interval_s: float = 0.005) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` has passed."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return bool(predicate())


class RecordingNotifier(SdNotifier):
    """An SdNotifier that keeps the messages instead of sending them."""

    def __init__(self, watchdog_interval_ns: int = 0) -> None:
        super().__init__(environ={})
        self.watchdog_interval_ns = watchdog_interval_ns
        self.messages: list[str] = []

    @property
    def enabled(self) -> bool:
        return True

    def notify(self, message: str) -> bool:
        self.messages.append(message)
        return True


class DaemonThread:
    """Runs ``Daemon.run`` on a background thread (no signal handlers there)."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        self.result: DaemonResult | None = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="test-daemon", daemon=True)

    def _run(self) -> None:
        try:
            self.result = self.daemon.run()
        except BaseException as err:  # surfaced by join()
            self.error = err

    def __enter__(self) -> DaemonThread:
        self._thread.start()
        if not self.daemon.wait_ready(10.0):
            self.daemon.request_stop("test")
            self._thread.join(10.0)
            raise AssertionError(f"daemon did not become ready: {self.error!r}")
        return self

    def __exit__(self, *exc: object) -> None:
        self.daemon.request_stop("test")
        self.join()

    def join(self, timeout_s: float = 10.0) -> DaemonResult:
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "daemon did not stop"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


def make_daemon(cycle: Any, config: RuntimeConfig, **options: Any) -> Daemon:
    """A Daemon with the given options and a recording notifier."""
    return Daemon(cycle, config, DaemonOptions(**options), notifier=RecordingNotifier())


def daemon_status(client: ControlClient) -> dict[str, Any]:
    """The daemon's ``status`` reply over an open client, asserted ok."""
    reply = client.request("status")
    assert reply["ok"], reply
    return reply


def daemon_ready(sock: str) -> bool:
    """True once the daemon at ``sock`` answers and reports its loop ready."""
    try:
        with ControlClient(sock, timeout_s=1.0) as client:
            return bool(daemon_status(client)["runtime"]["ready"])
    except ControlSocketError:
        return False
