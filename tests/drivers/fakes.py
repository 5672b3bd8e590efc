"""A tiny joint-space plant with JointPlant's interface, and helpers shared by the driver tests."""

from __future__ import annotations

import copy
import functools
import math
from typing import Any

import numpy as np

from irb6_hil.composition import Irb6Config, load_config
from irb6_hil.config import validate
from irb6_hil.drivers.base import FloatArray
from irb6_hil.errors import DriverIOError

PAPER_FLAT = "config/paper-flat.yaml"


class FakePlant:
    """Five motors with a first-order velocity lag; motor 3 lowers the tool onto a spring table.

    Tool height z = 0.01 m - 1e-4 m/rad x motor 3 angle; contact force Fz = k (-z) when z < 0, in
    the sensor frame (pushing down gives +Fz on the sensor here; the sign does not matter to
    drivers).
    """

    def __init__(self, dt_s: float, n_axes: int = 5, tau_s: float = 0.025) -> None:
        self.dt_s = dt_s
        self.time_s = 0.0
        self.motor_position_rad = np.linspace(0.5, 2.5, n_axes)
        self.motor_velocity_rad_s = np.zeros(n_axes)
        self._alpha = 1.0 - math.exp(-dt_s / tau_s)
        self.stiffness_n_per_m = 2.0e4
        self.surface_offset_m = 0.0
        self.extra_wrench = np.zeros(6)  # tests add loads here
        self.commands: list[FloatArray] = []

    def step(self, motor_velocity_setpoints_rad_s: FloatArray) -> None:
        command = np.asarray(motor_velocity_setpoints_rad_s, dtype=np.float64).copy()
        self.commands.append(command)
        self.motor_velocity_rad_s = self.motor_velocity_rad_s + self._alpha * (
            command - self.motor_velocity_rad_s
        )
        self.motor_position_rad = self.motor_position_rad + self.motor_velocity_rad_s * self.dt_s
        self.time_s += self.dt_s

    @property
    def tool_z_m(self) -> float:
        return 0.01 - 1e-4 * float(self.motor_position_rad[2]) + self.surface_offset_m

    def contact_wrench_sensor(self) -> FloatArray:
        penetration = max(0.0, -self.tool_z_m)
        contact = np.array([0.5, -0.25, self.stiffness_n_per_m * penetration, 0.01, 0.0, 0.02])
        return contact + self.extra_wrench


def fake_plant_factory(config: Irb6Config, period_s: float) -> FakePlant:
    """A plant factory for open_drivers()."""
    return FakePlant(period_s)


@functools.cache
def _paper_flat() -> dict[str, Any]:
    return load_config(PAPER_FLAT, check_stability=False).model_dump(mode="json")


def config_with(drivers: dict[str, Any], **sections: Any) -> Irb6Config:
    """The paper-flat configuration (read once) with this ``drivers`` section and other sections."""
    data = copy.deepcopy(_paper_flat())
    data["drivers"] = drivers
    data.update(sections)
    return validate(Irb6Config, data, "test")


class FakeEnableLine:
    """An EnableLine that notes each write in ``journal`` (shared, so tests see the order of the
    line against other calls) and fails while ``fail_when`` holds for the value being set."""

    def __init__(self, journal: list[str] | None = None) -> None:
        self.journal: list[str] = [] if journal is None else journal
        self.active = False
        self.closed = False
        self.fail_when: set[bool] = set()
        self.attempts = 0

    def set(self, active: bool) -> None:
        self.attempts += 1
        if active in self.fail_when:
            self.journal.append(f"line {'up' if active else 'down'} failed")
            raise DriverIOError("injected GPIO write failure")
        self.active = active
        self.journal.append(f"line {'up' if active else 'down'}")

    def close(self) -> None:
        self.closed = True
        self.journal.append("line closed")
