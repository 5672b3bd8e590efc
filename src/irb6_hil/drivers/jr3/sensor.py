"""The ``jr3`` (real PCI card) and ``jr3-mock`` (emulated card) force sensors: one loader, one
reader, two BAR0s.

Opening either: check the card (PCI ids, the channel), map BAR0, load the DSP firmware unless the
kernel did (``drivers.jr3.firmware_loader``), then bring the channel up in the card's order
(:mod:`irb6_hil.drivers.jr3.startup`).
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import structlog

from irb6_hil.drivers.base import ClockNs, FloatArray, ForceSample, ForceSensor
from irb6_hil.drivers.config import DriversConfig, Jr3Config
from irb6_hil.drivers.jr3 import layout
from irb6_hil.drivers.jr3.card import STAND_IN_PROGRAM, EmulatedCard
from irb6_hil.drivers.jr3.clock import StartupClock, SystemClock, VirtualClock
from irb6_hil.drivers.jr3.firmware import IdmRecord, load_firmware, parse_idm, read_idm
from irb6_hil.drivers.jr3.layout import WordMemory
from irb6_hil.drivers.jr3.pci import PCI_DEVICES, identify, map_bar0
from irb6_hil.drivers.jr3.reader import Jr3Reader
from irb6_hil.drivers.registry import Backend, DriverContext

if TYPE_CHECKING:
    from irb6_hil.drivers.simulation import World

FIRMWARE_KEY = "drivers.jr3.firmware_path"
_NO_OFFSET = np.zeros(6)
_log = structlog.get_logger(__name__)


def _firmware_records(jr3: Jr3Config, stand_in: bytes | None = None) -> list[IdmRecord] | None:
    """The program to download, or None when the kernel loaded it (firmware_loader: kernel)."""
    if jr3.firmware_loader == "kernel":
        return None
    if not jr3.firmware_path and stand_in is not None:
        return parse_idm(stand_in, "the emulation's stand-in program")
    return read_idm(jr3.firmware_path, FIRMWARE_KEY)


def _download(
    buffer: bytearray | mmap.mmap,
    channels: int,
    records: list[IdmRecord],
    clock: StartupClock,
    source: str | None,
) -> None:
    bar = memoryview(buffer).cast("I")
    try:
        written = load_firmware(bar, channels, records, clock)
    finally:
        bar.release()
    _log.info(
        "jr3.firmware_loaded",
        path=source or "stand-in program",
        channels=channels,
        words_per_channel=written,
    )


class Jr3ForceSensor(ForceSensor):
    """A JR3 receiver read through :class:`Jr3Reader`; subclasses provide BAR0."""

    backend = "jr3"

    def __init__(self, config: DriversConfig, clock_ns: ClockNs | None = None) -> None:
        super().__init__(config.sensor, clock_ns)
        self._config = config
        self._reader: Jr3Reader | None = None

    def _acquire(self) -> tuple[WordMemory, StartupClock]:
        """The channel's sensor block (firmware loaded) and the clock start-up waits on."""
        raise NotImplementedError

    def _open(self) -> None:
        memory, clock = self._acquire()
        config = self._config
        name = f"{self.backend}:{config.jr3.pci.sensor_channel}"
        self._reader = Jr3Reader(memory, config.jr3, config.sensor, clock, self._clock, name=name)
        self._reader.start()
        self._set_full_scale(self._reader.full_scale)

    @property
    def conversion(self) -> tuple[FloatArray, FloatArray]:
        """``(scale, offset)`` of ``counts_to_wrench``; the DSP applies the offsets itself."""
        scale = self._reader.scale if self._reader is not None else np.zeros(6)
        return scale, _NO_OFFSET

    def _read(self) -> ForceSample:
        assert self._reader is not None
        return self._reader.sample()

    def _tare(self) -> None:
        assert self._reader is not None
        self._reader.command(layout.CMD_RESET_OFFSETS)


class Jr3MockForceSensor(Jr3ForceSensor):
    """The loader and reader against an emulated one-channel card, fed by the simulated world.
    Start-up waits pass on a virtual clock (no wall time); the world's steps advance it too."""

    backend = "jr3-mock"

    def __init__(self, config: DriversConfig, world: World) -> None:
        super().__init__(config, world.clock_ns)
        self._world = world
        self.clock = VirtualClock()
        self._buffer = bytearray(layout.CHANNEL_BYTES)
        self.card = EmulatedCard(
            self._buffer,
            1,
            config.jr3,
            config.sensor,
            config.sim,
            period_s=world.period_s,
            now_s=self.clock.monotonic,
        )
        self.clock.on_sleep = self.card.service
        self.memory = self.card.memories[0]
        self.emulator = self.card.dsps[0]

    def _acquire(self) -> tuple[WordMemory, StartupClock]:
        records = _firmware_records(self._config.jr3, STAND_IN_PROGRAM)
        self._world.add_listener(self._step)
        self.card.update(self._world)  # the sensor carries the plant's load from the start
        if records is not None:
            _download(self._buffer, 1, records, self.clock, self._config.jr3.firmware_path)
        return self.memory, self.clock

    def _step(self, world: World) -> None:
        self.clock.advance(world.period_s)
        self.card.update(world)

    def _close(self) -> None:
        self._world.remove_listener(self._step)


class Jr3PciForceSensor(Jr3ForceSensor):
    """The loader and reader against the card: all of BAR0 mapped from sysfs ``resource0``."""

    def __init__(
        self,
        config: DriversConfig,
        devices: Path = PCI_DEVICES,
        startup_clock: StartupClock | None = None,
    ) -> None:
        super().__init__(config)
        pci = config.jr3.pci
        self._device = devices / pci.pci_address
        self._startup_clock = startup_clock or SystemClock()
        self._fd: int | None = None
        self._map: mmap.mmap | None = None
        self._memory: WordMemory | None = None

    def _acquire(self) -> tuple[WordMemory, StartupClock]:
        jr3 = self._config.jr3
        card = identify(self._device, jr3.pci)
        records = _firmware_records(jr3)  # a missing file fails before the card is touched
        resource = self._device / jr3.pci.resource
        self._fd, self._map = map_bar0(resource, jr3.pci.group, card.channels)
        if records is not None:
            _download(self._map, card.channels, records, self._startup_clock, jr3.firmware_path)
        base = jr3.pci.sensor_channel * layout.CHANNEL_BYTES + layout.SENSOR_BLOCK_BYTES
        self._memory = WordMemory(self._map, 4, base)
        return self._memory, self._startup_clock

    def _close(self) -> None:
        if self._memory is not None:
            self._memory.release()
            self._memory = None
        if self._map is not None:
            self._map.close()
            self._map = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class Jr3Backend(Backend):
    """Registry entry ``jr3``: the card in this PC."""

    name = "jr3"

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        """The loader and reader on the mapped PCI resource."""
        return Jr3PciForceSensor(context.config.drivers)


class Jr3MockBackend(Backend):
    """Registry entry ``jr3-mock``: the same loader and reader against an emulated card."""

    name = "jr3-mock"

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        """The loader and reader on the emulated card."""
        return Jr3MockForceSensor(context.config.drivers, context.world())
