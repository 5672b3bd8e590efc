"""The paper's flat task with the drives, the sensor and the plant in another process, on the
host: the bus peer (`irb6-hil sim-peer`, the joint-space plant of config/socketcan.yaml) on
python-can's udp_multicast bus on loopback. The same task over SocketCAN runs in the emulated guest
only on request (marker `socketcan_task`): there it takes minutes, here seconds, and the SocketCAN
transport itself is what the guest's other tests check."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from irb6_hil.composition import load_config
from irb6_hil.drivers.can.bus import loopback_channel
from tests.paper_checks import assert_paper_flat_run
from tests.sim.peer_processes import udp_multicast_skip_reason

REPO = Path(__file__).resolve().parents[2]
READY_TIMEOUT_S = 120.0  # the peer's first start compiles the plant's kernels


@pytest.fixture
def udp_peer() -> Iterator[str]:
    """The bus peer in its own process on a loopback udp_multicast channel; the channel."""
    reason = udp_multicast_skip_reason()
    if reason:
        pytest.skip(reason)
    channel = loopback_channel()
    command = [
        sys.executable, "-m", "irb6_hil.cli", "sim-peer", "--interface", "udp_multicast",
        "--channel", channel, "--config", "config/socketcan.yaml", "--idle-exit-s", "120",
    ]  # fmt: skip
    process = subprocess.Popen(
        command, cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), text=True,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        for line in process.stdout:  # type: ignore[union-attr]
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    try:
        line = lines.get(timeout=READY_TIMEOUT_S)
        assert line.startswith("sim-peer: ready"), line
        yield channel
    finally:
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=60)
    assert process.returncode == 0


def test_paper_flat_with_the_peer_in_another_process(udp_peer: str, tmp_path: Path) -> None:
    """The daemon's data path against drives in another process: no trip, the paper's numbers."""
    from irb6_hil.runtime.cycle_factory import offline_cycle
    from irb6_hil.runtime.offline import run_task

    overrides = [
        f"record.directory={tmp_path}",
        "drivers.actuator=can",
        "drivers.force_sensor=can",
        "drivers.can.interface=udp_multicast",
        f"drivers.can.channel={udp_peer}",
    ]
    config = load_config(REPO / "config/socketcan.yaml", overrides, check_stability=False)
    snapshot = run_task(*offline_cycle(config))
    assert_paper_flat_run(snapshot)
