"""Drivers: the force-sensor and actuator contracts, the registry, and the backends.

Backends are imported lazily through :mod:`irb6_hil.drivers.registry`; importing this package
loads only the contracts.
"""

from __future__ import annotations

# irb6_hil.config's package import loads the schema, which imports this package's config module:
# load it first so that importing irb6_hil.drivers on its own cannot hit a circular import.
import irb6_hil.config  # noqa: F401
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

__all__ = [
    "Actuator",
    "ActuatorFault",
    "ActuatorStatus",
    "DriveState",
    "ForceSample",
    "ForceSensor",
    "MotorState",
    "SensorStatus",
]
