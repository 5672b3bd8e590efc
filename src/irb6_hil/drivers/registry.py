"""The driver registry (python-can ``BACKENDS`` style) and ``open_drivers``, the loop's one entry
point.

``BACKENDS`` maps a backend name to ``(module, class)``; the entry-point group ``irb6_hil.drivers``
adds third-party backends (``name = "package.module:BackendClass"``; a built-in name cannot be
replaced). A backend is imported only when a configuration names it, so a missing optional
dependency breaks only that backend. A backend class provides ``force_sensor(context)`` and/or
``actuator(context)``, each returning an unopened driver.

``open_drivers(config)`` opens the actuator first (it owns time: it steps the simulated world or
produces the CAN SYNC), then the force sensor, and returns a :class:`Drivers` container holding
both, the shared simulated world (when one lives in this process) and the in-process bus peer.

The simulated world and the in-process peer belong to the sim package, above the drivers: a
context asks a :class:`~irb6_hil.drivers.simulation.Simulation` for them, the one its caller
gave or else the one ``SIMULATION`` names, imported on first need like a backend.
"""

from __future__ import annotations

import contextlib
import importlib
import threading
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from types import TracebackType
from typing import TYPE_CHECKING, ClassVar

from irb6_hil.drivers.base import Actuator, ForceSample, ForceSensor, MotorState
from irb6_hil.drivers.hardware_enable import (
    EnableLineFactory,
    HardwareEnable,
    open_hardware_enable,
)
from irb6_hil.drivers.settings import DriverSettings
from irb6_hil.drivers.simulation import InProcessPeer, PlantFactory, Simulation, World
from irb6_hil.errors import DriverError, DriverInitError

if TYPE_CHECKING:
    from irb6_hil.drivers.can.link import BusFactory, CanLink

ENTRY_POINT_GROUP = "irb6_hil.drivers"

BACKENDS: dict[str, tuple[str, str]] = {
    "sim-daq": ("irb6_hil.sim.sim_daq", "SimDaqBackend"),
    "jr3": ("irb6_hil.drivers.jr3.sensor", "Jr3Backend"),
    "jr3-mock": ("irb6_hil.drivers.jr3.sensor", "Jr3MockBackend"),
    "can": ("irb6_hil.drivers.can.backend", "CanBackend"),
    "socketcan": ("irb6_hil.drivers.can.backend", "SocketCanBackend"),
}

# The world and the bus peer of a simulated setup: called as ``class(config, plant_factory)``.
SIMULATION: tuple[str, str] = ("irb6_hil.sim.in_process", "InProcessSimulation")


class Backend:
    """A named driver backend; override the roles it provides."""

    name: ClassVar[str] = "?"

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        """An unopened force sensor."""
        raise DriverInitError(f"driver backend {cls.name!r} has no force-sensor role")

    @classmethod
    def actuator(cls, context: DriverContext) -> Actuator:
        """An unopened actuator."""
        raise DriverInitError(f"driver backend {cls.name!r} has no actuator role")


def known_backends() -> dict[str, tuple[str, str]]:
    """The built-in table plus the installed entry points."""
    table = dict(BACKENDS)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        module, _, attribute = entry.value.partition(":")
        table.setdefault(entry.name, (module, attribute))
    return table


def load_backend(name: str) -> type[Backend]:
    """Import the backend ``name``; an unknown name is an error listing the known ones."""
    table = known_backends()
    if name not in table:
        raise DriverInitError(
            f"unknown driver backend {name!r}; known backends: {', '.join(sorted(table))}"
        )
    module_name, class_name = table[name]
    backend = _import(module_name, class_name, f"driver backend {name!r}")
    if not (isinstance(backend, type) and issubclass(backend, Backend)):
        raise DriverInitError(f"driver backend {name!r}: {module_name}.{class_name} is no Backend")
    return backend


def _import(module_name: str, attribute: str, what: str) -> object:
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as err:
        raise DriverInitError(f"{what} ({module_name}) cannot load: {err}") from err


def load_simulation(config: DriverSettings, plant_factory: PlantFactory | None) -> Simulation:
    """The simulation ``SIMULATION`` names, made for ``config`` (and a test's plant factory).

    ``config`` is handed on whole: the simulation reads the sections it needs beyond the
    drivers' (the plant, the task's start pose), which the composed configuration has."""
    module_name, class_name = SIMULATION
    factory = _import(module_name, class_name, "the simulated world")
    if not callable(factory):
        raise DriverInitError(f"the simulated world: {module_name}.{class_name} is not callable")
    simulation: Simulation = factory(config, plant_factory)
    return simulation


class DriverContext:
    """Resources the drivers of one ``open_drivers`` call share: the world, CAN links, the peer."""

    def __init__(
        self,
        config: DriverSettings,
        plant_factory: PlantFactory | None = None,
        bus_factory: BusFactory | None = None,
        simulation: Simulation | None = None,
    ) -> None:
        self.config = config
        self.period_s = 1.0 / config.runtime.rate_hz
        self._plant_factory = plant_factory
        self._simulation = simulation
        self.bus_factory = bus_factory
        self._world: World | None = None
        self._links: dict[tuple[str, str], CanLink] = {}
        self.peer: InProcessPeer | None = None

    def simulation(self) -> Simulation:
        """The simulation behind the simulated backends (loaded on first use)."""
        if self._simulation is None:
            self._simulation = load_simulation(self.config, self._plant_factory)
        return self._simulation

    @property
    def world_if_any(self) -> World | None:
        """The simulated world, if a driver asked for one."""
        return self._world

    def world(self) -> World:
        """The simulated world (created on first use)."""
        if self._world is None:
            self._world = self.simulation().world(self.period_s)
        return self._world

    def can_link(self, interface: str | None = None) -> CanLink:
        """The CAN link for the configured channel, opened once and shared; starts the in-process
        bus peer first when the configuration asks for one."""
        from irb6_hil.drivers.can.link import CanLink

        config = self.config.drivers.can
        if interface is not None and interface != config.interface:
            config = config.model_copy(update={"interface": interface})
        key = (config.interface, config.channel)
        link = self._links.get(key)
        if link is None:
            if config.in_process_peer and self.peer is None:
                self.peer = self.simulation().open_bus_peer(
                    self.world(), config.interface, config.channel
                )
            link = CanLink(config, self.period_s, self.bus_factory)
            link.open()
            self._links[key] = link
        link.users += 1
        return link

    def receive_threads(self) -> list[threading.Thread]:
        """The bus receive threads of the open links (for the loop's real-time set-up)."""
        return [t for link in self._links.values() for t in link.receive_threads()]

    def release_link(self, link: CanLink) -> None:
        """One driver is done with ``link``; the last one closes it."""
        link.users -= 1
        if link.users <= 0:
            link.close()
            self._links = {key: value for key, value in self._links.items() if value is not link}

    def close(self) -> None:
        """Close the links and the peer. Safe to call twice."""
        for link in list(self._links.values()):
            link.close()
        self._links.clear()
        peer, self.peer = self.peer, None
        if peer is not None:
            peer.close()


@dataclass
class Drivers:
    """What the loop needs: the two drivers, the hardware enable (none unless configured), and
    the simulated world and peer when in-process."""

    force_sensor: ForceSensor
    actuator: Actuator
    context: DriverContext
    hardware_enable: HardwareEnable = field(default_factory=lambda: HardwareEnable(None))

    def read(self) -> tuple[MotorState, ForceSample]:
        """One cycle's inputs (real-time): the actuator first, since it owns time (it steps a
        simulated world or sends the SYNC the drives answer), then the force sensor, so that both
        see the same step."""
        return self.actuator.read(), self.force_sensor.read()

    def enable_power(self) -> None:
        """``start``/``recover``: raise the hardware enable, then the bus enable sequence; if
        either fails the line is dropped again and the DriverError propagates."""
        self.hardware_enable.raise_()
        try:
            self.actuator.enable()
        except BaseException:
            self.hardware_enable.drop()
            raise

    def remove_power(self, actuator_disable: bool) -> str:
        """A stop that removes power (category 0, or 1 after its ramp): the hardware enable
        drops first, then the bus disable (when ``actuator_disable``). Returns "" or why the
        line could not be dropped (a category 0 trip for the loop). Real-time, never raises."""
        failed = self.hardware_enable.drop()
        if actuator_disable:
            self.actuator.disable()
        return failed

    def receive_threads(self) -> list[threading.Thread]:
        """Threads that receive for the drivers: the loop raises them to SCHED_FIFO just below
        its own priority, so that a frame due before a deadline is taken in time."""
        return self.context.receive_threads()

    @property
    def world(self) -> World | None:
        """The simulated world in this process (None on real hardware or an external peer)."""
        return self.context.world_if_any

    @property
    def peer(self) -> InProcessPeer | None:
        """The in-process bus peer, for fault injection."""
        return self.context.peer

    @property
    def period_s(self) -> float:
        """The nominal cycle period the drivers were opened for."""
        return self.context.period_s

    @property
    def simulated_time(self) -> bool:
        """True when the plant is simulated and moves one period per cycle, whatever the wall
        clock does: a world in this process (stepped once per cycle, or once per SYNC by the
        in-process peer), or CAN drives on SYNC-count time (``drivers.can.clock: sync``, a
        peer in another process). The time between two cycles is then the period."""
        if self.world is not None:
            return True
        config = self.context.config.drivers
        return config.actuator in ("can", "socketcan") and config.can.clock == "sync"

    def close(self) -> None:
        """Close the sensor, the actuator (quick stop and disable on the way out), then the rest."""
        try:
            self.force_sensor.close()
        finally:
            try:
                self.actuator.close()
            finally:
                try:
                    self.hardware_enable.close()
                finally:
                    self.context.close()

    def __enter__(self) -> Drivers:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open_drivers(
    config: DriverSettings,
    *,
    plant_factory: PlantFactory | None = None,
    bus_factory: BusFactory | None = None,
    enable_line_factory: EnableLineFactory | None = None,
    simulation: Simulation | None = None,
) -> Drivers:
    """Open the hardware enable (inactive), the configured actuator and force sensor (may
    block); DriverInitError on failure, with everything already opened closed again.

    ``simulation`` makes the simulated world and the in-process bus peer, if a backend asks for
    them; without one, the registry's ``SIMULATION`` is made with ``plant_factory``."""
    context = DriverContext(config, plant_factory, bus_factory, simulation)
    opened: list[Actuator | ForceSensor | HardwareEnable] = []
    try:
        enable = open_hardware_enable(config.drivers.hardware_enable, enable_line_factory)
        opened.append(enable)
        actuator = load_backend(config.drivers.actuator).actuator(context)
        opened.append(actuator)
        actuator.open()
        sensor = load_backend(config.drivers.force_sensor).force_sensor(context)
        opened.append(sensor)
        sensor.open()
        world = context.world_if_any
        if world is not None and world.stepper is None:
            raise DriverInitError(
                f"force sensor {config.drivers.force_sensor!r} needs a simulated world that the "
                f"actuator steps: use actuator 'sim-daq' or 'can' with in_process_peer"
            )
    except BaseException:  # release what was opened, whatever failed; the error propagates
        for driver in reversed(opened):
            with contextlib.suppress(DriverError):  # the first error is the one to report
                driver.close()
        context.close()
        raise
    return Drivers(sensor, actuator, context, enable)
