"""JR3 receiver: the DSP memory layout, the reader, the emulated DSP and the two force sensors."""

from __future__ import annotations

from irb6_hil.drivers.jr3.emulation import Jr3Emulator
from irb6_hil.drivers.jr3.layout import ErrorBits, WordMemory
from irb6_hil.drivers.jr3.reader import Jr3Reader, decode_full_scale, encode_full_scale
from irb6_hil.drivers.jr3.sensor import Jr3ForceSensor, Jr3MockForceSensor, Jr3PciForceSensor

__all__ = [
    "ErrorBits",
    "Jr3Emulator",
    "Jr3ForceSensor",
    "Jr3MockForceSensor",
    "Jr3PciForceSensor",
    "Jr3Reader",
    "WordMemory",
    "decode_full_scale",
    "encode_full_scale",
]
