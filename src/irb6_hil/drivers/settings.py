"""The sections of the configuration the drivers read, as a protocol.

The whole configuration is composed at the top, above every package; the drivers take any object
with these sections (the composed configuration is one, a test's stand-in another).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # names in annotations only: the drivers need not load the robot package
    from irb6_hil.drivers.config import DriversConfig
    from irb6_hil.robot.config import RobotConfig


class CycleRate(Protocol):
    """The runtime section's loop rate (the runtime package sits above the drivers)."""

    @property
    def rate_hz(self) -> float: ...


class DriverSettings(Protocol):
    """The drivers section, the robot's (encoder resolution) and the loop rate."""

    @property
    def drivers(self) -> DriversConfig: ...

    @property
    def robot(self) -> RobotConfig: ...

    @property
    def runtime(self) -> CycleRate: ...
