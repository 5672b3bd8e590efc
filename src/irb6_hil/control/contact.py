"""Contact detection with hysteresis on the force-controlled axes."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ContactConfig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class ContactDetector:
    """Contact begins when |F| exceeds the on threshold; it ends after ``off_cycles`` below off."""

    def __init__(self, config: ContactConfig) -> None:
        self._on = config.on_threshold_n
        self._off = config.off_threshold_n
        self._off_cycles = config.off_cycles
        self.in_contact = np.zeros(3, dtype=bool)
        self._below = np.zeros(3, dtype=np.int64)

    def reset(self) -> None:
        """Forget any contact."""
        self.in_contact[:] = False
        self._below[:] = 0

    def update(self, force: FloatArray, axes: BoolArray) -> BoolArray:
        """One sample of the filtered force; returns the contact state of each axis (per cycle)."""
        magnitude = np.abs(force)
        self._below = np.where(magnitude < self._off, self._below + 1, 0)
        starts = axes & (magnitude > self._on)
        ends = self._below >= self._off_cycles
        self.in_contact = (self.in_contact | starts) & ~ends & axes
        return self.in_contact
