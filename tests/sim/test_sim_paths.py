"""`irb6-hil sim` runs the daemon's data path by default; its fast path is pinned to it.

The daemon's path (estimator, controller, safety pipeline, supervisor over the simulated drivers
on a simulated clock) is what `irb6-hil run` does, so `sim --json` lists the trips the daemon
hits; the fast path (the controller straight on the Cartesian plant, no safety) stays for sweeps
only as long as it agrees with the daemon's path on the paper tasks.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from irb6_hil.cli import main
from irb6_hil.composition import load_config
from irb6_hil.runtime.offline_sim import simulated_backends

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runtime"))
from daemon_process import START_TIMEOUT_S, events, finish, run_command, spawn

# The paper's tolerances for the two paths: impact peak within 5 %, sliding mean within 0.05 N.
PEAK_REL = 0.05
SLIDE_MEAN_ABS_N = 0.05
# Below paper-flat's impact peak (about 56-58 N at kE 1e5 N/m), above the -40 N setpoint.
LOW_CEILING = "safety.force_ceiling_n=[80,80,45]"


def _sim(
    capsys: pytest.CaptureFixture[str], config: Path, *extra: str
) -> tuple[int, dict[str, Any]]:
    capsys.readouterr()
    code = main(["sim", "--config", str(config), "--json", *extra])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("name", ["paper-flat.yaml", "paper-incline.yaml"])
def test_the_fast_path_agrees_with_the_daemon_path_on_the_paper_tasks(
    config_dir: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    """On each paper task the default path is the daemon's, it runs clean (no trips, exit 0),
    and the fast path's impact peak is within 5 % of it and its sliding mean Fz within 0.05 N;
    the fast path says which it is and that it checked no trips (null)."""
    code, daemon = _sim(capsys, config_dir / name)
    assert code == 0 and daemon["path"] == "daemon" and daemon["trips"] == [], daemon
    code, fast = _sim(capsys, config_dir / name, "--path", "fast")
    assert code == 0 and fast["path"] == "fast" and fast["trips"] is None
    assert fast["impact_peak_n"] == pytest.approx(daemon["impact_peak_n"], rel=PEAK_REL)
    assert fast["slide_mean_fz_n"] == pytest.approx(daemon["slide_mean_fz_n"], abs=SLIDE_MEAN_ABS_N)
    assert daemon["slide_mean_fz_n"] == pytest.approx(-40.0 if name == "paper-flat.yaml" else -53.8,
                                                      abs=0.5)  # fmt: skip


def test_sim_lists_the_trip_the_daemon_hits(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A force ceiling of 45 N on z, below the impact peak: `sim --json` exits 1 and lists one
    trip, force_ceiling (category 0, IEC 60204-1: power removed) at impact, the same reason,
    category and impact (within 0.1 s: the real loop's periods jitter) as the daemon itself,
    run as a subprocess with --autostart --exit-when-done on the same configuration. The fast
    path, which has no safety layer, reports the run as clean: why it is not the default."""
    config = config_dir / "sim.yaml"
    code, simulated = _sim(capsys, config, "--set", LOW_CEILING)
    assert code == 1, simulated
    (trip,) = simulated["trips"]
    assert trip["reason"] == "force_ceiling" and trip["category"] == 0, trip
    assert "exceeds 45.0 N" in trip["message"]
    assert trip["time_s"] == pytest.approx(simulated["impact_time_s"], abs=0.1)
    code, fast = _sim(capsys, config, "--set", LOW_CEILING, "--path", "fast")
    assert code == 0 and fast["impact_peak_n"] > 45.0 and fast["trips"] is None

    sock = tmp_path / "ctl.sock"
    command = run_command(tmp_path, sock, "--autostart", "--exit-when-done",
                          "--set", "record.live.enabled=false", "--set", LOW_CEILING)  # fmt: skip
    exit_code, _, stderr = finish(spawn(command, tmp_path), START_TIMEOUT_S)
    assert exit_code == 1, stderr[-3000:]
    safety = [e for e in events(stderr) if e["event"].startswith("safety.")]
    tripped = [e for e in safety if e["event"] == "safety.trip"]
    assert [(e["reason"], e["category"]) for e in tripped] == [("force_ceiling", 0)], safety
    # At the same impact: the real loop's periods jitter on this shared host (an overrun
    # stretches one, and the deadline policy holds a command), which moves the contact by a few
    # cycles; 12 cycles are 0.1 s, well inside the 0.4 s from contact to settling.
    assert abs(tripped[0]["cycle"] - trip["cycle"]) <= 12, (tripped[0], trip)


def test_a_recorded_sim_run_replays_bit_for_bit(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`sim --record` on the daemon's path writes the daemon's own log (inputs, commands, the
    start and the task's stop), so `replay` gives every motor command bit for bit: sim, the
    offline stepper and replay run one cycle."""
    code, _ = _sim(capsys, config_dir / "paper-flat.yaml", "--record", str(tmp_path / "logs"))
    assert code == 0
    (run_dir,) = [p for p in (tmp_path / "logs").iterdir() if p.is_dir()]
    capsys.readouterr()
    assert main(["replay", str(run_dir), "--json", "--out", str(tmp_path / "replay")]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["exact"] and report["cycles"] > 900, report


def test_sim_never_opens_a_robots_drivers(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """config/robot.yaml names the real JR3 and CAN drives: `sim` runs the daemon's path on
    sim-daq in their place and says so, so a simulation on the robot PC cannot move the robot.
    Backends that stay in the process (sim-daq, jr3-mock, CAN on the virtual bus with the
    in-process peer) are kept; CAN on a real interface, or without the in-process peer, is not."""
    capsys.readouterr()
    assert main(["sim", "--config", str(config_dir / "robot.yaml"), "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["path"] == "daemon" and result["trips"] == [], result
    assert "sim runs on sim-daq in place of the configured drivers (jr3, can)" in captured.err
    sim = load_config(config_dir / "sim.yaml", check_stability=False)
    assert simulated_backends(sim)
    assert not simulated_backends(load_config(config_dir / "robot.yaml", check_stability=False))
    can = ["drivers.force_sensor=can", "drivers.actuator=can", "drivers.can.interface=virtual"]
    peer = "drivers.can.in_process_peer"
    sim_yaml = config_dir / "sim.yaml"
    in_process = load_config(sim_yaml, [*can, f"{peer}=true"], check_stability=False)
    assert simulated_backends(in_process)
    external_peer = load_config(sim_yaml, [*can, f"{peer}=false"], check_stability=False)
    assert not simulated_backends(external_peer)
