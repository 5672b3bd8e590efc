"""The ``jr3`` (real PCI card) and ``jr3-mock`` (emulated DSP) force sensors: one reader, two
memories."""

from __future__ import annotations

import mmap
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from irb6_hil.drivers.base import ClockNs, FloatArray, ForceSample, ForceSensor
from irb6_hil.drivers.jr3 import layout
from irb6_hil.drivers.jr3.emulation import Jr3Emulator
from irb6_hil.drivers.jr3.layout import WordMemory
from irb6_hil.drivers.jr3.reader import Jr3Reader
from irb6_hil.drivers.registry import Backend, DriverContext
from irb6_hil.errors import DecodeError, DriverInitError

if TYPE_CHECKING:
    from irb6_hil.config.schema import Irb6Config
    from irb6_hil.drivers.world import SimWorld

PCI_DEVICES = Path("/sys/bus/pci/devices")
JR3_PCI_VENDOR = "1762"
_NO_OFFSET = np.zeros(6)


class Jr3ForceSensor(ForceSensor):
    """A JR3 receiver read through :class:`Jr3Reader`; subclasses provide the memory."""

    backend = "jr3"

    def __init__(self, config: Irb6Config, clock_ns: ClockNs | None = None) -> None:
        super().__init__(config.drivers.sensor, clock_ns)
        self._config = config
        self._reader: Jr3Reader | None = None

    def _acquire(self) -> tuple[WordMemory, Callable[[], None]]:
        """The sensor block and a poll hook for start-up waits."""
        raise NotImplementedError

    def _open(self) -> None:
        memory, poll = self._acquire()
        drivers = self._config.drivers
        self._reader = Jr3Reader(memory, drivers.jr3, drivers.sensor, poll, self._clock)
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
    """The reader against the emulated DSP, fed by the simulated world."""

    backend = "jr3-mock"

    def __init__(self, config: Irb6Config, world: SimWorld) -> None:
        super().__init__(config, world.clock_ns)
        drivers = config.drivers
        stride = drivers.jr3.pci.word_stride_bytes
        self._world = world
        self._buffer = bytearray(layout.BLOCK_WORDS * stride)
        self.memory = WordMemory(self._buffer, stride)
        self.emulator = Jr3Emulator(
            self.memory, drivers.jr3, drivers.sensor, drivers.sim, world.period_s
        )

    def _acquire(self) -> tuple[WordMemory, Callable[[], None]]:
        self._world.add_listener(self.emulator.update)
        return self.memory, self.emulator.service

    def _close(self) -> None:
        self._world.remove_listener(self.emulator.update)


class Jr3PciForceSensor(Jr3ForceSensor):
    """The reader against the card's memory: an mmap of its PCI resource file in sysfs."""

    def __init__(self, config: Irb6Config, devices: Path = PCI_DEVICES) -> None:
        super().__init__(config)
        pci = config.drivers.jr3.pci
        self._path = devices / pci.pci_address / pci.resource
        self._base = pci.sensor_channel * pci.channel_stride_bytes + pci.sensor_block_offset_bytes
        self._stride = pci.word_stride_bytes
        self._fd: int | None = None
        self._map: mmap.mmap | None = None
        self._memory: WordMemory | None = None

    def _acquire(self) -> tuple[WordMemory, Callable[[], None]]:
        if not self._path.exists():
            raise DriverInitError(
                f"jr3: {self._path} does not exist: no JR3 receiver at that PCI address "
                f"(`lspci -D -d {JR3_PCI_VENDOR}:` lists them; set drivers.jr3.pci.pci_address)"
            )
        length = self._base + layout.BLOCK_WORDS * self._stride
        try:
            self._fd = os.open(self._path, os.O_RDWR | os.O_SYNC)
            self._map = mmap.mmap(self._fd, length, mmap.MAP_SHARED)
        except PermissionError as err:
            raise DriverInitError(
                f"jr3: no permission to map {self._path} (install drivers/jr3/90-jr3.rules)"
            ) from err
        except (OSError, ValueError) as err:
            raise DriverInitError(f"jr3: cannot map {length} bytes of {self._path}: {err}") from err
        try:
            self._memory = WordMemory(self._map, self._stride, self._base)
        except DecodeError as err:
            raise DriverInitError(f"jr3: {err}") from err
        return self._memory, _sleep_a_millisecond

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


def _sleep_a_millisecond() -> None:
    """Start-up poll interval on the real card (never per cycle)."""
    time.sleep(0.001)


class Jr3Backend(Backend):
    """Registry entry ``jr3``: the card in this PC."""

    name = "jr3"

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        """The reader on the mapped PCI resource."""
        return Jr3PciForceSensor(context.config)


class Jr3MockBackend(Backend):
    """Registry entry ``jr3-mock``: the reader against the emulated DSP, fed by the simulator."""

    name = "jr3-mock"

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        """The reader on the emulated memory."""
        return Jr3MockForceSensor(context.config, context.world())
