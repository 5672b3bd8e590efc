"""The base every configuration section derives from: frozen, strict, no unknown keys."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    """A frozen, strictly typed configuration section that refuses unknown keys.

    Strictness means a YAML string is never silently turned into a number; the loader validates in
    JSON mode, so YAML lists become tuples where a field is typed as a tuple.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
