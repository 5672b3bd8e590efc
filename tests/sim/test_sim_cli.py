"""`irb6-hil sim`: the metrics table, --json, --plot and --set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from irb6_hil.cli import main


def test_sim_json_and_plot(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--json prints one JSON object of the metrics; --plot writes a PNG."""
    figure = tmp_path / "flat.png"
    code = main(["sim", "--config", str(config_dir / "paper-flat.yaml"), "--json", "--plot",
                 str(figure)])  # fmt: skip
    assert code == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["impact_peak_n"] > 40.0
    assert abs(metrics["slide_mean_fz_n"] + 40.0) < 0.5
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_table_and_override(config_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The text table has the paper's rows; --set changes the run (a softer table)."""
    assert main(["sim", "--config", str(config_dir / "paper-incline.yaml")]) == 0
    out = capsys.readouterr().out
    assert "impact peak |Fz|" in out and "predicted ramp error" in out
    args = ["sim", "--config", str(config_dir / "paper-flat.yaml"), "--json"]
    assert main([*args, "--set", "plant.environment.friction_mu=0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["friction_ratio"] == pytest.approx(0.5, rel=0.05)


def test_sim_bad_override_is_a_clear_error(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bad --set value exits 2 with the key path in the message."""
    args = ["sim", "--config", str(config_dir / "paper-flat.yaml"), "--set", "plant.seed=-1"]
    assert main(args) == 2
    assert "plant.seed" in capsys.readouterr().err
