"""A configuration problem that spans sections: where it is (a key path), why, and the value."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Problem:
    """One inconsistency: where (a key path), what is wrong, and the offending value."""

    loc: tuple[str | int, ...]
    message: str
    value: Any
