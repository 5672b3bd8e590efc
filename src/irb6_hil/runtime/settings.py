"""The sections of the configuration the runtime reads, as a protocol.

The whole configuration is composed at the top (``irb6_hil.composition``), above the runtime;
the cycle, the offline stepper and the daemon take any object with these sections, which the
composed configuration has. The simulated plant's sections come along for the simulated
backends the cycle may open (``sim.settings.SimSettings``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, Self

from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.safety.config import SafetyConfig
from irb6_hil.sim.faults import FaultConfig
from irb6_hil.sim.settings import SimSettings


class CycleSettings(SimSettings, Protocol):
    """What the data-path cycle reads: controller, robot, safety, task, drivers, record, runtime
    and the scheduled faults, besides the plant that simulated drivers build."""

    @property
    def safety(self) -> SafetyConfig: ...

    @property
    def runtime(self) -> RuntimeConfig: ...

    @property
    def faults(self) -> tuple[FaultConfig, ...]: ...

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Self:
        """A copy with some sections replaced (the offline stepper's record directory)."""
