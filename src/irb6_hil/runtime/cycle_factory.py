"""Build the daemon's data-path cycle from a configuration (what ``irb6-hil run`` calls)."""

from __future__ import annotations

from pathlib import Path

from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.settings import CycleSettings


def build_cycle(config: CycleSettings, config_path: Path | str | None = None) -> DataPathCycle:
    """The cycle for ``config``; its drivers and recorder open in ``open()``."""
    return DataPathCycle(config, Path(config_path) if config_path is not None else None)
