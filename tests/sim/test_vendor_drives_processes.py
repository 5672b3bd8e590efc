"""Across processes: the daemon (`irb6-hil run`, can backend) runs the flat
task to the end against strict drives as vendors ship them (`irb6-hil sim-peer --strict` with the
mode display 50 ms late, TPDO3 enabled at boot, and another node on the bus sending its heartbeat
and a TPDO), on one udp_multicast bus. Waits are bounded liveness limits, not timing measurements.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from irb6_hil.drivers.can.bus import loopback_channel
from tests.sim.peer_processes import TASK_S, Daemon, Peer, udp_multicast_skip_reason, wait

pytestmark = pytest.mark.slow
OTHER_NODE = 0x20


@pytest.fixture
def vendor_peer() -> Iterator[tuple[Peer, str]]:
    reason = udp_multicast_skip_reason()
    if reason:
        pytest.skip(reason)
    channel = loopback_channel()
    extra = ("--mode-display-delay-ms", "50", "--extra-tpdo", "--other-node", str(OTHER_NODE))
    peer = Peer(channel, *extra)
    try:
        yield peer, channel
    finally:
        peer.stop()


def test_task_runs_to_the_end_with_vendor_drives(
    vendor_peer: tuple[Peer, str], tmp_path: Path
) -> None:
    """CiA 402-2 0x6061 following 0x6060 50 ms late, a TPDO the drives ship enabled (CiA 301
    PDO COB-ID bit 31) and another node's frames: start-up, enable and the flat task to the end
    without a trip, force held at -40 N; the extra TPDO is marked not valid on every drive."""
    peer, channel = vendor_peer
    daemon = Daemon(channel, tmp_path)
    try:
        assert daemon.request("start")["ok"]
        assert wait(daemon.moving, 30.0), daemon.log()[-3000:]
        assert wait(lambda: daemon.status()["task_done"], TASK_S), daemon.status()["safety"]
        status = daemon.status()
        assert status["safety"]["last_trip"] is None and status["actuator"]["faults"] == 0
        assert status["metrics"]["slide_mean_fz_n"] == pytest.approx(-40.0, abs=1.0)
        drives = peer.drives()
        assert all(d["mode_display"] == 9 for d in drives), drives
        assert all(d["tpdo_cob_ids"][2] & 0x8000_0000 for d in drives), drives  # TPDO3 off
        assert daemon.stop() == 0
    finally:
        daemon.stop(signal.SIGKILL)
