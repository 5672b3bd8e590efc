"""Drivers: the force-sensor and actuator contracts, the registry, and the backends.

Backends are imported lazily through :mod:`irb6_hil.drivers.registry`; importing this package
loads only the contracts (and never the config schema, which imports this package's config).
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
