"""Configuration: YAML files into validated, frozen, typed objects."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from irb6_hil.config.base import Section
from irb6_hil.config.loader import apply_override, load_model, read_yaml, validate
from irb6_hil.config.schema import Irb6Config


def load_config(path: Path | str, overrides: Iterable[str] = ()) -> Irb6Config:
    """Load and validate a configuration file, applying ``key.path=value`` overrides."""
    return load_model(Irb6Config, Path(path), overrides)


__all__ = [
    "Irb6Config",
    "Section",
    "apply_override",
    "load_config",
    "load_model",
    "read_yaml",
    "validate",
]
