"""The daemon as a real subprocess on the simulator: spawn, wait, finish, read its events and log.

Shared by the tests that stop a real `irb6-hil run` with a real signal (pytest puts this folder on
sys.path). The waits are bounded polls of the control socket, never wall-clock assertions.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from runtime_helpers import daemon_ready, daemon_status, wait_for

from irb6_hil.analysis.loader import load_log
from irb6_hil.runtime.control_client import ControlClient

REPO = Path(__file__).resolve().parents[2]
SIM_CONFIG = REPO / "config" / "sim.yaml"
START_TIMEOUT_S = 120.0  # start-up on this shared 2-core host takes up to ~20 s


def run_command(tmp_path: Path, sock: Path, *extra: str, main: str | None = None) -> list[str]:
    """`irb6-hil run` on config/sim.yaml with its socket and logs under ``tmp_path``; ``main``
    replaces the CLI entry point with a script (``python -c``)."""
    head = [sys.executable, "-c", main] if main else [sys.executable, "-m", "irb6_hil.cli"]
    return [
        *head, "run", "--config", str(SIM_CONFIG),
        "--set", f"runtime.socket_path={sock}",
        "--set", "runtime.realtime.mlockall=false",
        "--set", f"record.directory={tmp_path / 'logs'}",
        "--set", "record.live.enabled=false",  # tests/record/test_live_daemon.py has the view
        # a stall of this shared host must not trip deadline_miss mid-test
        "--set", "safety.deadline_miss_trip_count=120",
        "--set", "safety.deadline_skipped_trip_slots=1200",
        "--log-format", "json", *extra,
    ]  # fmt: skip


def spawn(command: Sequence[str], cwd: Path) -> subprocess.Popen[str]:
    """Start ``command`` without systemd's NOTIFY_SOCKET, its output piped."""
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    return subprocess.Popen(
        command, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str, str]:
    """Wait for the process to exit: (exit code, stdout, stderr); killed after ``timeout_s``."""
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
        raise AssertionError(f"the daemon did not exit:\n{stderr[-3000:]}") from None
    return proc.returncode, stdout, stderr


def events(stderr: str) -> list[dict[str, Any]]:
    """The JSON log events the daemon wrote to stderr."""
    return [json.loads(line) for line in stderr.splitlines() if line.startswith("{")]


def one(found_in: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """The one event called ``name``."""
    found = [e for e in found_in if e["event"] == name]
    assert len(found) == 1, (name, [e["event"] for e in found_in])
    return found[0]


def assert_complete_log(tmp_path: Path) -> Path:
    """One run directory whose MCAP files are finished: footer and summary present."""
    runs = [p for p in (tmp_path / "logs").iterdir() if p.is_dir()]
    assert len(runs) == 1, runs
    files = sorted(runs[0].glob("*.mcap"))
    assert files
    for path in files:
        with path.open("rb") as stream:
            assert make_reader(stream).get_summary() is not None, f"{path} has no summary"
    assert not load_log(runs[0]).truncated
    return runs[0]


def wait_moving(proc: subprocess.Popen[str], sock: Path) -> None:
    """Until the daemon is ready and commands motion (it must still run then)."""

    def moving() -> bool:
        if proc.poll() is not None:
            return True
        with ControlClient(str(sock), timeout_s=2.0) as client:
            return bool(daemon_status(client).get("max_abs_command", 0.0) > 0.0)

    assert wait_for(lambda: daemon_ready(str(sock)) or proc.poll() is not None, START_TIMEOUT_S)
    assert wait_for(moving, 30.0, interval_s=0.05)
    assert proc.poll() is None, proc.communicate()[1][-3000:]
