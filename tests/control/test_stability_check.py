"""The stability check of a configuration as it will run (``irb6_hil.composition.stability``)
and the ``check-config`` and ``sim`` commands that use it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irb6_hil.cli import main
from irb6_hil.composition import load_config
from irb6_hil.composition.stability import analyse_config, loop_plant, plant_is_simulated
from irb6_hil.control.stability import AxisLoop
from irb6_hil.errors import StabilityError

SHIPPED = ("paper-flat.yaml", "paper-incline.yaml", "robust.yaml", "sim.yaml", "socketcan.yaml",
           "robot.yaml")  # fmt: skip
SOFT_PLANT_5E5 = "plant.environment.stiffness_n_per_m=5e5"
SCREEN_LINES = 12  # check-config's default output, the verdict included
SCREEN_COLUMNS = 100


def test_plant_stiffness_outside_the_range_is_checked(config_dir: Path) -> None:
    """paper-flat's range (1e4 .. 2e5 N/m) is stable, but a simulated surface of 5e5 N/m is
    beyond the loop's boundary: the run is refused, naming the plant key and the boundary."""
    config = load_config(config_dir / "paper-flat.yaml", [SOFT_PLANT_5E5], check_stability=False)
    report = analyse_config(config)
    assert report.range_ok and report.eq21_ok
    assert not report.plant_ok and not report.ok
    assert report.plant_mode is not None and report.plant_mode.radius > 1.0
    assert 2e5 < report.largest_stable_stiffness < 5e5
    (failure,) = report.failures()
    assert "plant.environment.stiffness_n_per_m" in failure
    with pytest.raises(StabilityError, match=r"plant\.environment\.stiffness_n_per_m"):
        load_config(config_dir / "paper-flat.yaml", [SOFT_PLANT_5E5])


def test_largest_stable_stiffness_is_the_boundary(config_dir: Path) -> None:
    """The reported largest stable kE keeps the margin and 1 % above it the loop loses it: the
    boundary of the same linearised loop, not a separate estimate."""
    config = load_config(config_dir / "paper-flat.yaml", check_stability=False)
    loop = AxisLoop(config.controller, loop_plant(config), config.runtime.rate_hz)
    margin = config.stability.min_margin
    boundary = analyse_config(config).largest_stable_stiffness
    assert loop.worst(boundary).margin >= margin
    assert loop.worst(1.01 * boundary).margin < margin


def test_slowest_mode_is_named(config_dir: Path) -> None:
    """The slowest mode of paper-flat's range sits at the soft end and is named after the parts
    of the loop that take part in it (the impedance filter with the adaptation of f), and setting
    a1 = a2 = 0 leaves a pure integrator named the adaptation of f."""
    config = load_config(config_dir / "paper-flat.yaml", check_stability=False)
    report = analyse_config(config)
    worst = report.range.worst_index()
    assert report.range.env_stiffness[worst] == pytest.approx(1e4)
    assert report.range.modes[worst].name == "impedance filter with adaptation of f"
    frozen = load_config(
        config_dir / "paper-flat.yaml",
        ["controller.adaptation.paper.a1=0", "controller.adaptation.paper.a2=0"],
        check_stability=False,
    )
    mode = AxisLoop(frozen.controller, loop_plant(frozen), 120.0).worst(1e4)
    assert mode.radius == pytest.approx(1.0, abs=1e-9)
    assert mode.name.startswith("adaptation of f")


def test_real_robot_checks_only_the_range(config_dir: Path) -> None:
    """On real drives the plant section's surface is not what the robot meets: only the range is
    checked; the simulated and bus-peer configurations check their surface too."""
    robot = load_config(config_dir / "robot.yaml", check_stability=False)
    assert not plant_is_simulated(robot)
    assert analyse_config(robot).plant_mode is None
    for name in ("sim.yaml", "socketcan.yaml", "paper-flat.yaml"):
        assert plant_is_simulated(load_config(config_dir / name, check_stability=False)), name


@pytest.mark.parametrize("name", SHIPPED)
def test_check_config_accepts_shipped_configs_on_one_screen(
    config_dir: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every shipped configuration passes check-config, whose default output fits a screen and
    names the slowest mode's margin and the largest stable kE."""
    assert main(["check-config", str(config_dir / name)]) == 0
    lines = capsys.readouterr().out.rstrip().splitlines()
    assert len(lines) <= SCREEN_LINES
    assert max(len(line) for line in lines) <= SCREEN_COLUMNS
    text = "\n".join(lines)
    assert "slowest mode" in text and "margin" in text
    assert "largest stable kE" in text
    assert lines[-1].endswith(f"{name}: ok")


def test_check_config_refuses_paper_flat_at_5e5(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """check-config exits 1 on paper-flat with a 5e5 N/m surface and says why on stderr."""
    argv = ["check-config", str(config_dir / "paper-flat.yaml"), "--set", SOFT_PLANT_5E5]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "UNSTABLE" in captured.out
    assert "FAILED" in captured.err and "plant.environment.stiffness_n_per_m" in captured.err


def test_check_config_verbose_prints_the_table(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--verbose adds the resolved configuration and one row per kE of the range."""
    config = load_config(config_dir / "paper-flat.yaml", check_stability=False)
    assert main(["check-config", "--verbose", str(config_dir / "paper-flat.yaml")]) == 0
    out = capsys.readouterr().out
    assert "controller:" in out
    grid = np.geomspace(1e4, 2e5, config.stability.points)
    rows = [line for line in out.splitlines() if line.strip().split(" ")[0] in
            {f"{k:.4g}" for k in grid}]  # fmt: skip
    assert len(rows) == config.stability.points


def test_sim_refuses_an_unstable_run(config_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """sim does not run a configuration the check calls unstable; the error names the way out."""
    argv = ["sim", "--config", str(config_dir / "paper-flat.yaml"), "--set", SOFT_PLANT_5E5]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--allow-unstable" in err and "plant.environment.stiffness_n_per_m" in err


def test_default_bounds_are_derived_from_the_stability_analysis(config_dir: Path) -> None:
    """The default kp, kd bounds keep a gain margin of at least 1.5 over the whole reference
    range (1e4 .. 1e6 N/m) with robust.yaml's impedance and the 25 ms servo, and the next 1-2-5
    step (twice them) would not: they are the analysis's numbers, not a guess. Without a bound
    (the paper) kp passes 1.8e-3 m/N 50 ms after impact, where paper-flat's loop is unstable."""
    from irb6_hil.control.config import BoundsConfig

    config = load_config(config_dir / "robust.yaml", check_stability=False)
    adaptation = config.controller.adaptation.model_copy(update={"bounds": BoundsConfig()})
    controller = config.controller.model_copy(update={"adaptation": adaptation})
    loop = AxisLoop(controller, loop_plant(config), config.runtime.rate_hz)
    grid = np.geomspace(1e4, 1e6, config.stability.points)
    scale = loop.bound_scale_limit(grid, config.stability.min_margin)
    assert 1.5 <= scale < 2 * 1.5
    flat = load_config(
        config_dir / "paper-flat.yaml",
        ["controller.adaptation.bounds.kp_max_m_per_n=2e-3"],
        check_stability=False,
    )
    reached = AxisLoop(flat.controller, loop_plant(flat), flat.runtime.rate_hz)
    # kp as the unbounded paper-flat run has it 50 ms after impact (1.8e-3 m/N): the loop on its
    # 1e5 N/m table is unstable there (docs/adaptive-bounds.md)
    assert reached.worst(flat.plant.environment.stiffness_n_per_m).radius > 1.0
