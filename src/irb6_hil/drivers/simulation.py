"""What the drivers need of a simulation in this process, as protocols.

The simulated world (one plant, stepped one period per cycle) and the in-process CAN bus peer
belong to the sim package, which sits above the drivers. A driver (jr3-mock's emulated card, the
CAN link that starts an in-process peer) sees them only through these protocols; the registry
finds the implementation by name, the way it finds a backend (``SIMULATION`` in
``drivers.registry``), or takes one from its caller.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from irb6_hil.drivers.faults import FaultTarget

FloatArray = npt.NDArray[np.float64]


class PlantLike(Protocol):
    """What the drivers need of the joint-space plant (``irb6_hil.sim.joint_plant.JointPlant``)."""

    @property
    def time_s(self) -> float: ...

    @property
    def motor_position_rad(self) -> FloatArray: ...

    @property
    def motor_velocity_rad_s(self) -> FloatArray: ...

    def step(self, motor_velocity_setpoints_rad_s: FloatArray) -> object: ...

    def contact_wrench_sensor(self) -> FloatArray: ...


# Called with the configuration the simulation was made from (the sim package's settings, which
# the drivers cannot name) and the cycle period.
PlantFactory = Callable[[Any, float], PlantLike]
StepListener = Callable[["World"], None]


class World(Protocol):
    """A plant and its simulated clock (``irb6_hil.sim.world.SimWorld``)."""

    @property
    def plant(self) -> PlantLike: ...

    @property
    def period_s(self) -> float: ...

    @property
    def stepper(self) -> str | None:
        """The driver that steps the world, None until one claims it."""

    def clock_ns(self) -> int: ...

    def claim(self, stepper: str) -> None: ...

    def release(self, stepper: str) -> None: ...

    def add_listener(self, listener: StepListener) -> None: ...

    def remove_listener(self, listener: StepListener) -> None: ...

    def step(self, motor_velocity_rad_s: FloatArray) -> None: ...


class InProcessPeer(FaultTarget, Protocol):
    """The simulated drives and force sensor on the CAN bus (``irb6_hil.sim.bus_peer.BusPeer``),
    a fault target for the drive faults; ``sensor_faults`` takes the sensor's."""

    @property
    def sensor_faults(self) -> FaultTarget: ...

    def close(self) -> None: ...


class Simulation(Protocol):
    """Makes the simulated world and starts the in-process bus peer of one ``open_drivers``."""

    def world(self, period_s: float) -> World:
        """A new world, its plant at the task's start pose."""

    def open_bus_peer(self, world: World, interface: str, channel: str) -> InProcessPeer:
        """The bus peer on ``interface``/``channel``, stepping ``world`` on each SYNC, opened."""
