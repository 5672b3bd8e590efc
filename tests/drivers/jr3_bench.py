"""A test bench for the JR3 driver: an emulated card on a fake plant, a virtual clock, and a
small fake firmware file (no JR3 code: the emulated DSP runs once any program is downloaded)."""

from __future__ import annotations

import numpy as np

from irb6_hil.drivers.config import Jr3Config, SensorConfig, SimSensorConfig
from irb6_hil.drivers.jr3 import (
    EmulatedCard,
    Jr3Reader,
    VirtualClock,
    WordMemory,
    layout,
    load_firmware,
)
from irb6_hil.drivers.jr3.firmware import parse_idm
from irb6_hil.sim.world import SimWorld
from tests.drivers.fakes import FakePlant

PERIOD = 1 / 120
QUIET = SimSensorConfig(force_noise_std_n=0.0, moment_noise_std_nm=0.0)

# A fake .idm as the comedi parser reads it: hex words, any separators, a program record of
# (lo, hi) pairs, a data-memory record (address bit 0x4000), the ffff end marker.
FAKE_IDM = b"""\
0008 0000
0a1b 002c 0d3e 004f
1a2b 003c 4d5e 006f
0002, 4010
beef 0001
ffff
"""


class Bench:
    """An emulated one-channel card on a fake plant's world, and a reader on its sensor block."""

    def __init__(
        self,
        sensor: SensorConfig | None = None,
        requested: SensorConfig | None = None,
        **jr3: object,
    ) -> None:
        """``sensor`` is the emulated sensor (its full scales the DSP's defaults); the reader
        asks for ``requested`` (default: the same)."""
        self.plant = FakePlant(PERIOD)
        self.world = SimWorld(self.plant, PERIOD)
        self.jr3 = Jr3Config.model_validate(jr3)
        self.sensor = sensor or SensorConfig()
        self.clock = VirtualClock()
        self.buffer = bytearray(layout.CHANNEL_BYTES)
        self.card = EmulatedCard(
            self.buffer,
            1,
            self.jr3,
            self.sensor,
            QUIET,
            period_s=PERIOD,
            now_s=self.clock.monotonic,
        )
        self.clock.on_sleep = self.card.service
        self.dsp = self.card.dsps[0]
        self.memory = self.card.memories[0]
        self.world.add_listener(self._step)
        # The host's own view of the block, as its own mapping of the card would be.
        self.host_memory = WordMemory(self.buffer, 4, layout.SENSOR_BLOCK_BYTES)
        self.reader = Jr3Reader(
            self.host_memory, self.jr3, requested or self.sensor, self.clock, self.world.clock_ns
        )

    def _step(self, world: SimWorld) -> None:
        self.clock.advance(PERIOD)
        self.card.update(world)

    def load(self, idm: bytes = FAKE_IDM) -> int:
        """Reset the DSP and download ``idm`` through the project's loader."""
        bar = memoryview(self.buffer).cast("I")
        try:
            return load_firmware(bar, 1, parse_idm(idm, "fake.idm"), self.clock)
        finally:
            bar.release()

    def start(self) -> None:
        """Firmware, then the reader's start-up, with the plant's load on the sensor."""
        self.card.update(self.world)
        self.load()
        self.reader.start()

    def step(self, count: int = 1) -> None:
        for _ in range(count):
            self.world.step(np.zeros(5))
