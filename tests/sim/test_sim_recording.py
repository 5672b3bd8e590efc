"""`irb6-hil sim --record`: the log carries the arm pose that holds the simulated tool."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irb6_hil.analysis.loader import load_log
from irb6_hil.cli import main
from irb6_hil.composition import load_config
from irb6_hil.record.signals import CARTESIAN, JOINTS, MOTORS
from irb6_hil.robot.kinematics import Kinematics
from irb6_hil.robot.motors import MotorMap


def test_sim_log_joint_angles_and_encoders_put_the_tool_where_it_was(
    config_dir: Path, tmp_path: Path
) -> None:
    """Forward kinematics of the logged joint angles gives the logged tool position (to the 1 urad
    and 1 um of the log), and the encoder counts give the same joints to within one count."""
    assert main(["sim", "--config", str(config_dir / "paper-flat.yaml"), "--record",
                 str(tmp_path)]) == 0  # fmt: skip
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    run = load_log(run_dir)
    robot = load_config(config_dir / "paper-flat.yaml").robot
    joints = run.channels[JOINTS]["position"]
    tool = run.channels[CARTESIAN]["position"]
    assert joints.shape == (tool.shape[0], 5) and np.isfinite(joints).all()
    assert np.ptp(joints[:, 0]) > 0.01  # the slide turns axis 1: not a constant pose
    reached = Kinematics(robot).task_coordinates(joints)[:, :3]
    np.testing.assert_allclose(reached, tool, rtol=0, atol=2e-6)
    from_counts = MotorMap(robot).motors_to_joints(run.channels[MOTORS]["position"])
    np.testing.assert_allclose(from_counts, joints, rtol=0, atol=3e-5)  # a count: 13-26 urad
