"""The real CAN path: the daemon's socketcan backend and the bus peer as two processes on vcan0.

Runs where AF_CAN and vcan0 exist; tests/drivers/run_socketcan.sh runs it inside
tools/canvm.sh on machines without. The peer advances simulated time per SYNC, so the
result does not depend on how slow the (emulated) CPU is.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from irb6_hil.composition import load_config
from irb6_hil.drivers.registry import open_drivers
from tests.drivers.conftest import socketcan_skip_reason
from tests.paper_checks import assert_paper_flat_run

pytestmark = pytest.mark.socketcan
REPO = Path(__file__).resolve().parents[2]
READY_TIMEOUT_S = 300.0  # imports in an emulated guest take tens of seconds
MOVING, STOPPED = 80, 40  # cycles of setpoints, then of zero


def _lines(stream: object, sink: queue.Queue[str]) -> None:
    for line in stream:  # type: ignore[attr-defined]
        sink.put(line)


def start_peer(*extra: str) -> Iterator[subprocess.Popen[str]]:
    """``irb6-hil sim-peer`` on vcan0 in its own process; SIGTERM stops it, exit status 0."""
    reason = socketcan_skip_reason()
    if reason:
        pytest.skip(reason)
    command = [
        sys.executable,
        "-m",
        "irb6_hil.cli",
        "sim-peer",
        "--interface",
        "socketcan",
        "--channel",
        "vcan0",
        "--config",
        "config/socketcan.yaml",
        "--idle-exit-s",
        "120",
        *extra,
    ]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    process = subprocess.Popen(
        command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_lines, args=(process.stdout, lines), daemon=True).start()
    try:
        line = lines.get(timeout=READY_TIMEOUT_S)
        assert line.startswith("sim-peer: ready"), line
        yield process
    finally:
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=120)
    assert process.returncode == 0


@pytest.fixture
def peer_process() -> Iterator[subprocess.Popen[str]]:
    """The bus peer with the tests' fake plant."""
    yield from start_peer("--plant-factory", "tests.drivers.fakes:fake_plant_factory")


@pytest.fixture
def paper_peer() -> Iterator[subprocess.Popen[str]]:
    """The bus peer with the project's joint-space plant and config/socketcan.yaml's task."""
    yield from start_peer()


def test_daemon_and_peer_processes(peer_process: subprocess.Popen[str]) -> None:
    """Start-up by SDO and NMT, the enable sequence, 120 SYNC cycles of setpoints and feedback
    (each a round trip between two processes, seconds apart in an emulated guest)."""
    config = load_config(REPO / "config/socketcan.yaml", check_stability=False)
    period = 1.0 / config.runtime.rate_hz
    with open_drivers(config) as drivers:
        actuator, sensor = drivers.actuator, drivers.force_sensor
        assert drivers.world is None and drivers.peer is None  # both live in the other process
        start = actuator.read().position_rad
        actuator.enable()
        setpoint = np.array([0.0, 0.0, 12.0, -3.0, 0.0])
        fresh = 0
        for cycle in range(MOVING + STOPPED):
            state = actuator.read()
            sample = sensor.read()
            fresh += state.fresh and sample.fresh
            actuator.write(setpoint if cycle < MOVING else np.zeros(5), 2 * period)
        state = actuator.read()
        status = actuator.status
    assert not status.faults, status.reason
    assert fresh == MOVING + STOPPED
    moved = state.position_rad - start
    # MOVING cycles at 12 and -3 rad/s behind a 25 ms first-order lag, then STOPPED cycles of zero
    # (13 time constants): the lag delays the motion but keeps its integral.
    assert moved[2] == pytest.approx(12.0 * MOVING * period, rel=0.03)
    assert moved[3] == pytest.approx(-3.0 * MOVING * period, rel=0.03)
    assert abs(state.velocity_rad_s).max() < 0.01
    assert sample.ok, sample.reason


@pytest.mark.socketcan_task
def test_paper_flat_over_socketcan(paper_peer: subprocess.Popen[str], tmp_path: Path) -> None:
    """The paper's flat task through the daemon's data path, drives and sensor in the peer process:
    no trip, and the paper's numbers (as tests/runtime/test_cycle_backends.py asks in-process)."""
    from irb6_hil.runtime.cycle_factory import offline_cycle
    from irb6_hil.runtime.offline import run_task

    # A 100 mm slide instead of 300 mm: each cycle runs as plain Python in an emulated guest
    # (about 0.15 s a cycle), and a second of sliding shows the held force and the friction.
    overrides = [f"record.directory={tmp_path}", "task.slide_distance_m=0.1"]
    config = load_config(REPO / "config/socketcan.yaml", overrides, check_stability=False)
    snapshot = run_task(*offline_cycle(config))
    assert_paper_flat_run(snapshot)
