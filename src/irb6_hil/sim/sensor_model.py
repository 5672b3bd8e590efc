"""Force-sensor imperfections for the simulator: filter lag, noise and quantisation."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.sim.config import SensorModelConfig

FloatArray = npt.NDArray[np.float64]

JR3_COUNTS_FULL_SCALE = 16384  # a JR3 reports full scale as 16384 counts (reference)


class SensorModel:
    """First-order lag (the JR3 filter), additive Gaussian noise, quantisation to FS/16384."""

    def __init__(self, config: SensorModelConfig, dt_s: float, rng: np.random.Generator) -> None:
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * config.lag_cutoff_hz * dt_s)
        self._noise_std = config.noise_std_n
        self.newtons_per_count = np.asarray(config.full_scale_n) / JR3_COUNTS_FULL_SCALE
        self._state = np.zeros(3)
        self._rng = rng

    def counts(self, true_force_n: FloatArray) -> npt.NDArray[np.int64]:
        """Advance one sample and return the sensor's output in counts."""
        self._state += self._alpha * (true_force_n - self._state)
        noisy = self._state + self._rng.normal(0.0, self._noise_std, 3)
        counts = np.rint(noisy / self.newtons_per_count)
        return np.clip(counts, -32768, 32767).astype(np.int64)

    def measure(self, true_force_n: FloatArray) -> FloatArray:
        """Advance one sample and return the measured force in newtons."""
        return self.counts(true_force_n) * self.newtons_per_count
