"""What a simulated device offers to fault injection (:mod:`irb6_hil.sim.fault_drivers`).

The simulated force sensors (sim-daq's A/D, jr3-mock's emulated DSP, the bus peer's sensor frames)
and the simulated drives (sim-daq's amplifiers and counters, the bus peer's drives) each offer
``inject(kind, axis, value, on) -> bool`` and the set ``fault_kinds`` they understand.
"""

from __future__ import annotations

from typing import Protocol

SENSOR_KINDS = frozenset({"freeze_force", "nan_force", "force_noise_burst", "drop_sensor_sample"})
DRIVE_KINDS = frozenset(
    {"drop_tpdo", "heartbeat_loss", "drive_fault", "encoder_glitch", "malformed_pdo"}
)
_FORCE_CHANNELS = (0, 1, 2)


def force_axes(axis: int | None) -> tuple[int, ...]:
    """The sensor channels of a force-axis target (x, y, z -> 0, 1, 2; None -> all three)."""
    return _FORCE_CHANNELS if axis is None else (axis,)


class FaultTarget(Protocol):
    """A simulated device that can produce some fault kinds."""

    @property
    def fault_kinds(self) -> frozenset[str]: ...

    def inject(self, kind: str, axis: int | None, value: float | None, on: bool) -> bool: ...
