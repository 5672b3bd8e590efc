"""CANopen CiA 402 drives and the CAN force sensor on any python-can bus."""

from __future__ import annotations

from irb6_hil.drivers.can.actuator import CanActuator
from irb6_hil.drivers.can.link import CanLink, expected_cob_ids
from irb6_hil.drivers.can.sensor import CanForceSensor

__all__ = ["CanActuator", "CanForceSensor", "CanLink", "expected_cob_ids"]
