"""Configuration: YAML files into validated, frozen, typed objects."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from irb6_hil.config.base import Section
from irb6_hil.config.loader import apply_override, load_model, read_yaml, validate
from irb6_hil.config.schema import Irb6Config


def load_config(
    path: Path | str, overrides: Iterable[str] = (), check_stability: bool = True
) -> Irb6Config:
    """Load and validate a configuration file, applying ``key.path=value`` overrides.

    With ``check_stability`` (the default) the eq (21) condition and the discrete closed-loop
    stability over the configured environment-stiffness range are checked too; a failure raises
    StabilityError (a ConfigError) naming the condition.
    """
    config = load_model(Irb6Config, Path(path), overrides)
    if check_stability:
        from irb6_hil.control.stability import analyse_config, require_stable

        require_stable(analyse_config(config), str(path))
    return config


__all__ = [
    "Irb6Config",
    "Section",
    "apply_override",
    "load_config",
    "load_model",
    "read_yaml",
    "validate",
]
