"""The issue's attacks on the running daemon, as a real subprocess on the simulator.

Each row of the table: SIGHUP while moving, a second daemon on the same robot (other socket,
deleted socket), an exception in the loop thread, --exit-when-done after a trip. Each ends in a
controlled stop with a stated exit code and a complete log (the MCAP file has its footer and
summary: mcap's own reader finds them), or in a refusal that names the holder. No wall-clock
assertions: the waits are bounded polls of the control socket.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest
from daemon_process import (
    START_TIMEOUT_S,
    assert_complete_log,
    events,
    finish,
    one,
    run_command,
    spawn,
    wait_moving,
)
from runtime_helpers import daemon_ready, wait_for

# The real CLI with one change: the data-path cycle raises once it has run 240 cycles (2 s), a
# stand-in for any bug in the loop thread.
_FAILING_CYCLE_MAIN = """
import sys
from irb6_hil.runtime.cycle import DataPathCycle
original = DataPathCycle.step
def step(self, slot):
    original(self, slot)
    if slot.index == 240:
        raise RuntimeError("injected bug in the data path")
DataPathCycle.step = step
from irb6_hil.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module", autouse=True)
def _needs_cycle_factory() -> None:
    try:
        import irb6_hil.runtime.cycle_factory  # noqa: F401
    except ImportError as err:
        pytest.skip(f"cycle_factory not yet available ({err})")


def test_sighup_while_moving_is_a_controlled_stop_with_a_complete_log(tmp_path: Path) -> None:
    """SIGHUP (terminal closed, SSH lost) while the task moves: the same controlled stop as
    SIGTERM, exit 0, the socket removed, the MCAP log finished (SIGHUP's default kills at once)."""
    sock = tmp_path / "ctl.sock"
    proc = spawn(run_command(tmp_path, sock, "--autostart"), tmp_path)
    try:
        wait_moving(proc, sock)
        proc.send_signal(signal.SIGHUP)
        code, _, stderr = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    logged = events(stderr)
    assert code == 0, stderr[-3000:]
    assert one(logged, "daemon.stopping")["reason"] == "SIGHUP"
    stopped = one(logged, "daemon.stopped")
    assert stopped["exit_code"] == 0 and stopped["state"] == "IDLE"
    assert not sock.exists()
    assert_complete_log(tmp_path)


def test_a_second_daemon_refuses_and_names_the_holder(tmp_path: Path) -> None:
    """While a daemon runs, a second one on the same robot (here: the same simulated robot, so
    the same record directory) refuses with the holder's pid whatever happened to the socket:
    with another socket path, and after the first daemon's socket file was deleted. It creates
    no run directory and touches no file of the first, whose log ends complete."""
    sock = tmp_path / "ctl.sock"
    first = spawn(run_command(tmp_path, sock), tmp_path)
    try:
        assert wait_for(lambda: daemon_ready(str(sock)) or first.poll() is not None,
                        START_TIMEOUT_S)  # fmt: skip
        assert first.poll() is None, first.communicate()[1][-3000:]
        refusals = []
        for other in (tmp_path / "other.sock", sock):
            if other == sock:
                sock.unlink()  # the socket file deleted while the first daemon runs
            second = subprocess.run(
                run_command(tmp_path, other, "--duration", "1"),
                cwd=tmp_path, capture_output=True, text=True, timeout=START_TIMEOUT_S, check=False,
            )  # fmt: skip
            refusals.append((second.returncode, second.stderr))
        first.send_signal(signal.SIGTERM)
        code, _, stderr = finish(first)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    for returncode, message in refusals:
        assert returncode == 2, message[-3000:]
        assert f"another irb6-hil daemon (pid {first.pid}) already drives" in message
        assert "Traceback" not in message
    assert code == 0, stderr[-3000:]
    run_dir = assert_complete_log(tmp_path)  # exactly one run directory: the first's
    assert [p.name for p in sorted(run_dir.glob("*.mcap"))] == ["run-0001.mcap"]


def test_an_exception_in_the_loop_thread_is_a_controlled_stop_exit_1(tmp_path: Path) -> None:
    """A bug that raises in the loop thread while the task moves: the error is logged with its
    traceback, the daemon makes the same controlled stop as for SIGTERM (ending IDLE, not with
    the process dying while RUNNING), finishes the log and exits 1."""
    sock = tmp_path / "ctl.sock"
    proc = spawn(run_command(tmp_path, sock, "--autostart", main=_FAILING_CYCLE_MAIN), tmp_path)
    try:
        code, _, stderr = finish(proc, START_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    logged = events(stderr)
    assert code == 1, stderr[-3000:]
    failed = one(logged, "daemon.cycle_failed")
    assert "injected bug in the data path" in failed["error"]
    assert failed["state"] == "RUNNING"
    exception = failed["exception"][0]  # structlog's structured traceback
    assert exception["exc_type"] == "RuntimeError" and exception["frames"], failed
    assert one(logged, "daemon.stopping")["reason"] == "error"
    stopped = one(logged, "daemon.stopped")
    assert stopped["exit_code"] == 1 and stopped["state"] == "IDLE"
    assert not sock.exists()
    assert_complete_log(tmp_path)


def test_exit_when_done_after_a_trip_exits_1_naming_it(tmp_path: Path) -> None:
    """--autostart --exit-when-done with a NaN force at 1 s: the trip (non_finite) ends the task,
    and the daemon exits 1 once the stop has run out, saying which trip ended it, rather than
    waiting forever for a task that cannot finish."""
    sock = tmp_path / "ctl.sock"
    command = run_command(tmp_path, sock, "--autostart", "--exit-when-done",
                       "--fault", "1.0:nan_force:z", "--duration", "600")  # fmt: skip
    proc = spawn(command, tmp_path)
    try:
        code, _, stderr = finish(proc, START_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    logged = events(stderr)
    assert code == 1, stderr[-3000:]
    trip = next(e for e in logged if e["event"] == "safety.trip")
    assert trip["reason"] == "non_finite"
    assert one(logged, "daemon.task_tripped")["trip"].startswith("non_finite (category 1)")
    assert one(logged, "daemon.stopped")["reason"] == "trip"
    assert "the task did not finish (stop: trip: non_finite (category 1)" in stderr
    assert_complete_log(tmp_path)
