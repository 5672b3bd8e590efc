"""The simulated world behind the simulated backends: one plant, advanced one period per cycle.

Simulated time is the number of steps times the nominal period (integer nanoseconds), so results do
not depend on how fast the host runs. Who steps the world is fixed per backend and documented there:
the ``sim-daq`` actuator (in ``write()``, or in ``read()`` for a cycle without a write) and the CAN
bus peer (on each SYNC). Sensor emulations register as listeners and update after every step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from irb6_hil.drivers.simulation import FloatArray, PlantLike, World
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.joint_plant import JointPlant
from irb6_hil.sim.settings import SimSettings

StepListener = Callable[[World], None]


def default_plant_factory(config: SimSettings, period_s: float) -> PlantLike:
    """The project's joint-space plant, started with the tool at the task's start position."""
    plant: PlantLike = JointPlant(
        config.robot,
        config.plant,
        period_s,
        initial_tool_position_m=np.asarray(config.task.start_position_m, dtype=np.float64),
    )
    return plant


class SimWorld:
    """A plant and its clock. Not thread-safe by itself: one stepping thread at a time."""

    def __init__(
        self,
        plant: PlantLike,
        period_s: float,
        restart: Callable[[], PlantLike] | None = None,
    ) -> None:
        if not period_s > 0.0:
            raise DriverInitError("the simulation period must be positive")
        self.plant = plant
        self.period_s = period_s
        self.period_ns = round(period_s * 1e9)
        self.steps = 0
        self.stepper: str | None = None
        self._listeners: list[StepListener] = []
        self._restart = restart

    def restart_plant(self) -> None:
        """A new plant at its start pose, from the factory given as ``restart`` (a test peer
        shared by several tests must not hand one test's final pose, in contact, to the next).
        The clock goes on: step counts never go back."""
        if self._restart is None:
            raise DriverInitError("this simulated world was made without a way to restart it")
        self.plant = self._restart()
        for listener in self._listeners:
            listener(self)

    def claim(self, stepper: str) -> None:
        """Become the one driver that steps this world (a second one would double its time)."""
        if self.stepper is not None and self.stepper != stepper:
            raise DriverInitError(f"the simulated world is already stepped by the {self.stepper}")
        self.stepper = stepper

    def release(self, stepper: str) -> None:
        """Give the world up (the stepping driver closed)."""
        if self.stepper == stepper:
            self.stepper = None

    def clock_ns(self) -> int:
        """Simulated time in nanoseconds since the start."""
        return self.steps * self.period_ns

    def add_listener(self, listener: StepListener) -> None:
        """Call ``listener(world)`` now and after every step (sensor emulations)."""
        self._listeners.append(listener)
        listener(self)

    def remove_listener(self, listener: StepListener) -> None:
        """Stop calling ``listener`` (a closed driver)."""
        if listener in self._listeners:
            self._listeners.remove(listener)

    def step(self, motor_velocity_rad_s: FloatArray) -> None:
        """Advance one period with these motor velocity commands. Real-time in simulation."""
        self.plant.step(motor_velocity_rad_s)
        self.steps += 1
        for listener in self._listeners:
            listener(self)
