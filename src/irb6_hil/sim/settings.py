"""The sections of the configuration the sim package reads, as a protocol.

The whole configuration is composed above the runtime, out of sim's reach; the simulated
backends, the bus peer and the experiment runner take any object with these sections (the
composed configuration is one).
"""

from __future__ import annotations

from typing import Protocol

from irb6_hil.control.config import ControllerConfig
from irb6_hil.drivers.settings import DriverSettings
from irb6_hil.record.config import RecordConfig
from irb6_hil.sim.config import PlantConfig
from irb6_hil.task.config import TaskConfig


class SimSettings(DriverSettings, Protocol):
    """What a simulation reads: the drivers' settings (drivers, robot, loop rate: it builds
    drivers), the plant and the task; the experiment runner and its recording also the
    controller and the record section."""

    @property
    def controller(self) -> ControllerConfig: ...

    @property
    def plant(self) -> PlantConfig: ...

    @property
    def task(self) -> TaskConfig: ...

    @property
    def record(self) -> RecordConfig: ...

    def model_dump_json(self) -> str:
        """The configuration as JSON, as recorded beside a run."""
