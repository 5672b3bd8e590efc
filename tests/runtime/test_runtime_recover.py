"""`recover` end to end: `irb6-hil run` on the simulator as a subprocess, a surface step injected
mid-slide, the operator's reset refused, `irb6-hil recover --json`, then reset and start."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from runtime_helpers import daemon_ready, daemon_status, wait_for

from irb6_hil.runtime.control_client import ControlClient

REPO = Path(__file__).resolve().parents[2]
SIM_CONFIG = REPO / "config" / "sim.yaml"


def _cli(*args: str) -> tuple[int, dict[str, Any]]:
    done = subprocess.run(
        [sys.executable, "-m", "irb6_hil.cli", *args, "--json"],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    return done.returncode, json.loads(done.stdout)


def test_recover_over_the_control_socket_after_a_surface_step(tmp_path: Path) -> None:
    """The surface rises 5 mm while the tool slides: FAULT (force_ceiling); reset is refused with
    the persisting force; `irb6-hil recover --json` is accepted (RECOVERING, +z); the daemon ends
    the recovery in FAULT on its own, reset is accepted, start begins with the move back to the
    start position, and the daemon exits 0 on SIGTERM."""
    sock = str(tmp_path / "ctl.sock")
    command = [
        sys.executable, "-m", "irb6_hil.cli", "run", "--config", str(SIM_CONFIG),
        "--set", f"runtime.socket_path={sock}", "--set", "runtime.realtime.mlockall=false",
        "--set", f"record.directory={tmp_path / 'logs'}", "--fault", "4.5:surface_step=0.005",
        "--set", "record.live.enabled=false",
        "--log-format", "json",
        # A stall of this shared host must not trip deadline_miss in the middle of the sequence
        # (seen once under load); the deadline trips have their own tests in the fault matrix.
        "--set", "safety.deadline_miss_trip_count=120",
        "--set", "safety.deadline_skipped_trip_slots=1200",
    ]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    proc = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert wait_for(lambda: daemon_ready(sock) or proc.poll() is not None, 60.0)
        assert proc.poll() is None
        with ControlClient(sock) as client:
            assert client.request("start")["ok"]
            assert wait_for(lambda: daemon_status(client)["state"] == "FAULT", 20.0)
            assert daemon_status(client)["safety"]["last_trip"]["reason"] == "force_ceiling"
            refused = client.request("reset")
            assert not refused["ok"] and "force_ceiling persists" in refused["error"]
            code, reply = _cli("recover", "--socket", sock)
            assert code == 0 and reply["ok"], reply
            assert reply["state"] == "RECOVERING" and reply["direction"] == "+z"
            assert wait_for(lambda: daemon_status(client)["state"] == "FAULT", 10.0)
            recoveries = daemon_status(client)["safety"]["recoveries"]
            assert recoveries["relieved"] == 1, recoveries
            code, reply = _cli("recover", "--socket", sock)
            assert code == 1 and "below the ceiling again" in reply["error"]
            assert client.request("reset")["ok"]
            started = client.request("start")
            assert started["ok"] and started["phase"] == "move", started
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr[-3000:]
