"""Drivers: the force-sensor and actuator contracts, the registry, and the backends.

Backends are imported lazily through :mod:`irb6_hil.drivers.registry`; importing this package
loads only the contracts and the registry (no python-can, no canopen).
"""

from __future__ import annotations

from irb6_hil.drivers.base import (
    Actuator,
    ActuatorFault,
    ActuatorStatus,
    DriveState,
    ForceSample,
    ForceSensor,
    MotorState,
    SensorStatus,
)
from irb6_hil.drivers.registry import BACKENDS, Drivers, load_backend, open_drivers

__all__ = [
    "BACKENDS",
    "Actuator",
    "ActuatorFault",
    "ActuatorStatus",
    "DriveState",
    "Drivers",
    "ForceSample",
    "ForceSensor",
    "MotorState",
    "SensorStatus",
    "load_backend",
    "open_drivers",
]
