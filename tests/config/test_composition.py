"""The composed configuration at the top: a recorded configuration read back, and the bottom
layer's ``irb6_hil.config`` holding no composed schema."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from irb6_hil.composition import Irb6Config, load_config, logged_config
from irb6_hil.errors import ConfigError


class _Recorded:
    def __init__(self, data: dict[str, Any] | None) -> None:
        self._data = data

    def config(self) -> dict[str, Any] | None:
        return self._data


def test_logged_config_reads_back_what_was_recorded(config_dir: Path) -> None:
    """A configuration dumped as a run records it validates back to an equal Irb6Config."""
    config = load_config(config_dir / "paper-flat.yaml")
    recorded = _Recorded(json.loads(config.model_dump_json()))
    assert logged_config(recorded, "run.mcap") == config


@pytest.mark.parametrize("data", [None, {}])
def test_logged_config_refuses_a_log_without_one(data: dict[str, Any] | None) -> None:
    """A log that holds no configuration is a ConfigError naming the log."""
    with pytest.raises(ConfigError, match=r"run\.mcap: the log holds no resolved configuration"):
        logged_config(_Recorded(data), "run.mcap")


def test_logged_config_names_a_bad_key_in_the_recorded_config(config_dir: Path) -> None:
    """A recorded configuration the schema refuses is an error naming the log and the key."""
    data = json.loads(load_config(config_dir / "paper-flat.yaml").model_dump_json())
    data["runtime"]["rate_hz"] = "fast"
    with pytest.raises(ConfigError, match=r"run\.mcap \(recorded config\): runtime\.rate_hz"):
        logged_config(_Recorded(data), "run.mcap")


def test_the_bottom_layer_loads_no_section_of_the_packages_above() -> None:
    """Importing ``irb6_hil.config`` (loader, base section) loads neither the composed schema
    nor any package's section: it is the bottom layer, and Irb6Config lives in composition."""
    code = (
        "import sys, irb6_hil.config\n"
        "print(sorted(m for m in sys.modules if m.startswith('irb6_hil.')"
        " and not m.startswith(('irb6_hil.config', 'irb6_hil.errors'))))\n"
        "print(hasattr(irb6_hil.config, 'Irb6Config'))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.split("\n")[:2] == ["[]", "False"]
    assert Irb6Config.__module__ == "irb6_hil.composition.schema"
