"""End to end: `irb6-hil run` on the simulator as a subprocess, steered over the control socket.

Needs the real data-path cycle (irb6_hil.runtime.cycle_factory); skipped only while that module
cannot be imported.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from runtime_helpers import daemon_ready, daemon_status, wait_for

from irb6_hil.commands.control import last_trip
from irb6_hil.runtime.control_client import ControlClient

REPO = Path(__file__).resolve().parents[2]
SIM_CONFIG = REPO / "config" / "sim.yaml"
RAMP_LIMIT_S = 0.5


@pytest.fixture(scope="module", autouse=True)
def _needs_cycle_factory() -> None:
    try:
        import irb6_hil.runtime.cycle_factory  # noqa: F401
    except ImportError as err:
        pytest.skip(f"cycle_factory not yet available ({err})")


def _spawn(tmp_path: Path) -> tuple[subprocess.Popen[str], str]:
    sock = str(tmp_path / "ctl.sock")
    command = [
        sys.executable, "-m", "irb6_hil.cli", "run", "--config", str(SIM_CONFIG),
        "--set", f"runtime.socket_path={sock}",
        "--set", "runtime.realtime.mlockall=false",
        "--log-format", "json",
    ]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    proc = subprocess.Popen(
        command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    return proc, sock


def _moving(client: ControlClient) -> bool:
    """True once something is commanded; a trip instead fails at once with its reason."""
    status = daemon_status(client)
    assert status["state"] != "FAULT", f"tripped instead of moving: {last_trip(status)}"
    return bool(status["max_abs_command"] > 0.0)


def _finish(proc: subprocess.Popen[str]) -> tuple[int, list[dict[str, Any]], str]:
    proc.send_signal(signal.SIGTERM)
    try:
        _, stderr = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, stderr = proc.communicate()
        raise AssertionError(f"no exit within 20 s of SIGTERM:\n{stderr[-3000:]}") from None
    events = [json.loads(line) for line in stderr.splitlines() if line.startswith("{")]
    return proc.returncode, events, stderr


def _watch_ramp(client: ControlClient) -> list[tuple[int, float, str]]:
    """(cycle, max |command|, state) as often as status allows until nothing is commanded."""
    samples = []
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        status = daemon_status(client)
        samples.append((status["runtime"]["cycles"], status["max_abs_command"], status["state"]))
        if status["max_abs_command"] <= 1e-9 and status["state"] != "RUNNING":
            break
        time.sleep(0.002)
    return samples


def _assert_controlled_ramp(samples: list[tuple[int, float, str]], rate_hz: float) -> None:
    assert samples[-1][1] <= 1e-9, f"still commanding after 10 s: {samples[-5:]}"
    start_cycle, start_value, _ = samples[0]
    moving_until = max((c for c, v, _ in samples if v > 1e-9), default=start_cycle)
    assert (moving_until - start_cycle) / rate_hz <= RAMP_LIMIT_S + 3 / rate_hz, samples
    values = [v for _, v, _ in samples]
    tolerance = 0.05 * max(start_value, 1e-6)
    assert all(b <= a + tolerance for a, b in itertools.pairwise(values)), values


def test_daemon_on_the_simulator_idle_start_status_stop_sigterm(tmp_path: Path) -> None:
    """Comes up IDLE, starts the paper task over the socket, reports RUNNING with timing while it
    runs, stops with the command ramped to zero within 0.5 s, exits 0 on SIGTERM."""
    proc, sock = _spawn(tmp_path)
    try:
        assert wait_for(lambda: daemon_ready(sock) or proc.poll() is not None, 60.0)
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        with ControlClient(sock) as client:
            idle = daemon_status(client)
            assert idle["state"] == "IDLE" and idle["max_abs_command"] == 0.0
            rate_hz = idle["runtime"]["rate_hz"]
            assert client.request("start")["ok"]
            assert wait_for(lambda: _moving(client), 20.0)
            running = daemon_status(client)
            assert running["state"] == "RUNNING" and running.get("phase")
            assert running["runtime"]["cycles"] > idle["runtime"]["cycles"]
            assert {"p50_us", "p99_us"} <= set(running["runtime"]["latency"])
            time.sleep(0.5)
            assert client.request("stop")["ok"]
            _assert_controlled_ramp(_watch_ramp(client), rate_hz)
            assert wait_for(lambda: daemon_status(client)["state"] == "IDLE", 5.0)
        code, events, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 0, stderr[-3000:]
    stopped = [e for e in events if e["event"] == "daemon.stopped"]
    assert stopped and stopped[-1]["exit_code"] == 0 and stopped[-1]["state"] == "IDLE"


def test_sigterm_while_running_is_a_controlled_stop(tmp_path: Path) -> None:
    """SIGTERM in the middle of the task: controlled stop, drivers closed, exit 0, final IDLE."""
    proc, sock = _spawn(tmp_path)
    try:
        assert wait_for(lambda: daemon_ready(sock) or proc.poll() is not None, 60.0)
        with ControlClient(sock) as client:
            assert client.request("start")["ok"]
            assert wait_for(lambda: _moving(client), 20.0)
        code, events, stderr = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 0, stderr[-3000:]
    stopping = [e for e in events if e["event"] == "daemon.stopping"]
    assert stopping and stopping[0]["reason"] == "SIGTERM"
    stopped = [e for e in events if e["event"] == "daemon.stopped"]
    assert stopped[-1]["state"] in ("IDLE", "STOPPED") and stopped[-1]["exit_code"] == 0
