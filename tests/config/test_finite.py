"""Every number finite: a NaN or an infinity anywhere in a configuration is refused by name.

A NaN compares false with everything, so a limit written ``if value > limit: trip`` with a NaN
limit never trips, and an infinite limit is no limit. These tests put a NaN into every float of
every shipped configuration file in turn, and into every float field of the resolved schema
(defaults included), and expect each to be refused with a message naming the file and the key.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from irb6_hil.composition import load_config
from irb6_hil.config import load_model
from irb6_hil.errors import ConfigError
from irb6_hil.robot.config import RobotConfig

Path_ = tuple[str | int, ...]
EXPERIMENT_CONFIGS = [
    "paper-flat.yaml",
    "paper-incline.yaml",
    "robust.yaml",
    "sim.yaml",
    "socketcan.yaml",
    "robot.yaml",
]


def _floats(node: Any, path: Path_ = ()) -> Iterator[Path_]:
    """Key paths of every float leaf of a parsed YAML document (list items by index)."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _floats(value, (*path, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield from _floats(value, (*path, index))
    elif isinstance(node, float):
        yield path


def _with(data: Any, path: Path_, value: float) -> Any:
    """A copy of ``data`` with the leaf at ``path`` replaced."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(data, dict):
        return {k: (_with(v, rest, value) if k == head else v) for k, v in data.items()}
    return [(_with(v, rest, value) if i == head else v) for i, v in enumerate(data)]


def _dotted(path: Path_) -> str:
    return ".".join(str(part) for part in path)


@pytest.fixture(scope="module")
def config_copy(tmp_path_factory: pytest.TempPathFactory, config_dir: Path) -> Path:
    """The shipped config/ folder copied, so that a file may be replaced beside what it extends."""
    target = tmp_path_factory.mktemp("config")
    for path in config_dir.glob("*.yaml"):
        shutil.copy(path, target / path.name)
    return target


CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def _cases() -> list[tuple[str, Path_]]:
    cases = []
    for name in [*EXPERIMENT_CONFIGS, "irb6.yaml"]:
        data = yaml.safe_load((CONFIG_DIR / name).read_text())
        cases += [(name, path) for path in _floats(data)]
    return cases


CASES = _cases()


def test_the_walk_finds_the_floats() -> None:
    """The walk is not vacuous: every shipped file contributes floats (about 400 in all)."""
    files = {name for name, _ in CASES}
    assert files == {*EXPERIMENT_CONFIGS, "irb6.yaml"}
    assert len(CASES) > 150


@pytest.mark.parametrize(("name", "path"), CASES, ids=[f"{n}:{_dotted(p)}" for n, p in CASES])
def test_a_nan_in_any_float_of_a_shipped_config_is_refused(
    config_copy: Path, config_dir: Path, name: str, path: Path_
) -> None:
    """Each float of each shipped file, replaced by .nan, makes the file invalid; the message
    names the file and the key path and says the number is not finite."""
    original = yaml.safe_load((config_dir / name).read_text())
    case = config_copy / f"nan-{name}"
    case.write_text(yaml.safe_dump(_with(original, path, math.nan), sort_keys=False))
    with pytest.raises(ConfigError) as info:
        if name == "irb6.yaml":  # the robot description, a RobotConfig document
            load_model(RobotConfig, case)
        else:
            load_config(case)
    message = str(info.value)
    assert str(case) in message
    assert f"{_dotted(path)}: not a finite number, got nan" in message


def _schema_floats(node: Any, path: Path_ = ()) -> Iterator[tuple[Path_, Any]]:
    """(key path, value) of every float field of a resolved config; a list counts once, by its
    first float item, since ``--set`` replaces whole lists."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _schema_floats(value, (*path, key))
    elif isinstance(node, list):
        if any(isinstance(v, float) for v in node):
            yield path, node
    elif isinstance(node, float):
        yield path, node


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_every_float_field_of_the_schema_refuses_non_finite(config_dir: Path, value: str) -> None:
    """Every float field of the resolved sim config (the defaults included), set to NaN or to an
    infinity with --set, is refused with its key path and 'not a finite number'."""
    resolved = load_config(config_dir / "sim.yaml").model_dump(mode="json")
    fields = [(p, v) for p, v in _schema_floats(resolved) if p[0] != "faults"]
    assert len(fields) > 100
    for path, current in fields:
        if isinstance(current, list):
            items = [value if isinstance(v, float) and i == _first_float(current) else repr(v)
                     for i, v in enumerate(current)]  # fmt: skip
            assignment = f"{_dotted(path)}=[{', '.join(items)}]"
            where = f"{_dotted(path)}.{_first_float(current)}"
        else:
            assignment, where = f"{_dotted(path)}={value}", _dotted(path)
        with pytest.raises(ConfigError) as info:
            load_config(config_dir / "sim.yaml", [assignment])
        assert f"{where}: not a finite number" in str(info.value), assignment


def _first_float(items: list[Any]) -> int:
    return next(i for i, v in enumerate(items) if isinstance(v, float))


@pytest.mark.parametrize(
    ("assignment", "where"),
    [
        ("safety.force_ceiling_n=[.nan, 80.0, 150.0]", "safety.force_ceiling_n.0"),
        ("safety.force_rate_limit_n_per_s=.inf", "safety.force_rate_limit_n_per_s"),
        ("safety.workspace_measured.max_m=[.inf, 0.3, 1.1]", "safety.workspace_measured.max_m.0"),
        ("safety.workspace_commanded.min_m=[0.5, -.inf, 0.6]",
         "safety.workspace_commanded.min_m.1"),
        ("controller.impedance.stiffness_n_per_m=[.nan, 1.0e4, 1.0e4]",
         "controller.impedance.stiffness_n_per_m.0"),
        ("task.start_position_m=[.nan, -0.15, 0.72]", "task.start_position_m.0"),
        ("controller.adaptation.paper.a1=.inf", "controller.adaptation.paper.a1"),
        ("runtime.rate_hz=.nan", "runtime.rate_hz"),
    ],
)  # fmt: skip
def test_the_issue_rows_say_not_a_finite_number(
    config_dir: Path, assignment: str, where: str
) -> None:
    """The inputs of the issue (NaN ceiling, infinite rate limit and workspace, NaN stiffness and
    start, infinite a1, NaN rate) are refused as not finite, never by a range message that a NaN
    happens to fail (``rate_hz: .nan`` is not 'less than or equal to 10000')."""
    with pytest.raises(ConfigError) as info:
        load_config(config_dir / "sim.yaml", [assignment])
    message = str(info.value)
    assert f"{where}: not a finite number" in message
    assert "less than or equal" not in message
    assert "config/sim.yaml" in message
