"""The control socket's limits in-process (FakeCycle daemon): hostile input gets an error, slow
and idle clients are dropped, the rate is bounded, a dead socket thread is a fault the loop sees,
and every command carries the sender's credentials."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import tempfile
import threading
from pathlib import Path
from typing import Any

import pytest
from runtime_helpers import DaemonThread, RecordingNotifier, make_daemon, runtime_config, wait_for
from structlog.testing import capture_logs

from irb6_hil.errors import ControlSocketError
from irb6_hil.runtime.control_client import ControlClient, send_request
from irb6_hil.runtime.control_connection import TokenBucket
from irb6_hil.runtime.daemon import Daemon, DaemonOptions
from irb6_hil.runtime.fake_cycle import FakeCycle
from irb6_hil.runtime.peer import AccessPolicy, Peer
from irb6_hil.runtime.protocol import TaskText
from irb6_hil.runtime.task_text import TaskValidator, ValidationJob


def strict_json(line: bytes) -> Any:
    """Parse as a strict JSON reader would: NaN and Infinity are not JSON."""

    def refuse(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    return json.loads(line, parse_constant=refuse)


def exchange(sock: socket.socket, payload: bytes) -> dict[str, Any]:
    """Send ``payload`` on an open connection and read one reply line."""
    sock.sendall(payload)
    data = b""
    while not data.endswith(b"\n"):
        chunk = sock.recv(65536)
        assert chunk, f"closed after {data!r}"
        data += chunk
    return dict(strict_json(data))


@pytest.fixture
def running(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A daemon with a running FakeCycle task and short client timeouts."""
    cycle = FakeCycle(task_cycles=10**9)
    config = runtime_config(
        tmp_path, control_socket={"request_timeout_s": 0.3, "idle_timeout_s": 0.5}
    )
    daemon = make_daemon(cycle, config)
    with DaemonThread(daemon) as handle:
        assert send_request(daemon.socket_path, "start")["ok"]
        yield handle, cycle


HOSTILE: list[tuple[str, bytes, str]] = [
    ("1001 brackets", b"[" * 1001 + b"\n", "nested deeper than 4 levels"),
    ("deep object", b'{"a":' * 600 + b"1" + b"}" * 600 + b"\n", "nested deeper than"),
    ("brackets in a string are text", b'{"cmd": "sta[[[[[[[[[[tus"}\n', "unknown command"),
    ("NaN id", b'{"cmd": "status", "id": NaN}\n', "NaN is not a number JSON allows"),
    ("Infinity id", b'{"cmd": "status", "id": -Infinity}\n', "-Infinity is not a number"),
    ("1e999 id", b'{"cmd": "status", "id": 1e999}\n', "overflows a float"),
    ("5000-digit id", b'{"cmd": "status", "id": ' + b"9" * 5000 + b"}\n", "longer than 20 digits"),
    ("float id", b'{"cmd": "status", "id": 1.5}\n', "'id' must be a string, an integer"),
    ("long id", b'{"cmd": "status", "id": "' + b"i" * 65 + b'"}\n', "'id' longer than 64"),
    ("task_config form", b'{"cmd": "start", "task_config": {}}\n', "unknown field 'task_config'"),
    ("extra field", b'{"cmd": "stop", "category": 0}\n', "stop: unknown field 'category'"),
    ("task as path", b'{"cmd": "start", "task": "/etc/shadow"}\n', "opens no file you name"),
    ("task field", b'{"cmd": "start", "task": {"path": "/x"}}\n', "unknown field 'path'"),
    ("task NUL", b'{"cmd": "start", "task": {"yaml": "a: \\u0000"}}\n', "not text (NUL"),
    ("task deep", b'{"cmd": "start", "task": {"yaml": "' + b"[" * 100 + b'"}}\n', "deeper than"),
]


@pytest.mark.parametrize(
    ("payload", "error"), [h[1:] for h in HOSTILE], ids=[h[0] for h in HOSTILE]
)
def test_hostile_requests_get_a_clear_error_and_the_loop_runs_on(  # type: ignore[no-untyped-def]
    running, payload: bytes, error: str
) -> None:
    """Each hostile line is answered with a strict-JSON error naming the rule (never the input
    echoed back as NaN), on the same connection, which then still serves status; the loop keeps
    RUNNING and only the valid start reached the cycle."""
    handle, cycle = running
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(10.0)
        sock.connect(handle.daemon.socket_path)
        reply = exchange(sock, payload)
        assert reply["ok"] is False and error in reply["error"], reply
        assert "id" not in reply
        status = exchange(sock, b'{"cmd": "status", "id": "after"}\n')
    assert status["ok"] and status["id"] == "after" and status["state"] == "RUNNING"
    assert [name for name, _ in cycle.commands] == ["start"]


def test_a_trickling_client_is_dropped_and_stop_is_served_meanwhile(running) -> None:  # type: ignore[no-untyped-def]
    """Ten clients that each send one byte of a request and then nothing hold every connection;
    a stop from a new connection is answered at once, and each trickler gets "not complete" and
    is closed after request_timeout_s."""
    handle, cycle = running
    path = handle.daemon.socket_path
    tricklers = []
    for _ in range(10):
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(10.0)
        sock.connect(path)
        sock.sendall(b"{")
        tricklers.append(sock)
    try:
        assert send_request(path, "stop", timeout_s=10.0)["ok"]
        for sock in tricklers:
            data = b""
            while chunk := sock.recv(4096):
                data += chunk
            replies = [strict_json(line) for line in data.splitlines()]
            assert all("not complete within 0.3 s" in r["error"] for r in replies), replies
    finally:
        for sock in tricklers:
            sock.close()
    name, args = cycle.commands[-1]
    assert name == "stop" and set(args) == {"peer"}


def test_an_idle_client_is_closed(running) -> None:  # type: ignore[no-untyped-def]
    """A connection that says nothing is closed after idle_timeout_s."""
    handle, _ = running
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(10.0)
        sock.connect(handle.daemon.socket_path)
        assert sock.recv(4096) == b""  # closed by the daemon, not by our timeout


def test_pipelined_requests_past_the_burst_are_all_answered_in_order(running) -> None:  # type: ignore[no-untyped-def]
    """300 status requests in one write (far past the burst of 20): none is refused, the rest
    wait for the rate; every reply comes, in order, and a second client is served meanwhile."""
    handle, _ = running
    path = handle.daemon.socket_path
    payload = b"".join(b'{"cmd":"status","id":%d}\n' % i for i in range(300))
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(30.0)
        sock.connect(path)
        sock.sendall(payload)
        assert send_request(path, "status", timeout_s=10.0)["ok"]
        data = b""
        while data.count(b"\n") < 300:
            chunk = sock.recv(65536)
            assert chunk
            data += chunk
    ids = [strict_json(line)["id"] for line in data.splitlines()]
    assert ids == list(range(300))


def test_token_bucket_spends_its_burst_then_paces() -> None:
    """The bucket holds ``burst`` tokens, refills at ``rate`` and says when the next is due."""
    bucket = TokenBucket(rate_per_s=10.0, burst=3, tokens=3.0, stamp_ns=0)
    assert [bucket.take(0) for _ in range(4)] == [True, True, True, False]
    assert bucket.ready_ns(0) == 100_000_001
    assert not bucket.take(99_000_000) and bucket.take(100_000_001)
    assert bucket.take(10**10) and bucket.tokens == 2.0  # never more than the burst


def test_motion_groups_gate_motion_commands_but_never_stop_or_status() -> None:
    """With motion_groups set, start/reset/recover/tare need root, the daemon's user or a member
    (primary or supplementary group); status and stop are open to anyone who can connect."""
    policy = AccessPolicy(["4242"])
    outsider = Peer(pid=1, uid=54321, gid=54321, groups=(100,))
    assert "uid 54321 is in none of the motion groups (4242)" in (
        policy.refusal("start", outsider) or ""
    )
    assert policy.refusal("tare", outsider) is not None
    assert policy.refusal("stop", outsider) is None and policy.refusal("status", outsider) is None
    assert policy.refusal("start", Peer(1, 54321, 4242)) is None
    assert policy.refusal("start", Peer(1, 54321, 1, groups=(7, 4242))) is None
    assert policy.refusal("start", Peer(1, 0, 0)) is None
    assert AccessPolicy([]).refusal("start", outsider) is None
    with pytest.raises(ControlSocketError, match="no group named 'no-such-group-x'"):
        AccessPolicy(["no-such-group-x"])


def test_each_command_is_logged_with_the_senders_credentials(running) -> None:  # type: ignore[no-untyped-def]
    """The structured log names pid, uid and gid of whoever sent a command (SO_PEERCRED), and
    the cycle receives them as args.peer, which the recorder writes into the command event."""
    handle, cycle = running
    with capture_logs() as logs:
        assert send_request(handle.daemon.socket_path, "tare")["ok"]
    events = [e for e in logs if e["event"] == "control_socket.command"]
    assert events and events[-1]["cmd"] == "tare"
    assert (events[-1]["peer_pid"], events[-1]["peer_uid"], events[-1]["peer_gid"]) == (
        os.getpid(), os.getuid(), os.getgid(),
    )  # fmt: skip
    assert cycle.commands[-1] == (
        "tare", {"peer": {"peer_pid": os.getpid(), "peer_uid": os.getuid(),
                          "peer_gid": os.getgid()}},
    )  # fmt: skip


def _kill_socket_thread(daemon: Daemon) -> None:
    """Make the server's selector fail, as a bug below every request boundary would."""
    server = daemon._server
    assert server is not None

    def broken(timeout: float | None = None) -> list[Any]:
        raise RuntimeError("injected selector failure")

    server._selector.select = broken  # type: ignore[method-assign]
    server._commands.wake()  # wake the thread so that it calls select again


@pytest.mark.parametrize("policy", ["stop", "continue"])
def test_a_dead_socket_thread_stops_the_motion_and_starves_the_watchdog(
    tmp_path: Path, policy: str
) -> None:
    """When the socket thread ends, the loop sees it within a cycle: the watchdog is never fed
    again (systemd restarts the daemon, which comes up IDLE) and, with on_control_plane_loss
    'stop', the task ends in a category 2 stop; with 'continue' it keeps running."""
    cycle = FakeCycle(task_cycles=10**9)
    config = runtime_config(tmp_path, on_control_plane_loss=policy)
    notifier = RecordingNotifier(watchdog_interval_ns=20_000_000)  # fed every 10 ms
    daemon = Daemon(cycle, config, DaemonOptions(), notifier=notifier)
    with DaemonThread(daemon):
        assert send_request(daemon.socket_path, "start")["ok"]
        assert wait_for(lambda: "WATCHDOG=1" in notifier.messages, 10.0)
        _kill_socket_thread(daemon)
        assert wait_for(lambda: "STATUS=control plane lost" in notifier.messages, 10.0)
        fed = notifier.messages.count("WATCHDOG=1")
        cycles = daemon.scheduler.cycles
        assert wait_for(lambda: daemon.scheduler.cycles > cycles + 30, 10.0)
        assert notifier.messages.count("WATCHDOG=1") == fed
        with pytest.raises(ControlSocketError):
            send_request(daemon.socket_path, "status", timeout_s=1.0)
        state = cycle.state
    stops = [args for name, args in cycle.commands if name == "stop"]
    if policy == "stop":
        assert stops[:1] == [{"category": 2, "message": "control plane lost: the control "
                                                        "socket thread ended"}]  # fmt: skip
        assert state in ("STOPPING", "IDLE")
    else:
        assert stops == [] and state == "RUNNING"


def test_status_replies_are_strict_json_even_with_non_finite_fields(tmp_path: Path) -> None:
    """A NaN or an infinity in a status field (a sensor gone bad) goes out as null."""

    class NanCycle(FakeCycle):
        def snapshot(self) -> dict[str, Any]:
            return {**super().snapshot(), "force_n": [float("nan"), float("inf"), 1.0]}

    daemon = make_daemon(NanCycle(), runtime_config(tmp_path))
    with DaemonThread(daemon), ControlClient(daemon.socket_path) as client:
        assert client.request("status")["force_n"] == [None, None, 1.0]


PEER_CHILD = """
import socket, sys
for cmd in ("status", "start", "stop"):
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(30)
        sock.connect(sys.argv[1])
        sock.sendall(b'{"cmd": "%s"}\\n' % cmd.encode())
        data = b""
        while not data.endswith(b"\\n"):
            data += sock.recv(65536)
        print(data.decode().strip(), flush=True)
"""
NOBODY = 65534
SYSTEM_PYTHON = Path("/usr/bin/python3")  # readable by nobody, unlike a venv under /root


@pytest.mark.skipif(
    os.geteuid() != 0 or not SYSTEM_PYTHON.exists(),
    reason="needs root (to run a client as nobody) and /usr/bin/python3",
)
def test_motion_groups_refuse_another_users_start_but_serve_its_stop() -> None:
    """A client running as nobody:nogroup, which the socket's group lets in, gets status and
    stop, but its start is refused because it is in none of motion_groups; the loop sees only
    the stop, with nobody's uid as the sender."""
    base = Path(tempfile.mkdtemp(prefix="irb6-peer-"))
    base.chmod(0o755)  # nobody must reach the socket file
    try:
        config = runtime_config(
            None, socket_path=str(base / "ctl.sock"), control_socket={"motion_groups": ["4242"]}
        )
        cycle = FakeCycle(task_cycles=10**9)
        daemon = make_daemon(cycle, config)
        with DaemonThread(daemon):
            os.chown(daemon.socket_path, 0, NOBODY)
            child = subprocess.run(
                [str(SYSTEM_PYTHON), "-c", PEER_CHILD, daemon.socket_path],
                user=NOBODY, group=NOBODY, extra_groups=[],
                capture_output=True, text=True, timeout=60, check=False,
            )  # fmt: skip
    finally:
        shutil.rmtree(base)
    assert child.returncode == 0, child.stderr
    status, start, stop = (json.loads(line) for line in child.stdout.splitlines())
    assert status["ok"] and stop["ok"]
    assert start == {"ok": False, "error": "start refused: uid 65534 is in none of the motion "
                                           "groups (4242)"}  # fmt: skip
    assert [(name, args["peer"]["peer_uid"]) for name, args in cycle.commands] == [("stop", NOBODY)]


def _checked(validator: TaskValidator, text: TaskText) -> ValidationJob:
    job = validator.submit(text)
    assert job is not None
    assert wait_for(lambda: job.done, 60.0)
    return job


def test_the_task_checker_process_starts_with_the_first_task_text() -> None:
    """No checker process while no task text has come: a daemon that runs its configured task
    never starts one; the first text starts it and is checked."""
    validator = TaskValidator(lambda: None)
    validator.start()
    try:
        assert validator.alive and validator.workers_started == 0 and validator._worker is None
        job = _checked(validator, TaskText("ok.yaml", "force_setpoint_n: -12.0\n"))
        assert job.task is not None and job.task.force_setpoint_n == -12.0
        assert validator.workers_started == 1
    finally:
        validator.stop()


def test_the_task_checker_process_is_restarted_after_it_dies() -> None:
    """The checker parses in its own process; when it dies mid-way the job is refused with a
    clear error and the next job gets a fresh checker."""
    validator = TaskValidator(lambda: None)
    validator.start()
    try:
        good = TaskText("ok.yaml", "force_setpoint_n: -10.0\n")
        first = _checked(validator, good)
        assert first.task is not None and first.task.force_setpoint_n == -10.0
        worker = validator._worker
        assert worker is not None
        worker.kill()
        worker.wait()
        dead = _checked(validator, good)
        assert (
            dead.task is None and dead.error == "task 'ok.yaml': refused: the task checker failed"
        )
        again = _checked(validator, good)
        assert again.task is not None and validator.workers_started == 2
    finally:
        validator.stop()


def test_a_client_that_never_reads_is_bounded_and_then_closed(tmp_path: Path) -> None:
    """A client that pipelines status requests and never reads the replies: the daemon stops
    reading from it once max_reply_backlog_bytes wait unread, holds at most one request line of
    input for it, and closes it after request_timeout_s; other clients are served throughout."""
    config = runtime_config(
        tmp_path,
        control_socket={"max_reply_backlog_bytes": 4096, "request_timeout_s": 0.5,
                        "max_requests_per_s": 10000.0, "max_total_requests_per_s": 10000.0},
    )  # fmt: skip
    daemon = make_daemon(FakeCycle(), config)
    with DaemonThread(daemon):
        server = daemon._server
        assert server is not None
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # replies pile up soon
        sock.connect(daemon.socket_path)
        sender = threading.Thread(
            target=_send_until_closed, args=(sock, b'{"cmd":"status"}\n' * 200_000), daemon=True
        )
        sender.start()
        held: list[tuple[int, int]] = []

        def closed() -> bool:
            clients = list(server._clients.values())  # one C call: no iteration race
            held.extend((len(c.inbox), len(c.outbox)) for c in clients)
            return not server._clients

        assert wait_for(lambda: bool(server._clients), 10.0)
        assert send_request(daemon.socket_path, "status", timeout_s=10.0)["ok"]
        assert wait_for(closed, 30.0)
        sender.join(30.0)
        sock.close()
    line_limit = config.control_socket.max_request_bytes + 65536
    assert held and max(i for i, _ in held) <= line_limit
    assert max(o for _, o in held) <= 4096 + 8192  # the backlog plus one status reply


def _send_until_closed(sock: socket.socket, payload: bytes) -> None:
    with contextlib.suppress(OSError):  # reset by the daemon when it closes the connection
        sock.sendall(payload)
