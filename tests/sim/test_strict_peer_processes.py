"""The daemon (`irb6-hil run`, can backend) and the strict bus peer (`irb6-hil sim-peer --strict`)
as two processes on one udp_multicast bus (interface-local IPv6 group, a port of each test's own).

The normal task runs to the end, and four failures of a real bus are handled: category 0 on one
drive's fault, a killed daemon, reset while the cause lasts, a rebooted drive. Drives are steered
and watched through the peer's fault-injection pipe (irb6_hil.sim.peer_control); the daemon
through its control socket. Waits are bounded liveness limits, not timing measurements.
"""

from __future__ import annotations

import itertools
import re
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from irb6_hil.drivers.can.bus import loopback_channel
from tests.sim.peer_processes import TASK_S, Daemon, Peer, udp_multicast_skip_reason, wait

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def shared_peer() -> Iterator[tuple[Peer, str]]:
    """One strict peer for the module (its start-up is the slow part on a loaded host)."""
    reason = udp_multicast_skip_reason()
    if reason:
        pytest.skip(reason)
    channel = loopback_channel()
    peer = Peer(channel)
    try:
        yield peer, channel
    finally:
        peer.stop()


@pytest.fixture
def bus(
    shared_peer: tuple[Peer, str], tmp_path: Path
) -> Iterator[tuple[Peer, Callable[[], Daemon]]]:
    """The peer with every drive power-cycled, and a way to start daemons on it (killed after)."""
    peer, channel = shared_peer
    assert peer.process.poll() is None, "the peer process died"
    peer.request("restore")
    daemons: list[Daemon] = []

    def start_daemon() -> Daemon:
        daemons.append(Daemon(channel, tmp_path / f"d{len(daemons)}"))
        return daemons[-1]

    try:
        yield peer, start_daemon
    finally:
        for daemon in daemons:
            daemon.stop(signal.SIGKILL)


_RAMP_VISIBLE_COUNTS_S = 100  # a ramp's shape shows above integer rounding


def _running(daemon: Daemon) -> None:
    assert daemon.request("start")["ok"]
    assert wait(daemon.moving, 30.0), daemon.log()[-3000:]


def _sync_of(cause: str) -> int:
    found = re.match(r"sync (\d+):", cause)
    return int(found.group(1)) if found else -1


def test_normal_task_runs_to_the_end(bus: tuple[Peer, Callable[[], Daemon]]) -> None:
    """Across processes against the strict drives: start-up by SDO and NMT, enable, the paper's
    flat task to the end with the force held at -40 N; then SIGTERM to the daemon leaves the
    peer running and its drives disabled by the daemon's close."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)
    assert wait(lambda: daemon.status()["task_done"], TASK_S), daemon.status()["safety"]
    status = daemon.status()
    assert status["safety"]["last_trip"] is None and status["actuator"]["faults"] == 0
    assert status["metrics"]["task_phase"] == "done"
    assert status["metrics"]["slide_mean_fz_n"] == pytest.approx(-40.0, abs=1.0)
    assert daemon.stop() == 0
    assert peer.process.poll() is None
    drives = peer.drives()
    assert all(d["state"] == "switch_on_disabled" for d in drives), drives
    assert all(d["nmt"] == "PRE-OPERATIONAL" for d in drives), drives


# The daemon sees the fault in the first cycle after the EMCY and the statusword reach its receive
# thread; behind CPU burners that can be cycles later: a wall-clock matter, judged alone.
@pytest.mark.realtime
def test_category_0_on_one_drive_fault_disables_every_drive(
    bus: tuple[Peer, Callable[[], Daemon]],
) -> None:
    """A fault + EMCY on node 3 trips category 0: every drive leaves operation enabled within
    2 SYNCs of the fault (IEC 60204-1 category 0; CiA 402 disable voltage to all)."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)
    at = peer.request("fault", axis=2, code=0x2310)["sync"]
    assert wait(lambda: daemon.status()["state"] == "FAULT", 10.0)

    def all_stopped() -> bool:
        return all(d["stop_causes"] for d in peer.drives())

    wait(all_stopped, 3.0)
    drives = peer.drives()
    late = [d["node"] for d in drives if not any(_sync_of(c) <= at + 2 for c in d["stop_causes"])]
    assert not late, (at, [(d["node"], d["state"], d["stop_causes"]) for d in drives])


def test_category_1_ramps_then_disables_every_drive(
    bus: tuple[Peer, Callable[[], Daemon]],
) -> None:
    """`stop` (category 1, the operator stop's default) while moving: the moving drives' targets
    ramp down over several SYNCs with operation enabled held (IEC 60204-1 9.2.2 category 1: a
    controlled stop with power available, then removal of power), and every drive gets disable
    voltage (CiA 402 controlword 0x0000: operation enabled -> switch on disabled) only at the end
    of the ramp, with a zero target: the last target it ran while enabled is within the ramp's
    final tenth, not a cut from speed."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)

    # While sliding: a stop during the approach drops the motion into the surface at once (the
    # runtime's stop shaping, for contact safety), the slide's tangential motion ramps.
    assert wait(lambda: daemon.status()["phase"] == "slide", TASK_S), daemon.status()["safety"]
    at = peer.request("syncs")["count"]
    assert daemon.request("stop")["ok"]

    def all_stopped() -> bool:
        return all(d["stop_causes"] for d in peer.drives())

    assert wait(all_stopped, 10.0), peer.drives()
    drives, history = peer.drives(), peer.request("history")["drives"]
    causes = [d["stop_causes"][0] for d in drives]
    assert all("switch_on_disabled (controlword 0x0000)" in c for c in causes), causes
    ramped = []
    for node, (trace, cause) in enumerate(zip(history, causes, strict=True), start=1):
        off = _sync_of(cause)
        assert [cw_target for sync, *cw_target in trace if sync == off] == [[0x0000, 0]], node
        window = [(cw, target) for sync, cw, target in trace if at <= sync < off]
        assert window and all(cw == 0x000F for cw, _ in window), (node, window)
        magnitudes = [abs(target) for _, target in window]
        if max(magnitudes) < _RAMP_VISIBLE_COUNTS_S:
            continue  # a motor barely moving (a few counts/s of the pose hold): no ramp to see
        tail = magnitudes[magnitudes.index(max(magnitudes)) :]
        # The ramp is Cartesian, mapped through the Jacobian of the moving pose each cycle: a
        # motor's target may wobble a little on the way down, never climb back.
        assert all(b - a <= 0.05 * tail[0] for a, b in itertools.pairwise(tail)), (node, tail)
        halved = next((i for i, value in enumerate(tail) if value <= 0.5 * tail[0]), len(tail))
        assert halved >= 5, f"node {node}: half speed after {halved} SYNCs: a cut, no ramp"
        assert tail[-1] <= 0.1 * tail[0], f"node {node}: power removed at {tail[-1]} of {tail[0]}"
        ramped.append(node)
    assert ramped, "no drive ramped: the stop was a cut, not category 1"


def test_killed_daemon_stops_every_drive(bus: tuple[Peer, Callable[[], Daemon]]) -> None:
    """SIGKILL of the daemon while moving: the peer keeps running, and every drive applies its
    abort connection reaction (0x6007) on its consumer-heartbeat timeout (0x1016), the peer
    reporting that cause (CiA 301 7.2.8.3.2.2, CiA 402 6.1.1)."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)
    daemon.stop(signal.SIGKILL)
    assert peer.process.poll() is None

    def all_stopped() -> bool:
        return all(d["state"] != "operation_enabled" for d in peer.drives())

    wait(all_stopped, 5.0)
    drives = peer.drives()
    assert all(d["state"] != "operation_enabled" for d in drives), drives
    assert all(any("consumer heartbeat" in c for c in d["stop_causes"]) for d in drives), drives


@pytest.mark.parametrize("cause", ["heartbeat", "tpdo"])
def test_reset_refused_while_the_cause_lasts(
    bus: tuple[Peer, Callable[[], Daemon]], cause: str
) -> None:
    """A drive's heartbeat stops (or its TPDOs do): the trip latches, and `reset` is refused,
    with the reason, for as long as the cause lasts; once it is gone, `reset` is accepted."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)
    peer.request(cause, axis=1, on=False)
    assert wait(lambda: daemon.status()["state"] == "FAULT", 10.0)
    time.sleep(0.5)  # the cause persists; let the daemon see several cycles of it
    refused = daemon.request("reset")
    assert not refused["ok"] and "node 2" in str(refused), refused
    assert daemon.status()["state"] == "FAULT"
    peer.request(cause, axis=1, on=True)
    assert wait(lambda: daemon.request("reset")["ok"], 5.0)


def test_rebooted_drive_is_reconfigured_by_reset(bus: tuple[Peer, Callable[[], Daemon]]) -> None:
    """A drive that reboots mid-run (boot-up, object dictionary lost) is a fault; `reset`
    reconfigures it (mapping, heartbeat, mode by SDO) and succeeds once it is operational; the
    next `start` runs a task to the end."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)
    peer.request("reboot", axis=3)
    assert wait(lambda: daemon.status()["state"] == "FAULT", 10.0)
    assert wait(lambda: daemon.request("reset")["ok"], 10.0)
    assert peer.drives()[3]["nmt"] == "OPERATIONAL"
    _running(daemon)
    assert wait(lambda: daemon.status()["task_done"], TASK_S), daemon.status()["safety"]


def test_emcy_warning_logs_and_the_task_runs_on(bus: tuple[Peer, Callable[[], Daemon]]) -> None:
    """A warning EMCY from node 2 (statusword bit 7, error register 0, CiA 301 7.2.7) while the
    task runs: the daemon logs it with code and class, trips nothing, and every drive stays in
    operation enabled for the next 60 SYNCs (half a second)."""
    peer, start_daemon = bus
    daemon = start_daemon()
    _running(daemon)
    peer.request("warn", axis=1, code=0x4210)
    after = peer.request("syncs")["count"] + 60
    assert wait(lambda: peer.request("syncs")["count"] >= after, 10.0)
    status = daemon.status()
    assert status["safety"]["last_trip"] is None and status["actuator"]["faults"] == 0, status
    assert all(d["state"] == "operation_enabled" for d in peer.drives())
    assert wait(lambda: "EMCY 0x4210 (temperature)" in daemon.log(), 5.0), daemon.log()[-3000:]
