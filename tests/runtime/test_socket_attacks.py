"""Attacks on the control socket, one test per attack, against one real daemon.

`irb6-hil run` on the simulator runs as a subprocess (shared by the module's tests, so the suite
stays quick on two cores) with a long task RUNNING. Each test sends its attack, checks that it got
a clear error, and then that the daemon still answers ``status``, is still RUNNING, and answers
``stop`` (after which the task is started again; a liveness check with generous timeouts, not a
speed target). The fixture's end sends ``stop``, SIGTERM, and
checks that every cycle the daemon ran is in its MCAP log and that no trip happened.

The daemon's deadline-miss limits are set to their loosest (120 late cycles, 1200 skipped slots):
on a shared machine other processes' SCHED_FIFO threads can delay the loop whatever the socket
does, and a test must not judge wall-clock timing. What the attacks cost the loop's deadlines is
measured in benchmarks/bench_socket.py, with host stalls counted apart.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from runtime_helpers import daemon_ready, daemon_status, wait_for

from irb6_hil.analysis.loader import load_log
from irb6_hil.cli import main
from irb6_hil.commands.control import last_trip
from irb6_hil.runtime.control_client import ControlClient, send_request

REPO = Path(__file__).resolve().parents[2]
SIM_CONFIG = REPO / "config" / "sim.yaml"
LIVE_S = 30.0  # generous: a loaded two-core machine, not a speed target
ALIAS_BOMB = (  # a few hundred bytes of YAML that expand to 9**9 nodes
    'a: &a ["x","x","x","x","x","x","x","x","x"]\n'
    "b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n"
    "c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
    "d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\n"
    "e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\n"
    "f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\n"
    "g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\n"
    "h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]\n"
    "i: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]\n"
)
SECRET = "$6$s3cr3t$hashvalue"


@dataclass
class Daemon:
    """The running daemon subprocess and where it listens."""

    proc: subprocess.Popen[str]
    sock: str
    cwd: Path


def strict(line: bytes) -> dict[str, Any]:
    """A reply parsed as a strict JSON reader would (NaN and Infinity are not JSON)."""

    def refuse(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    return dict(json.loads(line, parse_constant=refuse))


def raw(sock_path: str, payload: bytes) -> list[dict[str, Any]]:
    """Send raw bytes, half-close, read the replies until the daemon closes."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(LIVE_S)
        sock.connect(sock_path)
        sock.sendall(payload)
        sock.shutdown(socket.SHUT_WR)
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    return [strict(line) for line in data.splitlines() if line]


def assert_live_and_running(daemon: Daemon) -> dict[str, Any]:
    """The daemon answers status from a new connection, its task is still RUNNING, and it
    answers stop too (then the task is started again for the next attack)."""
    assert daemon.proc.poll() is None, "the daemon exited"
    status = send_request(daemon.sock, "status", timeout_s=LIVE_S)
    assert status["ok"], status
    assert status["state"] == "RUNNING", f"left RUNNING: {last_trip(status)}"
    assert send_request(daemon.sock, "stop", timeout_s=LIVE_S)["ok"]
    with ControlClient(daemon.sock, timeout_s=LIVE_S) as client:
        assert wait_for(lambda: daemon_status(client)["state"] == "IDLE", LIVE_S)
    _start_and_wait_running(daemon.sock)
    return status


def _start_and_wait_running(sock: str) -> None:
    with ControlClient(sock, timeout_s=LIVE_S) as client:
        reply = client.request("start")
        assert reply["ok"], reply
        assert daemon_status(client)["state"] == "RUNNING"


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    """One simulator daemon with a long task (60 s settle) RUNNING; checked at the end."""
    cwd = tmp_path_factory.mktemp("attacked")
    sock = str(cwd / "ctl.sock")
    command = [
        sys.executable, "-m", "irb6_hil.cli", "run", "--config", str(SIM_CONFIG),
        "--set", f"runtime.socket_path={sock}",
        "--set", "runtime.realtime.mlockall=false",
        "--set", "task.settle_s=60",
        "--set", "safety.deadline_miss_trip_count=120",
        "--set", "safety.deadline_skipped_trip_slots=1200",
        "--log-format", "json",
    ]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    proc = subprocess.Popen(
        command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        assert wait_for(lambda: daemon_ready(sock) or proc.poll() is not None, 90.0)
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        _start_and_wait_running(sock)
        yield Daemon(proc, sock, cwd)
        _finish_and_check_the_log(Daemon(proc, sock, cwd))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _finish_and_check_the_log(daemon: Daemon) -> None:
    """stop is answered, SIGTERM exits 0, every cycle run is logged, no trip happened, and each
    command event in the log names its sender's uid (the daemon's own stop names its reason)."""
    assert send_request(daemon.sock, "stop", timeout_s=LIVE_S)["ok"]
    daemon.proc.send_signal(signal.SIGTERM)
    _, stderr = daemon.proc.communicate(timeout=60)
    assert daemon.proc.returncode == 0, stderr[-3000:]
    events = [json.loads(line) for line in stderr.splitlines() if line.startswith("{")]
    stopped = [e for e in events if e["event"] == "daemon.stopped"][-1]
    assert not [e for e in events if e["event"] == "control_socket.died"]
    run = load_log(next(p for p in (daemon.cwd / "logs").iterdir() if p.is_dir()))
    assert run.cycles == stopped["cycles"]
    trips = [e.message for e in run.events if e.name == "safety"]
    assert trips == [], trips
    commands = [json.loads(e.message) for e in run.events if e.name == "command"]
    assert [c["command"] for c in commands if not c.get("refused")][:2] == ["start", "stop"]
    # who did it, as the kernel saw the sender: this test process; the one command without a
    # sender is the daemon's own stop on SIGTERM, logged so that replay stops there too
    assert {c["args"]["peer"]["peer_uid"] for c in commands if "peer" in c["args"]} == {os.getuid()}
    own = [c for c in commands if "peer" not in c["args"]]
    assert own == [{"command": "stop", "args": {"message": "daemon stopping (SIGTERM)"}}], own


def test_a_line_of_1001_brackets_is_refused_and_stop_still_answers(daemon: Daemon) -> None:
    """Row 1: a line of 1001 '[' gets "nested deeper"; the socket thread lives on."""
    replies = raw(daemon.sock, b"[" * 1001 + b"\n")
    assert len(replies) == 1 and "nested deeper than 4 levels" in replies[0]["error"]
    assert_live_and_running(daemon)


def test_start_with_a_binary_file_deep_yaml_or_the_zero_device(
    daemon: Daemon, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Row 2: the CLI refuses a binary file and /dev/zero itself (it reads the file, not the
    daemon); deeply nested YAML is refused by the daemon's validator. Nothing stalls the loop."""
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * 5000 + "\n")
    assert main(["start", str(binary), "--socket", daemon.sock]) == 2
    assert "not UTF-8 text" in capsys.readouterr().err
    assert main(["start", "/dev/zero", "--socket", daemon.sock]) == 2
    assert "/dev/zero: not a regular file" in capsys.readouterr().err
    assert main(["start", str(deep), "--socket", daemon.sock, "--timeout", str(LIVE_S)]) == 1
    assert "refused: nested deeper than 32 levels" in capsys.readouterr().err
    text = {"name": "nul.yaml", "yaml": "force_setpoint_n: -1\x00"}
    reply = send_request(daemon.sock, "start", timeout_s=LIVE_S, task=text)
    assert not reply["ok"] and "not text (NUL" in reply["error"]
    assert_live_and_running(daemon)


def test_start_with_a_fifo_never_blocks(
    daemon: Daemon, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Row 3: a FIFO (no writer) is refused by the CLI without blocking, and a path sent to
    the daemon is refused without being opened."""
    fifo = tmp_path / "task.fifo"
    os.mkfifo(fifo)
    assert main(["start", str(fifo), "--socket", daemon.sock]) == 2
    assert "not a regular file" in capsys.readouterr().err
    replies = raw(daemon.sock, json.dumps({"cmd": "start", "task": str(fifo)}).encode() + b"\n")
    assert "the daemon opens no file you name" in replies[0]["error"]
    assert_live_and_running(daemon)


def test_a_yaml_alias_bomb_is_refused_before_it_expands(
    daemon: Daemon, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Row 4: the alias bomb (324 bytes, 72 aliases) is refused before anything expands it;
    the task runs on, no trip."""
    assert len(ALIAS_BOMB.encode()) < 400
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(ALIAS_BOMB)
    assert main(["start", str(bomb), "--socket", daemon.sock, "--timeout", str(LIVE_S)]) == 1
    assert "refused: more than 64 aliases" in capsys.readouterr().err
    status = assert_live_and_running(daemon)
    assert status["safety"]["last_trip"] is None


def test_clients_trickling_bytes_cannot_keep_stop_out(daemon: Daemon) -> None:
    """Row 5: ten clients holding every connection with a byte each: stop from a new
    connection is answered, the tricklers are dropped, and a new start runs."""
    tricklers = []
    try:
        for _ in range(10):
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.settimeout(LIVE_S)
            sock.connect(daemon.sock)
            sock.sendall(b"{")
            tricklers.append(sock)
        assert send_request(daemon.sock, "stop", timeout_s=LIVE_S)["ok"]
        for sock in tricklers:
            with contextlib.suppress(ConnectionResetError):
                while sock.recv(4096):
                    pass  # the daemon closes each one
    finally:
        for sock in tricklers:
            sock.close()
    with ControlClient(daemon.sock, timeout_s=LIVE_S) as client:
        assert wait_for(lambda: daemon_status(client)["state"] == "IDLE", LIVE_S)
    _start_and_wait_running(daemon.sock)
    assert_live_and_running(daemon)


def test_10k_pipelined_status_requests_beside_two_cpu_burners(daemon: Daemon) -> None:
    """Row 6: 10,000 status requests in one stream while two processes burn both CPUs: the
    flood is paced (not refused), another client is answered, the task runs on, no trip."""
    burn = "import time\nend = time.monotonic() + 60\nwhile time.monotonic() < end: pass\n"
    burners = [subprocess.Popen([sys.executable, "-c", burn]) for _ in range(2)]
    flood = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        flood.settimeout(LIVE_S)
        flood.connect(daemon.sock)
        payload = b'{"cmd":"status"}\n' * 10_000
        sender = threading.Thread(target=_send_quietly, args=(flood, payload), daemon=True)
        sender.start()
        for _ in range(3):
            assert_live_and_running(daemon)
        first = flood.recv(65536)
        assert strict(first.split(b"\n")[0])["ok"]  # the flood is being answered, paced
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
        flood.close()
    assert_live_and_running(daemon)


def _send_quietly(sock: socket.socket, payload: bytes) -> None:
    with contextlib.suppress(OSError):  # closed by the test while still blocked in sendall
        sock.sendall(payload)


def test_a_task_naming_a_secret_file_never_quotes_it(
    daemon: Daemon, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Row 7: a path is refused unopened; a shadow-like file the CLI could read (run as root
    here) is sent, refused, and the reply quotes none of its lines."""
    shadow = tmp_path / "shadow"
    shadow.write_text(f"root:{SECRET}:19000:0:99999:7:::\nop:{SECRET}:19000:0:99999:7:::\n")
    shadow.chmod(0o600)
    replies = raw(daemon.sock, json.dumps({"cmd": "start", "task": str(shadow)}).encode() + b"\n")
    assert SECRET not in json.dumps(replies) and not replies[0]["ok"]
    assert main(["start", str(shadow), "--socket", daemon.sock, "--timeout", str(LIVE_S)]) == 1
    err = capsys.readouterr().err
    assert "<a key that is no task setting>: unknown key" in err and SECRET not in err
    assert_live_and_running(daemon)


@pytest.mark.parametrize(
    ("request_id", "error"),
    [(b"NaN", "NaN is not a number"), (b"1e999", "overflows a float"),
     (b"9" * 5000, "an integer longer than 20 digits")],
    ids=["NaN", "1e999", "5000 digits"],
)  # fmt: skip
def test_non_finite_and_huge_ids_get_a_valid_json_error(
    daemon: Daemon, request_id: bytes, error: str
) -> None:
    """Row 8: NaN, 1e999 and a 5000-digit id get a strict-JSON error naming the rule."""
    replies = raw(daemon.sock, b'{"cmd": "status", "id": ' + request_id + b"}\n")
    assert len(replies) == 1 and error in replies[0]["error"] and "id" not in replies[0]
    assert_live_and_running(daemon)


def test_the_undocumented_task_config_form_is_refused(daemon: Daemon) -> None:
    """Row 9: {"cmd": "start", "task_config": {...}} is an unknown field, not a second way in."""
    line = b'{"cmd": "start", "task_config": {"force_setpoint_n": -5.0}}\n'
    replies = raw(daemon.sock, line)
    assert "start: unknown field 'task_config'; allowed: cmd, id, task" in replies[0]["error"]
    assert_live_and_running(daemon)
