"""An emulated JR3 PCI receiver: all of BAR0 in a byte buffer, one emulated DSP per channel.

The buffer has the card's layout (``layout.CHANNEL_BYTES`` per channel: program memory low and
high, the sensor block, the reset word), so the firmware loader and the reader work on it as on
the card. It may be a bytearray (``jr3-mock``) or a mapped file standing in for ``resource0``.

Seen through shared memory the emulation cannot observe a write, only a value, so two things are
modelled by value: it keeps ``RESET_IDLE`` in each reset word and takes any other value as the
host's reset (the card acts on the write itself; the references write 0); and it clears program
memory at a reset so that it sees the next download. A held DSP boots once its program memory
holds a program that has not changed for ``mock_boot_s`` (comedi waits 25 ms after the download
before it reads the copyright).
"""

from __future__ import annotations

import hashlib
import mmap
from collections.abc import Callable
from typing import TYPE_CHECKING

from irb6_hil.drivers.config import Jr3Config, SensorConfig, SimSensorConfig
from irb6_hil.drivers.jr3 import layout
from irb6_hil.drivers.jr3.emulation import Jr3Emulator
from irb6_hil.drivers.jr3.firmware import make_idm
from irb6_hil.drivers.jr3.layout import WordMemory

if TYPE_CHECKING:
    from irb6_hil.drivers.simulation import World

RESET_IDLE = 0xFFFFFFFF
_PROGRAM_REGIONS = (
    (layout.PROGRAM_LO_BYTES, layout.PROGRAM_WORDS * 4),
    (layout.PROGRAM_HI_BYTES, layout.PROGRAM_WORDS * 4),
)


class _Channel:
    """One DSP's program memory, reset word and emulated DSP."""

    def __init__(self, view: memoryview, base: int, dsp: Jr3Emulator) -> None:
        self._view, self._base, self.dsp = view, base, dsp
        self._words = view[base : base + layout.CHANNEL_BYTES].cast("I")
        self._reset_index = layout.RESET_BYTES // 4
        self._words[self._reset_index] = RESET_IDLE
        self._digest = self._program_digest()
        self._changed_at: float | None = None

    def _program_digest(self) -> bytes:
        digest = hashlib.blake2b(digest_size=16)
        for start, length in _PROGRAM_REGIONS:
            digest.update(self._view[self._base + start : self._base + start + length])
        return digest.digest()

    def _clear_program(self) -> None:
        for start, length in _PROGRAM_REGIONS:
            first = start // 4
            self._words[first : first + length // 4] = memoryview(bytes(length)).cast("I")

    def service(self, now: float, boot_after_s: float) -> None:
        if self._words[self._reset_index] != RESET_IDLE:
            self.dsp.halt()
            self._clear_program()
            self._words[self._reset_index] = RESET_IDLE
            self._digest, self._changed_at = self._program_digest(), None
            return
        if self.dsp.running:
            self.dsp.service()
            return
        digest = self._program_digest()
        if digest != self._digest:
            self._digest, self._changed_at = digest, now
        elif self._changed_at is not None and now - self._changed_at >= boot_after_s:
            self.dsp.boot()

    def release(self) -> None:
        self._words.release()


class EmulatedCard:
    """BAR0 of a JR3 receiver with ``channels`` emulated DSPs, all held until firmware arrives."""

    def __init__(
        self,
        buffer: bytearray | mmap.mmap,
        channels: int,
        jr3: Jr3Config,
        sensor: SensorConfig,
        sim: SimSensorConfig,
        *,
        period_s: float,
        now_s: Callable[[], float],
    ) -> None:
        if len(buffer) < channels * layout.CHANNEL_BYTES:
            raise ValueError(f"{len(buffer)} bytes cannot hold {channels} JR3 channel(s)")
        self._view = memoryview(buffer)
        self._now, self._boot_s = now_s, jr3.mock_boot_s
        self.memories: list[WordMemory] = []
        self._channels: list[_Channel] = []
        for channel in range(channels):
            base = channel * layout.CHANNEL_BYTES
            memory = WordMemory(buffer, 4, base + layout.SENSOR_BLOCK_BYTES)
            dsp = Jr3Emulator(memory, jr3, sensor, sim, period_s, now_s=now_s)
            self.memories.append(memory)
            self._channels.append(_Channel(self._view, base, dsp))

    @property
    def dsps(self) -> list[Jr3Emulator]:
        """The emulated DSP of each channel."""
        return [channel.dsp for channel in self._channels]

    def service(self) -> None:
        """Every DSP's turn: resets, boots, phases, commands."""
        now = self._now()
        for channel in self._channels:
            channel.service(now, self._boot_s)

    def update(self, world: World) -> None:
        """One plant period for every running DSP (a world listener)."""
        for channel in self._channels:
            channel.dsp.update(world)
        self.service()

    def release(self) -> None:
        """Drop every view so that a mapped buffer can be closed."""
        for channel in self._channels:
            channel.release()
        for memory in self.memories:
            memory.release()
        self._view.release()


# What jr3-mock loads when no firmware file is configured: a few program words in the .idm
# format, no JR3 code (the emulated DSP runs once any program is there).
STAND_IN_PROGRAM = make_idm(
    [(0x0000, [0x0A1B, 0x002C, 0x0D3E, 0x004F]), (0x0100, [0x1234, 0x0056])]
)
