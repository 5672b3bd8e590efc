"""The loop in a process of its own: the control socket and the log writer run in another PID,
each side notices the other's death, and neither death loses a logged cycle.

Real `irb6-hil run` subprocesses on the simulator, killed with real signals; the log is read back
with the mcap library (the loader), the socket's server identified by the kernel (SO_PEERCRED),
systemd's notifications received on a real datagram socket with the sender's credentials.
"""

from __future__ import annotations

import os
import signal
import socket
import struct
import time
from pathlib import Path

import numpy as np
from daemon_process import (
    START_TIMEOUT_S,
    events,
    finish,
    run_command,
    spawn,
    wait_moving,
)
from runtime_helpers import daemon_ready, daemon_status, wait_for

from irb6_hil.analysis.loader import load_log
from irb6_hil.errors import ControlSocketError
from irb6_hil.record.signals import TIMING
from irb6_hil.runtime.control_client import ControlClient


def _status(sock: Path) -> dict:
    with ControlClient(str(sock), timeout_s=5.0) as client:
        return daemon_status(client)


def _server_pid(sock: Path) -> int:
    """The process id at the other end of the control socket, as the kernel reports it."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect(str(sock))
        creds = probe.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    finally:
        probe.close()
    pid, _, _ = struct.unpack("3i", creds)
    return pid


def _threads(pid: int) -> set[str]:
    return {(p / "comm").read_text().strip() for p in Path(f"/proc/{pid}/task").iterdir()}


def _one_run(tmp_path: Path) -> Path:
    runs = [p for p in (tmp_path / "logs").iterdir() if p.is_dir()]
    assert len(runs) == 1, runs
    return runs[0]


def _assert_every_cycle_once(run: Path) -> np.ndarray:
    """The run's cycles, read back: consecutive, none twice, no gap record."""
    log = load_log(run)
    cycles = log.channels[TIMING]["cycle"].astype(np.int64)
    assert cycles.size > 0
    assert np.all(np.diff(cycles) == 1), np.flatnonzero(np.diff(cycles) != 1)[:5]
    assert log.gaps == []
    return cycles


def test_socket_and_writer_run_in_another_process_than_the_loop(tmp_path: Path) -> None:
    """The control socket is served by a different PID from the loop's (the kernel's peer
    credentials say so), the status names both, the log writer and socket threads live in that
    process and not in the loop's; the loop process's waiting main thread runs SCHED_FIFO below
    the loop, the plane's does not."""
    sock = tmp_path / "ctl.sock"
    proc = spawn(run_command(tmp_path, sock), tmp_path)
    try:
        assert wait_for(lambda: daemon_ready(str(sock)) or proc.poll() is not None, START_TIMEOUT_S)
        status = _status(sock)
        plane_pid = _server_pid(sock)
        assert status["runtime"]["pid"] == proc.pid
        assert status["control_plane"]["pid"] == plane_pid != proc.pid
        assert status["control_plane"]["loop_pid"] == proc.pid
        assert status["runtime"]["control_plane"]["pid"] == plane_pid
        plane_threads, loop_threads = _threads(plane_pid), _threads(proc.pid)
        assert {"irb6-socket", "irb6-recorder"} <= plane_threads
        assert not {"irb6-socket", "irb6-recorder"} & loop_threads
        assert "irb6-loop" in loop_threads
        # the loop process's main thread (tid = pid) waits for the loop at SCHED_FIFO two below
        # it; the plane it spawned does not inherit that (SCHED_RESET_ON_FORK)
        realtime = status["runtime"]["realtime"]
        main_policy = os.sched_getscheduler(proc.pid) & ~os.SCHED_RESET_ON_FORK
        if realtime["sched_fifo"] and realtime["waiting_thread_raised"]:
            assert main_policy == os.SCHED_FIFO
            assert os.sched_getparam(proc.pid).sched_priority == realtime["priority"] - 2
        else:
            assert main_policy == os.SCHED_OTHER
        assert os.sched_getscheduler(plane_pid) == os.SCHED_OTHER
        assert "heap_trims" in status["control_plane"]  # the writer's process trims its heap
    finally:
        proc.send_signal(signal.SIGTERM)
        code, _, stderr = finish(proc)
    assert code == 0, stderr[-3000:]


def test_a_killed_control_plane_stops_the_motion_is_replaced_and_loses_no_cycle(
    tmp_path: Path,
) -> None:
    """SIGKILL to the control-plane process mid-task: the loop reacts at once (a category 2
    stop, on_control_plane_loss 'stop'; a recorder loss), a new plane serves the socket, and the
    new writer logs what the dead one had not made durable: every cycle once, no gap."""
    sock = tmp_path / "ctl.sock"
    proc = spawn(run_command(tmp_path, sock, "--autostart"), tmp_path)
    try:
        wait_moving(proc, sock)
        before = _status(sock)
        old_plane = before["control_plane"]["pid"]
        os.kill(old_plane, signal.SIGKILL)

        def replaced() -> bool:
            try:
                status = _status(sock)  # the new plane, once the loop has published to it
                return bool(status["control_plane"]["pid"] != old_plane and status.get("cycles"))
            except (OSError, ControlSocketError):  # the dead plane's socket, or none yet
                return False

        assert wait_for(replaced, 60.0, interval_s=0.05), "no new control plane"
        after = _status(sock)
        assert after["state"] in ("STOPPING", "IDLE"), after["state"]  # the stop, not a fault
    finally:
        proc.send_signal(signal.SIGTERM)
        code, _, stderr = finish(proc)
    found = events(stderr)
    for e in found:  # the story of the kill, for a failure's report
        if e["level"] != "info" or e["event"].startswith(("plane.", "recorder")):
            print({k: v for k, v in e.items() if k not in ("timestamp", "logger")})
    lost = [e for e in found if e["event"] == "daemon.control_plane_lost"]
    assert len(lost) == 1 and lost[0]["action"] == "stop", lost
    # the loop saw the end of the link within a few cycles of the status read just before
    # the kill (the status is at most 20 ms old; the rest is this test's own delay)
    reaction_cycles = lost[0]["cycle"] - before["cycles"]
    print(f"control plane killed: the loop reacted {reaction_cycles} cycles after the status")
    assert 0 <= reaction_cycles <= 24
    assert any(e["event"] == "daemon.control_plane_restored" for e in found)
    assert any(e["event"] == "plane.writer_resumed" for e in found)
    run = _one_run(tmp_path)
    cycles = _assert_every_cycle_once(run)
    assert cycles[0] == 0 and cycles[-1] >= lost[0]["cycle"]
    # the new writer wrote a file of its own and rebuilt the dead one's unfinished file
    assert (run / "run-0002.mcap").exists() and (run / "run-0001.repaired.mcap").exists()
    assert not load_log(run).truncated
    stops = [e.message for e in load_log(run).events if e.name == "command"]
    assert any("control plane lost" in m for m in stops), stops
    assert code == 0, stderr[-3000:]


def test_a_killed_loop_is_reported_by_the_plane_which_writes_the_log_out(tmp_path: Path) -> None:
    """SIGKILL to the loop's process: the control plane reports it, writes out every cycle the
    loop had queued (the log is finished, every cycle once), and exits; only the loop's process
    ever fed the watchdog, and nothing feeds it after the kill."""
    sock = tmp_path / "ctl.sock"
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify.sock"))
    notify.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
    notify.settimeout(0.2)
    command = run_command(tmp_path, sock, "--autostart")
    env = {**os.environ, "NOTIFY_SOCKET": str(tmp_path / "notify.sock"), "WATCHDOG_USEC": "500000"}
    import subprocess

    proc = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    senders: list[tuple[int, str]] = []

    def receive(until: float) -> None:
        while time.monotonic() < until:
            try:
                data, anc, _, _ = notify.recvmsg(4096, socket.CMSG_SPACE(12))
            except TimeoutError:
                continue
            pid = next(struct.unpack("3i", d)[0] for lvl, typ, d in anc
                       if lvl == socket.SOL_SOCKET and typ == socket.SCM_CREDENTIALS)  # fmt: skip
            senders.append((pid, data.decode()))

    try:
        wait_moving(proc, sock)
        plane_pid = _status(sock)["control_plane"]["pid"]
        receive(time.monotonic() + 1.0)
        proc.send_signal(signal.SIGKILL)
        _, _, stderr = finish(proc)
        killed_at = len(senders)
        assert wait_for(lambda: not Path(f"/proc/{plane_pid}").exists(), 60.0, interval_s=0.05)
        receive(time.monotonic() + 1.0)
    finally:
        notify.close()
        if proc.poll() is None:
            proc.kill()
    found = events(stderr)
    assert any(e["event"] == "plane.loop_lost" for e in found), [e["event"] for e in found]
    assert any(m == "WATCHDOG=1" for _, m in senders[:killed_at])
    assert {pid for pid, _ in senders} == {proc.pid}
    assert len(senders) == killed_at  # nothing after the kill
    run = _one_run(tmp_path)
    assert not load_log(run).truncated  # the plane finished the file
    _assert_every_cycle_once(run)
