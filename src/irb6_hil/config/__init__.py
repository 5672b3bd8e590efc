"""Configuration loading: YAML files into validated, frozen, typed objects.

Each package defines its own section (``control/config.py``, ``sim/config.py``, ...) on top of
:class:`Section`; ``irb6_hil.composition`` composes them into the whole configuration. This
package is the bottom layer's part: safe YAML, the base class, validation whose errors name the
key path and the file.
"""

from __future__ import annotations

from irb6_hil.config.base import Section
from irb6_hil.config.loader import apply_override, load_model, read_yaml, validate

__all__ = [
    "Section",
    "apply_override",
    "load_model",
    "read_yaml",
    "validate",
]
