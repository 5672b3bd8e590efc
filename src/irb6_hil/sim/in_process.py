"""The simulation behind the simulated backends in this process, as the drivers' registry loads it.

``drivers.registry.SIMULATION`` names :class:`InProcessSimulation`: it makes the simulated world
(the joint-space plant, or the plant a test's factory makes) and starts the in-process CAN bus
peer on it. The sim-daq backend takes its configuration from it too, since the card reads the
plant's sensor model beside the drivers section.
"""

from __future__ import annotations

from irb6_hil.drivers.registry import DriverContext
from irb6_hil.drivers.simulation import PlantFactory, World
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.bus_peer import BusPeer
from irb6_hil.sim.settings import SimSettings
from irb6_hil.sim.world import SimWorld, default_plant_factory


class InProcessSimulation:
    """The world and the bus peer of one ``open_drivers`` call, made from ``config``."""

    def __init__(self, config: SimSettings, plant_factory: PlantFactory | None = None) -> None:
        self.config = config
        self._plant_factory = plant_factory or default_plant_factory

    def world(self, period_s: float) -> SimWorld:
        """A new world, its plant at the task's start pose."""
        return SimWorld(self._plant_factory(self.config, period_s), period_s)

    def open_bus_peer(self, world: World, interface: str, channel: str) -> BusPeer:
        """The bus peer on ``interface``/``channel``, stepping ``world`` on each SYNC, opened."""
        if not isinstance(world, SimWorld):
            raise DriverInitError(f"the in-process bus peer needs a SimWorld, got {world!r}")
        return BusPeer(self.config, world, interface=interface, channel=channel).open()


def in_process(context: DriverContext, backend: str) -> InProcessSimulation:
    """The context's simulation, which ``backend`` needs to be this package's own."""
    simulation = context.simulation()
    if not isinstance(simulation, InProcessSimulation):
        raise DriverInitError(
            f"driver backend {backend!r} needs the in-process simulation"
            f" (irb6_hil.sim.in_process), got {type(simulation).__name__}"
        )
    return simulation
