"""The robot description: the documented file equals the defaults, bad descriptions are refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irb6_hil.config import read_yaml, validate
from irb6_hil.errors import ConfigError
from irb6_hil.robot import Kinematics, RobotConfig

IRB6_YAML = Path(__file__).resolve().parents[2] / "config" / "irb6.yaml"


def test_irb6_yaml_equals_the_defaults() -> None:
    """config/irb6.yaml validates to exactly RobotConfig(): the file documents the defaults."""
    loaded = validate(RobotConfig, read_yaml(IRB6_YAML), str(IRB6_YAML))
    assert loaded == RobotConfig()


def test_every_number_in_irb6_yaml_has_a_source_tag() -> None:
    """Each line of the description that sets a number carries [S], [H] or [E] in its comment.

    Exempt: the rows of the wrist coupling matrix (tagged on their key) and the held orientation
    (a task choice, not a fact about the robot).
    """
    exempt = ("- [", "hand_pitch_deg:", "roll_deg:")
    untagged = []
    for line in IRB6_YAML.read_text(encoding="utf-8").splitlines():
        body, _, comment = line.partition("#")
        value = body.partition(":")[2]
        if not any(ch.isdigit() for ch in value) or body.strip().startswith(exempt):
            continue
        if not any(tag in comment for tag in ("[S]", "[H]", "[E]")):
            untagged.append(line)
    assert untagged == []


def test_unknown_key_is_refused_with_its_path() -> None:
    """A misspelt key is an error that names the key path and the source."""
    with pytest.raises(ConfigError, match=r"robot.yaml: geometry.lower_arm: unknown key"):
        validate(RobotConfig, {"geometry": {"lower_arm": 0.69}}, "robot.yaml")


def test_screw_through_dead_centre_is_refused() -> None:
    """A screw offset that puts psi at 0 or 180 deg inside the joint range is refused."""
    with pytest.raises(ConfigError, match="dead centre"):
        validate(RobotConfig, {"screw_axis2": {"psi_offset_deg": 150.0}}, "robot.yaml")


def test_singular_wrist_coupling_is_refused() -> None:
    """A wrist coupling matrix that cannot be inverted is refused."""
    data = {"motors": {"wrist_coupling": [[1.0, 1.0], [1.0, 1.0]]}}
    with pytest.raises(ConfigError, match="wrist_coupling is singular"):
        validate(RobotConfig, data, "robot.yaml")


def test_alternative_lower_arm_length() -> None:
    """The third source's 0.690 m lower arm is one key away and moves the reference pose up."""
    robot = validate(RobotConfig, {"geometry": {"lower_arm_m": 0.690}}, "robot.yaml")
    kin = Kinematics(robot)
    q = np.radians(robot.reference_pose_deg)
    np.testing.assert_allclose(kin.point(q, kin.d5_flange), [0.670, 0.0, 1.295], atol=1e-12)


def test_root_config_has_the_robot_section() -> None:
    """The root configuration carries the IRb 6 by default and accepts robot overrides."""
    from irb6_hil.composition.schema import Irb6Config

    field = Irb6Config.model_fields["robot"]
    assert field.default == RobotConfig()
