"""The issue's hostile configuration inputs through `check-config` and `run`: each refused with
one message naming the file and the key, exit 1 (check-config) or 2 (run), never a traceback.

In-process through the CLI's main(): an exception escaping a handler fails the test, so "no
traceback" is checked by the test passing at all, and stderr is checked for the message.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from irb6_hil.cli import main

ALIAS_BOMB = "\n".join(
    ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    + [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
)


def _file(tmp_path: Path, config_dir: Path, text: str | bytes, extends: bool = True) -> Path:
    path = tmp_path / "hostile.yaml"
    if isinstance(text, bytes):
        path.write_bytes(text)
        return path
    head = f"extends: {config_dir / 'sim.yaml'}\n" if extends else ""
    path.write_text(head + text)
    return path


# (config text, the key path or phrase the message must name)
CASES = {
    "nan-ceiling": (
        "safety:\n  force_ceiling_n: [.nan, 80.0, 150.0]\n", "safety.force_ceiling_n.0"
    ),
    "inf-rate-limit": ("safety:\n  force_rate_limit_n_per_s: .inf\n", "force_rate_limit_n_per_s"),
    "inf-workspace": (
        "safety:\n  workspace_measured:\n"
        "    {min_m: [-.inf, -.inf, -.inf], max_m: [.inf, .inf, .inf]}\n",
        "safety.workspace_measured.min_m.0",
    ),
    "nan-stiffness": (
        "controller:\n  impedance:\n    stiffness_n_per_m: [.nan, 1.0e4, 1.0e4]\n",
        "controller.impedance.stiffness_n_per_m.0",
    ),
    "nan-task-start": (
        "task:\n  start_position_m: [.nan, -0.15, 0.72]\n", "task.start_position_m.0"
    ),
    "force-minus-1e6": ("task:\n  force_setpoint_n: -1.0e6\n", "task.force_setpoint_n"),
    "10-km-slide": ("task:\n  slide_distance_m: 1.0e4\n", "task.slide_distance_m"),
    "10-km-approach": ("task:\n  approach_max_distance_m: 1.0e4\n", "task.approach_max_distance_m"),
    "start-outside-workspace": (
        "task:\n  start_position_m: [1.5, 0.0, 0.72]\n", "task.start_position_m"
    ),
    "workspace-beyond-reach": (
        "safety:\n  workspace_measured: {min_m: [-5.0, -5.0, -5.0], max_m: [5.0, 5.0, 5.0]}\n",
        "safety.workspace_measured",
    ),
    "ceiling-above-full-scale": (
        "safety:\n  force_ceiling_n: [80.0, 80.0, 400.0]\n", "safety.force_ceiling_n.2"
    ),
    "a1-inf": ("controller:\n  adaptation:\n    paper:\n      a1: .inf\n",
               "controller.adaptation.paper.a1"),
    "a1-huge": ("controller:\n  adaptation:\n    paper:\n      a1: 1.0e300\n",
                "controller.adaptation.paper.a1"),
    "nan-rate": ("runtime:\n  rate_hz: .nan\n", "runtime.rate_hz: not a finite number"),
    "fault-axis-6": ("faults:\n  - {at_s: 1.0, kind: encoder_glitch, target: 6, value: 100}\n",
                     "faults.0.target"),
    "deep-nesting": ("a: " + "[" * 200 + "]" * 200 + "\n", "nested deeper than"),
    "alias-bomb": (ALIAS_BOMB + "\n", "alias"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(CASES))
def test_check_config_refuses_with_one_message(
    tmp_path: Path, config_dir: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """check-config exits 1 and names the file and the key (or what was refused)."""
    text, where = CASES[name]
    path = _file(tmp_path, config_dir, text)
    assert main(["check-config", str(path)]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and where in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("name", ["nan-ceiling", "a1-inf", "deep-nesting", "fault-axis-6"])
def test_run_refuses_with_one_message(
    tmp_path: Path, config_dir: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """run exits 2 before opening anything, with the same message."""
    text, where = CASES[name]
    path = _file(tmp_path, config_dir, text)
    assert main(["run", "--config", str(path), "--set", f"record.directory={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and where in err, err
    assert not list(tmp_path.glob("2*"))  # no run directory: nothing was opened


@pytest.mark.parametrize(
    ("content", "where"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "not UTF-8 text"),
        (b"controller: {}\n\x00\x00", "not text (NUL"),
        (b"\xff\xfe\xfd", "not UTF-8 text"),
    ],
)
def test_a_binary_file_is_refused(
    tmp_path: Path, config_dir: Path, content: bytes, where: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A binary file is one message naming it, not a UnicodeDecodeError traceback."""
    path = _file(tmp_path, config_dir, content)
    assert main(["check-config", str(path)]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and where in err


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("1:encoder_glitch:6=100", "motor axis 6 does not exist; the robot has 5 motor axes"),
        ("1:drive_fault:99", "motor axis 99 does not exist; the robot has 5 motor axes"),
        ("1:drive_fault:²", "target must be a motor axis number >= 1, got '²'"),
        ("²:drive_fault:1", "AT '²' is not a number"),
        ("1:force_noise_burst:z=３", "VALUE '３' is not a number"),
        ("1:drive_fault:0", "target must be a motor axis number >= 1, got 0"),
    ],
)
def test_fault_specs_are_checked_against_the_robot(
    tmp_path: Path, config_dir: Path, spec: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """--fault targets outside the robot's 5 motor axes, or written with non-ASCII digits, are
    refused when parsed (exit 2, the spec named), rather than crashing the loop thread at the
    fault's time (an IndexError in the simulated drive) or printing a traceback (int('²'))."""
    code = main(["run", "--config", str(config_dir / "sim.yaml"), "--fault", spec,
                 "--set", f"record.directory={tmp_path}"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"fault spec {spec!r}" in err and message in err, err


def test_a_task_alone_is_checked_against_a_safety_section(config_dir: Path) -> None:
    """task_problems (for a task given at run time) names each key of the task that does not fit
    the daemon's safety section, and nothing for the shipped task."""
    from irb6_hil.composition import load_config
    from irb6_hil.config.loader import validate
    from irb6_hil.safety.task_fit import task_problems
    from irb6_hil.task.config import TaskConfig

    config = load_config(config_dir / "sim.yaml")
    assert task_problems(config.task, config.safety) == []
    far = validate(TaskConfig, {"start_position_m": [0.75, 0.25, 0.72],
                                "force_setpoint_n": -200.0}, "task.yaml")  # fmt: skip
    locations = [p.loc for p in task_problems(far, config.safety)]
    assert locations == [("task", "force_setpoint_n"), ("task", "slide_distance_m")]
