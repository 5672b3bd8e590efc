"""Fuzzing the loader: hypothesis over config and task documents against the real loading path.

Random documents (keys, types, non-finite numbers, nesting) and random mutations of the shipped
sim configuration go through YAML text, the bounded parser, validation and (when valid) the
stability analysis. The outcome is a valid config or a ConfigError, never another exception, and
every line of the error names where it is: ``source: key.path: why``, or, for a refusal of the
whole document, ``source: why``. Deterministic: the suite's hypothesis profile derandomizes, and
the example counts are bounded.
"""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from irb6_hil.composition import load_config, stability_report
from irb6_hil.composition.schema import Irb6Config
from irb6_hil.config.loader import validate
from irb6_hil.config.safe_yaml import load_yaml_text
from irb6_hil.errors import ConfigError
from irb6_hil.task.config import TaskConfig

SOURCE = "fuzz.yaml"
SIM_CONFIG = Path(__file__).resolve().parents[2] / "config" / "sim.yaml"
# A key path: plain names and indexes, odd keys quoted as Python literals; then ": why".
_PART = r"""(?:[A-Za-z0-9_-]+|'(?:[^'\\]|\\.)*'|"(?:[^"\\]|\\.)*")"""
LOCATED = re.compile(rf"^{_PART}(?:\.{_PART})*: .+$")
# Refusals of a whole document (not one key): the parser's and the loader's own messages.
WHOLE_DOCUMENT = ("refused:", "not valid YAML", "larger than", "not UTF-8", "not text",
                  "the top level must be a mapping", "value cannot be represented")  # fmt: skip

numbers = st.one_of(
    st.integers(min_value=-(10**20), max_value=10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324]),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=12))
keys = st.one_of(
    st.sampled_from(["controller", "safety", "task", "runtime", "record", "drivers", "plant",
                     "robot", "faults", "force_ceiling_n", "rate_hz", "impedance", "extends"]),
    st.text(min_size=1, max_size=10),
)  # fmt: skip
documents = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(keys, inner, max_size=5)),
    max_leaves=30,
)


def _assert_located(err: ConfigError, source: str) -> None:
    """Every line names the source and a key path, unless it refuses the whole document."""
    for line in str(err).splitlines():
        assert line.startswith(f"{source}: "), line
        rest = line[len(source) + 2 :]
        if rest.startswith(WHOLE_DOCUMENT):
            continue
        assert LOCATED.match(rest), line


def _load(data: Any, model: type[Any] = Irb6Config) -> None:
    """The loader's path from text: dump, parse (bounded), validate, then analyse if valid."""
    text = yaml.safe_dump(data, allow_unicode=True)
    try:
        parsed = load_yaml_text(text, SOURCE)
        if not isinstance(parsed, dict):
            raise ConfigError(f"{SOURCE}: the top level must be a mapping")
        config = validate(model, parsed, SOURCE)
        if isinstance(config, Irb6Config):
            stability_report(config, SOURCE)
    except ConfigError as err:
        _assert_located(err, SOURCE)


@settings(max_examples=300)
@given(documents)
def test_random_documents_give_a_config_or_a_located_config_error(data: Any) -> None:
    """Any document: a ConfigError whose lines name key paths, never another exception."""
    _load(data)


@settings(max_examples=200)
@given(documents)
def test_random_task_documents_give_a_located_config_error(data: Any) -> None:
    """The same for task documents (what `irb6-hil start TASK` reads)."""
    _load(data, TaskConfig)


@pytest.fixture(scope="module")
def sim_tree() -> dict[str, Any]:
    """The resolved sim configuration as plain data."""
    return load_config(SIM_CONFIG).model_dump(mode="json")


def _paths(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    found = [path]
    if isinstance(node, dict):
        for key, value in node.items():
            found += _paths(value, (*path, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            found += _paths(value, (*path, index))
    return found


def _set(tree: Any, path: tuple[Any, ...], value: Any) -> None:
    for part in path[:-1]:
        tree = tree[part]
    tree[path[-1]] = value


_SIM_PATHS = _paths(load_config(SIM_CONFIG, check_stability=False).model_dump(mode="json"))[1:]


@settings(max_examples=120)
@given(st.lists(st.tuples(st.sampled_from(_SIM_PATHS), documents), min_size=1, max_size=3))
def test_mutated_sim_configs_give_a_config_or_a_located_config_error(
    sim_tree: dict[str, Any], mutations: list[tuple[tuple[Any, ...], Any]]
) -> None:
    """The sim configuration with one to three values anywhere replaced by random ones (a NaN, a
    string, a list, a nested mapping...): valid, or refused with located messages; whatever is
    accepted has only finite numbers."""
    data = copy.deepcopy(sim_tree)
    for path, value in mutations:
        try:
            _set(data, path, value)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation replaced the parent: skip this one
    text = yaml.safe_dump(data, allow_unicode=True)
    try:
        config = validate(Irb6Config, load_yaml_text(text, SOURCE), SOURCE)
        stability_report(config, SOURCE)
    except ConfigError as err:
        _assert_located(err, SOURCE)
        return
    assert all(math.isfinite(v) for v in _numbers(config.model_dump(mode="json")))


def _numbers(node: Any) -> list[float]:
    if isinstance(node, dict):
        return [v for item in node.values() for v in _numbers(item)]
    if isinstance(node, list):
        return [v for item in node for v in _numbers(item)]
    if isinstance(node, float | int) and not isinstance(node, bool):
        return [float(node)]
    return []
