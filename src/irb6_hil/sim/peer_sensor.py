"""The CAN force sensor of the bus peer: the plant's wrench with noise and filter lag, sent as two
frames (forces, moments + counter) per SYNC; scheduled sensor faults."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from irb6_hil.drivers.base import FloatArray
from irb6_hil.drivers.can import frames
from irb6_hil.drivers.faults import force_axes

if TYPE_CHECKING:
    from irb6_hil.sim.settings import SimSettings


class PeerSensor:
    """The CAN force sensor: noise and filter lag on the plant's wrench, two frames per SYNC."""

    fault_kinds = frozenset({"freeze_force", "force_noise_burst", "drop_sensor_sample"})

    def __init__(self, config: SimSettings, period_s: float) -> None:
        can_config, drivers = config.drivers.can, config.drivers
        self._ids = (can_config.sensor.force_id, can_config.sensor.moment_id)
        self._counts_per_unit = 16384.0 / np.asarray(drivers.sensor.full_scale, dtype=np.float64)
        sim = drivers.sim
        self._noise = np.array([sim.force_noise_std_n] * 3 + [sim.moment_noise_std_nm] * 3)
        self._extra = np.zeros(6)
        cutoff = config.plant.sensor.lag_cutoff_hz
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * period_s)
        self._rng = np.random.default_rng(sim.seed + 3)
        self._state: FloatArray | None = None
        self._held: dict[int, float] = {}
        self.counter = 0
        self.counter_frozen = False
        self.drop = 0

    def update(self, true: FloatArray) -> list[tuple[int, bytes]]:
        """One SYNC: the frames to send (none while frames are dropped)."""
        std = np.hypot(self._noise, self._extra)
        noisy = true + self._rng.normal(0.0, 1.0, 6) * std
        state = noisy if self._state is None else self._state + self._alpha * (noisy - self._state)
        for channel, value in self._held.items():
            state[channel] = value
        self._state = state
        if self.drop > 0:
            self.drop -= 1
            return []
        if not self.counter_frozen:
            self.counter = (self.counter + 1) & 0xFFFF
        counts = [int(value) for value in np.rint(state * self._counts_per_unit)]
        force = frames.encode_sensor((counts[0], counts[1], counts[2]), self.counter)
        moment = frames.encode_sensor((counts[3], counts[4], counts[5]), self.counter)
        return [(self._ids[0], force), (self._ids[1], moment)]

    def inject(self, kind: str, axis: int | None, value: float | None, on: bool) -> bool:
        """Start (``on``) or end a scheduled sensor fault; NaN cannot travel in int16 counts."""
        channels = force_axes(axis)
        if kind == "freeze_force":
            for channel in channels:
                if on and self._state is not None:
                    self._held[channel] = float(self._state[channel])
                else:
                    self._held.pop(channel, None)
        elif kind == "force_noise_burst":
            for channel in channels:
                self._extra[channel] = (value or 0.0) if on else 0.0
        elif kind == "drop_sensor_sample":
            if on:
                self.drop = int(value or 1)
        else:
            return False
        return True
