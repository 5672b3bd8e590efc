"""Force-sensor health checks the drivers cannot make on their own.

A stuck channel (a broken wire, a frozen A/D input) keeps delivering samples with advancing
counters, so it looks fresh; but real sensor data carries noise, and the same raw count on a force
channel for many samples in a row does not happen while the sensor works.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]


class StuckChannelDetector:
    """Flags a force channel whose raw count has not changed for ``cycles`` fresh samples."""

    def __init__(self, cycles: int, channels: int = 3) -> None:
        self.cycles = cycles  # 0 disables the check
        self._previous = np.zeros(channels, dtype=np.int64)
        self._same = np.zeros(channels, dtype=np.int64)
        self._channels = channels
        self.stuck_channel = -1  # the first stuck channel, -1 when none

    def update(self, raw: IntArray, fresh: bool) -> bool:
        """One sample (per cycle). True while the sensor looks healthy."""
        if self.cycles <= 0 or not fresh:
            return self.stuck_channel < 0
        counts = raw[: self._channels]
        unchanged = counts == self._previous
        self._same = np.where(unchanged, self._same + 1, 0)
        self._previous[:] = counts
        stuck = np.flatnonzero(self._same >= self.cycles)
        self.stuck_channel = int(stuck[0]) if stuck.size else -1
        return self.stuck_channel < 0


class EncoderJumpDetector:
    """Flags a motor position that moved further in one cycle than its speed limit allows.

    A glitching encoder (noise on the A/B lines, a bad unwrap of the counter) makes forward
    kinematics report a pose the arm never took; the position loop would then "correct" it.
    """

    def __init__(self, max_speed_rad_s: npt.ArrayLike, margin: float = 1.5) -> None:
        self._max_step_per_s = np.asarray(max_speed_rad_s, dtype=np.float64) * margin
        self._previous = np.zeros_like(self._max_step_per_s)
        self._primed = False
        self.jump_axis = -1  # the first axis with an impossible jump, -1 when none

    def reset(self) -> None:
        """Forget the previous position (after drives were re-enabled, for instance)."""
        self._primed = False
        self.jump_axis = -1

    def update(self, position_rad: npt.NDArray[np.float64], dt_s: float) -> bool:
        """One cycle's motor positions. True while every step is physically possible."""
        if not self._primed:
            self._previous[:] = position_rad
            self._primed = True
            return True
        step = np.abs(position_rad - self._previous)
        self._previous[:] = position_rad
        jumps = np.flatnonzero(step > self._max_step_per_s * dt_s)
        self.jump_axis = int(jumps[0]) if jumps.size else -1
        return self.jump_axis < 0
