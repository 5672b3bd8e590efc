"""Deliberately broken drivers and a plug-in backend that offers them (registry and base tests)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from irb6_hil.drivers.base import Actuator, ForceSample, ForceSensor, MotorState, SensorStatus
from irb6_hil.drivers.config import SensorConfig
from irb6_hil.drivers.registry import Backend, DriverContext
from irb6_hil.errors import DecodeError, DriverInitError, DriverIOError

HELD: set[str] = set()  # resources the broken drivers hold; a leak shows up here


class FailingOpenActuator(Actuator):
    """Takes a resource, then fails half way through its start-up."""

    backend = "broken-open"

    def __init__(self) -> None:
        super().__init__(5)

    def _open(self) -> None:
        HELD.add("actuator-port")
        raise DriverInitError("broken: drive did not answer")

    def _close(self) -> None:
        HELD.discard("actuator-port")


class FailingIoActuator(Actuator):
    """Opens fine; every read and write fails with DriverIOError."""

    backend = "broken-io"

    def __init__(self) -> None:
        super().__init__(5)

    def _read(self) -> MotorState:
        raise DriverIOError("broken: feedback lost")

    def _write(self, setpoints_rad_s: np.ndarray, deadline_ns: int) -> None:
        raise DriverIOError("broken: setpoint not sent")

    def _expire(self) -> None:
        pass

    def _enable(self) -> None:
        pass


class MisbehavingSensor(ForceSensor):
    """Produces whatever ``mode`` says: good, nan, decode, io."""

    backend = "broken-sensor"
    mode: ClassVar[str] = "good"

    def __init__(self) -> None:
        super().__init__(SensorConfig())
        self.mode = type(self).mode

    def _open(self) -> None:
        HELD.add("sensor")

    def _close(self) -> None:
        HELD.discard("sensor")

    def _read(self) -> ForceSample:
        if self.mode == "decode":
            raise DecodeError("broken: garbage on the wire")
        if self.mode == "io":
            raise DriverIOError("broken: sensor unplugged")
        value = np.nan if self.mode == "nan" else 1.0
        wrench = np.full(6, value)
        return ForceSample(wrench, np.ones(6, dtype=np.int64), 0, True, SensorStatus.OK, "")

    def _tare(self) -> None:
        pass


class BrokenBackend(Backend):
    """A plug-in backend (entry point ``broken``) whose actuator cannot open."""

    name = "broken"

    @classmethod
    def actuator(cls, context: DriverContext) -> Actuator:
        return FailingOpenActuator()

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        return MisbehavingSensor()


class IoBackend(Backend):
    """A plug-in backend (entry point ``broken-io``) whose actuator opens but fails every cycle."""

    name = "broken-io"

    @classmethod
    def actuator(cls, context: DriverContext) -> Actuator:
        return FailingIoActuator()
