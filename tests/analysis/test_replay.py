"""`irb6-hil replay`: the logged inputs through the controller again, bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tests.offline import open_offline_cycle

from irb6_hil.analysis.loader import load_log
from irb6_hil.analysis.replay import logged_commands, replay
from irb6_hil.cli import main
from irb6_hil.composition import Irb6Config, load_config, logged_config
from irb6_hil.errors import ConfigError, DriverError, Irb6Error
from irb6_hil.record.mcap_read import LogFormatError
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.offline import OfflineStepper


def _record_run(
    config_dir: Path, directory: Path, faults: tuple[str, ...] = (), extra: tuple[str, ...] = ()
) -> Path:
    """A paper flat run through the data path, with a stop and a restart in the middle."""
    cycle, stepper = open_offline_cycle(
        config_dir / "paper-flat.yaml", [f"record.directory={directory}", *extra], faults
    )
    try:
        stepper.step()
        cycle.command("start", {})
        stepper.run_until(lambda: False, 200)
        cycle.command("stop", {})
        stepper.run_until(cycle.is_stopped, 200)
        stepper.run_until(lambda: False, 20)
        if cycle.state == "IDLE":
            cycle.command("start", {})
        return _run_to_the_end(cycle, stepper)
    finally:
        cycle.close()


def _logged(run_dir: Path) -> Irb6Config:
    """The configuration the run in ``run_dir`` recorded."""
    return logged_config(load_log([run_dir]), str(run_dir))


def _run_to_the_end(cycle: DataPathCycle, stepper: OfflineStepper) -> Path:
    """Step until the task is done and the cycle stopped; the run's log directory."""
    stepper.run_until(lambda: cycle.task_done() and cycle.is_stopped(), 3000)
    assert cycle.recorder is not None
    return cycle.recorder.run_dir


def test_replay_with_logged_config_is_bit_exact(config_dir: Path, tmp_path: Path) -> None:
    """Every cycle's motor command from the replay equals the logged one (CRC-32 digest); a log
    loaded once serves the replay, which reports its progress up to the last cycle."""
    run_dir = _record_run(config_dir, tmp_path / "run")
    progress: list[tuple[int, int]] = []
    run = load_log([run_dir])
    result = replay(
        [run_dir],
        logged_config(run, str(run_dir)),
        out_dir=tmp_path / "replay",
        run=run,
        on_progress=lambda done, total: progress.append((done, total)),
    )
    assert result.cycles > 1000
    assert result.exact, result.first_mismatch
    assert result.snapshot["task_done"]
    assert progress[0] == (1000, result.cycles) and progress[-1] == (result.cycles, result.cycles)


def test_replay_with_injected_faults_is_bit_exact(config_dir: Path, tmp_path: Path) -> None:
    """A run with a noise burst and a sensor dropout replays exactly too (inputs are logged)."""
    run_dir = _record_run(
        config_dir, tmp_path / "run", ("4+0.3:force_noise_burst:z=1", "5:drop_sensor_sample=1")
    )
    result = replay([run_dir], _logged(run_dir), out_dir=tmp_path / "replay")
    assert result.exact, result.first_mismatch


def test_replay_with_other_config_writes_a_new_log(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another config gives other commands from the same inputs, a new log, metrics side by side."""
    run_dir = _record_run(config_dir, tmp_path / "run")
    capsys.readouterr()  # the recording run's own log lines
    code = main(
        [
            "replay", str(run_dir), "--config", str(config_dir / "paper-flat.yaml"),
            "--set", "controller.adaptation.paper.a1=5.0e-5", "--out", str(tmp_path / "other"),
            "--json",
        ]
    )  # fmt: skip
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert not report["exact"]
    assert report["matching_cycles"] < report["cycles"]
    assert Path(report["replay_log"]).is_dir()
    assert set(report["original"]) == set(report["replayed"])
    # the replayed run ran the task: the same inputs give the same impact, other forces after it
    assert report["replayed"]["impact_time_s"] == report["original"]["impact_time_s"]
    assert report["replayed"]["slide_mean_fz_n"] is not None


def test_replay_refuses_a_file_that_is_no_mcap(config_dir: Path, tmp_path: Path) -> None:
    """A file that is no irb6-hil log is a clear error naming the file, not a crash."""
    bogus = tmp_path / "x.mcap"
    bogus.write_bytes(b"not an mcap file")
    with pytest.raises(LogFormatError, match=f"{bogus}: not an MCAP file"):
        replay([bogus], load_config(config_dir / "paper-flat.yaml", check_stability=False))


def test_replay_refuses_a_sim_trace(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A `sim --path fast --record` trace has no data-path inputs and no commands: replaying it
    would run an idle cycle and report its zero commands as matching. It is refused, naming
    the log."""
    assert main(["sim", "--config", str(config_dir / "paper-flat.yaml"), "--path", "fast",
                 "--record", str(tmp_path)]) == 0  # fmt: skip
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    capsys.readouterr()
    with pytest.raises(ConfigError, match=f"{run_dir}: this log was written by `irb6-hil sim"):
        replay([run_dir], _logged(run_dir), out_dir=tmp_path / "replay")
    assert main(["replay", str(run_dir), "--out", str(tmp_path / "replay")]) == 2
    assert "cannot be replayed" in capsys.readouterr().err


@pytest.mark.parametrize("path", ["daemon", "fast"])
@pytest.mark.parametrize("name", ["paper-flat.yaml", "paper-incline.yaml"])
def test_analyze_reports_what_sim_printed(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, path: str
) -> None:
    """`analyze` on the log of a paper run (`sim --record`, either path) reports the numbers
    `sim` printed. What only the simulator knows is absent from the log's report (the true force
    behind the sensor, the predictions); the time at the bounds, which `analyze` derives from the
    logged values, agrees with the controller's own flags within a few cycles of logged rounding.
    The daemon's log also holds the stop ramp after the task, which sim's task cycles leave out."""
    assert main(["sim", "--config", str(config_dir / name), "--json", "--path", path,
                 "--record", str(tmp_path)]) == 0  # fmt: skip
    printed = json.loads(capsys.readouterr().out)
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert main(["analyze", "--json", str(run_dir)]) == 0
    analyzed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert analyzed["impact_peak_true_n"] is None
    for key, value in printed.items():
        if key in ("predicted_ramp_error_n", "f_bound_slide_limit_m", "impact_peak_true_n",
                   "path", "trips"):  # fmt: skip
            continue
        if key.endswith("_at_bound_s"):
            assert analyzed[key] == pytest.approx(value, abs=0.2), key
        elif key == "cycles" and path == "daemon":
            assert analyzed[key] > value, key
        else:
            assert analyzed[key] == pytest.approx(value, abs=1e-6), key


def test_replay_applies_a_refused_start_as_it_happened(
    config_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A start refused because the drives would not enable still stopped the supervisor
    (category 0); the log says so, and replay refuses the same start at the same cycle, so the
    run after it, a second start to the task's end, replays bit for bit."""
    cycle, stepper = open_offline_cycle(
        config_dir / "paper-flat.yaml", [f"record.directory={tmp_path / 'run'}"]
    )
    try:
        stepper.step()
        assert cycle.drivers is not None
        actuator = cycle.drivers.actuator

        def refuse_to_enable() -> None:
            raise DriverError("drive 2 reports undervoltage")

        monkeypatch.setattr(actuator, "_enable", refuse_to_enable)
        with pytest.raises(Irb6Error, match="undervoltage"):
            cycle.command("start", {})
        monkeypatch.undo()
        stepper.run_until(cycle.is_stopped, 200)
        stepper.run_until(lambda: False, 20)
        if cycle.state != "IDLE":
            cycle.command("reset", {})
            stepper.run_until(lambda: False, 5)
        cycle.command("start", {})
        run_dir = _run_to_the_end(cycle, stepper)
    finally:
        cycle.close()
    refused = [c for c in logged_commands(load_log([run_dir])) if c.refused]
    assert [(c.name, "undervoltage" in c.refused) for c in refused] == [("start", True)]
    result = replay([run_dir], _logged(run_dir), out_dir=tmp_path / "replay")
    assert result.exact, result.first_mismatch
    assert result.snapshot["task_done"]
