"""`irb6-hil run` as a subprocess with a FakeCycle factory, and the status/start/... commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import structlog
from runtime_helpers import DaemonThread, make_daemon, runtime_config, wait_for

from irb6_hil.cli import main
from irb6_hil.errors import ControlSocketError
from irb6_hil.runtime.control_client import send_request
from irb6_hil.runtime.fake_cycle import FakeCycle

REPO = Path(__file__).resolve().parents[2]
BASE_CONFIG = REPO / "config" / "paper-flat.yaml"

# Runs the real CLI with irb6_hil.runtime.cycle_factory replaced by one that builds a FakeCycle,
# so the daemon's process-level behaviour (signals, exit codes, stdout/stderr) is tested before
# and independently of the real data path.
_FAKE_FACTORY_MAIN = """
import sys, types
from irb6_hil.runtime.fake_cycle import FakeCycle
factory = types.ModuleType("irb6_hil.runtime.cycle_factory")
factory.build_cycle = lambda config, path: FakeCycle(task_cycles=int(sys.argv[1]))
sys.modules[factory.__name__] = factory
from irb6_hil.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _config_file() -> Path:
    if not BASE_CONFIG.exists():
        pytest.skip(f"{BASE_CONFIG} is missing: the run command needs a complete config")
    return BASE_CONFIG


def _spawn(tmp_path: Path, task_cycles: int, *extra: str) -> tuple[subprocess.Popen[str], str]:
    sock = str(tmp_path / "ctl.sock")
    args = [
        sys.executable,
        "-c",
        _FAKE_FACTORY_MAIN,
        str(task_cycles),
        "run",
        "--config",
        str(_config_file()),
        "--set",
        f"runtime.socket_path={sock}",
        "--set",
        "runtime.realtime.mlockall=false",
        "--set",  # the instance lock of a simulated daemon is in its record directory
        f"record.directory={tmp_path / 'logs'}",
        "--set",  # the live view has its own tests (tests/record/test_live_daemon.py)
        "record.live.enabled=false",
        "--log-format",
        "json",
        *extra,
    ]
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    return proc, sock


def _status_or_none(sock: str) -> dict[str, Any] | None:
    try:
        return send_request(sock, "status", timeout_s=1.0)
    except ControlSocketError:
        return None


def _events(stderr: str) -> list[dict[str, Any]]:
    events = []
    for line in stderr.splitlines():
        if line.startswith("{"):
            events.append(json.loads(line))
    return events


def test_run_subprocess_idle_start_status_sigterm_exit_0(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The daemon comes up IDLE, `irb6-hil start` starts it, status shows RUNNING with timing,
    SIGTERM stops it under control, exit code 0, and the logs are JSON lines on stderr."""
    proc, sock = _spawn(tmp_path, 10**9)
    try:
        # the socket answers from start-up on; state is STARTING until the first cycle ran
        ready = lambda: (_status_or_none(sock) or {}).get("runtime", {}).get("ready")  # noqa: E731
        assert wait_for(ready, 20.0), proc.stderr
        status = _status_or_none(sock)
        assert status is not None and status["state"] == "IDLE"
        assert main(["start", "--socket", sock]) == 0
        assert "start: ok" in capsys.readouterr().out
        assert wait_for(lambda: (_status_or_none(sock) or {}).get("max_abs_command", 0) > 0, 5.0)
        assert main(["status", "--socket", sock]) == 0
        text = capsys.readouterr().out
        assert "state          RUNNING" in text and "latency" in text
        assert main(["status", "--socket", sock, "--json"]) == 0
        reply = json.loads(capsys.readouterr().out)
        assert reply["ok"] and reply["runtime"]["cycles"] > 0
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr[-3000:]
    events = {e["event"]: e for e in _events(stderr)}
    assert events["daemon.stopping"]["reason"] == "SIGTERM"
    assert events["daemon.stopped"]["exit_code"] == 0
    assert not Path(sock).exists()


def test_run_autostart_exit_when_done_prints_the_metrics(tmp_path: Path) -> None:
    """--autostart --exit-when-done runs the task, stops by itself, prints a metrics table."""
    proc, _ = _spawn(tmp_path, 60, "--autostart", "--exit-when-done")
    try:
        stdout, stderr = proc.communicate(timeout=120)  # liveness only: a busy host is slow
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr[-3000:]
    lines = stdout.splitlines()
    assert lines[0].split() == ["metric", "value"]
    assert any(line.split() == ["cycles", "60"] for line in lines)
    assert any(line.startswith("peak_velocity_m_per_s") for line in lines)


def test_run_rejects_a_bad_duration_and_a_bad_override(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A non-positive --duration or an invalid socket mode is a config error: exit 2."""
    config = str(_config_file())
    assert main(["run", "--config", config, "--duration", "-1"]) == 2
    assert "--duration" in capsys.readouterr().err
    code = main(["run", "--config", config, "--set", "runtime.socket_mode='0666'"])
    assert code == 2
    assert "others-writable" in capsys.readouterr().err


def test_control_commands_print_readable_answers_and_exit_codes(  # type: ignore[no-untyped-def]
    tmp_path: Path, capsys, monkeypatch
) -> None:
    """start/stop/reset/tare print one line; a refusal prints the reason and exits 1; no daemon
    exits 2 with a message."""
    task = tmp_path / "task.yaml"
    task.write_text("slide_distance_m: 0.05\n")
    # the in-process daemon's events go to stderr, as `irb6-hil run` sends them: stdout holds
    # only the CLI's answers (structlog's default would print them there)
    structlog.configure(logger_factory=structlog.PrintLoggerFactory(sys.stderr))
    cycle = FakeCycle(task_cycles=10**9)
    daemon = make_daemon(cycle, runtime_config(tmp_path))
    sock = daemon.socket_path
    with DaemonThread(daemon):
        monkeypatch.chdir(tmp_path)  # TASK is read by the CLI, relative to its cwd
        assert main(["start", "task.yaml", "--socket", sock]) == 0
        assert capsys.readouterr().out.strip() == "start: ok (state=RUNNING)"
        assert cycle.commands[-1][1]["task_name"] == task.name  # the CLI sent the text
        assert main(["reset", "--socket", sock]) == 1
        assert "refused: no latched fault to reset" in capsys.readouterr().err
        assert main(["tare", "--socket", sock]) == 0
        assert capsys.readouterr().out.strip() == "tare: ok (tared=True)"
        assert main(["stop", "--socket", sock, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["ok"] is True
        monkeypatch.setenv("IRB6_HIL_SOCKET", sock)
        assert main(["status"]) == 0  # socket from the environment
        assert "skipped slots" in capsys.readouterr().out
    assert main(["status", "--socket", str(tmp_path / "gone.sock")]) == 2
    assert "is the daemon running" in capsys.readouterr().err


def test_benchmark_smoke_run_writes_a_results_table(tmp_path: Path) -> None:
    """benchmarks/bench_runtime.py runs end to end (very short, no cyclictest) and writes its
    table; the numbers themselves are for `make bench`, not asserted here."""
    sys.path.insert(0, str(REPO))
    try:
        from benchmarks import bench_runtime
    finally:
        sys.path.remove(str(REPO))
    out = tmp_path / "results.md"
    argv = ["--no-cyclictest", "--seconds", "0.3", "--fast-seconds", "0.3", "--out", str(out)]
    assert bench_runtime.main(argv) == 0
    text = out.read_text()
    assert "per-cycle compute p50 / p99 / max" in text and "1000 Hz for" in text


def test_status_text_shows_a_nested_trip_and_subsystem_states() -> None:
    """The readable status finds the last trip at the top level or in the safety section and
    lists the states of nested subsystems."""
    from irb6_hil.commands.control import format_status

    reply = {
        "ok": True,
        "state": "FAULT",
        "phase": "approach",
        "runtime": {"cycles": 10, "rate_hz": 120.0, "latency": {}, "compute": {}},
        "safety": {"state": "FAULT", "last_trip": {"reason": "workspace", "category": 1,
                                                    "message": "z outside"}},
        "actuator": {"state": "disabled"},
    }  # fmt: skip
    text = format_status(reply)
    assert "last trip      workspace (category 1): z outside" in text
    assert "actuator       disabled" in text and "state          FAULT (approach)" in text
    assert "last trip      none" in format_status({"ok": True, "runtime": {}})


def test_status_names_both_processes_and_a_stalled_or_ended_loop() -> None:
    """The status text says which process runs the loop and which answered, and shouts when the
    control plane has seen the loop stall or end."""
    from irb6_hil.commands.control import format_status

    plane = {"pid": 12, "loop_pid": 11, "loop_alive": True, "loop_stalled": False}
    assert "processes      loop 11, control plane 12" in format_status(
        {"ok": True, "runtime": {}, "control_plane": plane}
    )
    stalled = {**plane, "loop_stalled": True, "loop_status_age_s": 2.5}
    assert "published nothing for 2.5 s" in format_status({"control_plane": stalled})
    ended = {**plane, "loop_alive": False}
    assert "THE LOOP'S PROCESS HAS ENDED" in format_status({"control_plane": ended})


def test_status_text_gives_tool_speed_in_m_s_and_motor_velocity_in_rad_s() -> None:
    """The command line names each unit: the largest motor velocity is rad/s, not m/s."""
    from irb6_hil.commands.control import format_status

    reply = {
        "ok": True,
        "runtime": {},
        "command": {"cartesian_velocity_m_per_s": [0.0, 0.06, -0.08],
                    "motor_velocity_rad_s": [0.5, -17.18, 0.0, 0.0, 0.0]},
        "max_abs_command": 17.18,
    }  # fmt: skip
    assert "command        tool 0.1 m/s, motors max |v| 17.18 rad/s" in format_status(reply)


def test_socket_benchmark_smoke_run_writes_its_windows(tmp_path: Path) -> None:
    """benchmarks/bench_socket.py runs end to end (very short, no cyclictest, its first two
    windows: quiet, then attacked from another process) and writes a row per window; the
    numbers are for `make bench`."""
    from benchmarks import bench_socket

    out = tmp_path / "results.md"
    argv = ["--seconds", "0.3", "--no-cyclictest", "--windows", "2", "--out", str(out)]
    assert bench_socket.main(argv) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("| ")]
    names = [row.split(" | ")[0].removeprefix("| ") for row in rows[1:]]
    assert names == ["quiet", "attacks"]
    attacked = rows[1 + names.index("attacks")]
    assert int(attacked.split(" | ")[-1].split(" / ")[0]) > 0  # the attacker sent requests
