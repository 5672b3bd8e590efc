"""Byte layouts of every frame the CAN backend reads or writes, with precompiled structs.

Each decoder takes the frame's data (any bytes) and either returns values or raises
:class:`~irb6_hil.errors.DecodeError`; nothing else escapes (the fuzz tests hold them to that).
"""

from __future__ import annotations

import struct

from irb6_hil.errors import DecodeError

RPDO1 = struct.Struct("<Hi")  # controlword, target velocity
TPDO1 = struct.Struct("<Hi")  # statusword, velocity actual
TPDO2 = struct.Struct("<i")  # position actual
SENSOR = struct.Struct("<hhhH")  # three axes (int16 counts) + counter
EMCY = struct.Struct("<HB5s")  # error code, error register, manufacturer data

# SocketCAN error classes (linux/can/error.h) as python-can reports them in arbitration_id.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
_ERROR_CLASSES = (
    (CAN_ERR_TX_TIMEOUT, "tx timeout"),
    (CAN_ERR_LOSTARB, "lost arbitration"),
    (CAN_ERR_CRTL, "controller problem"),
    (CAN_ERR_PROT, "protocol violation"),
    (CAN_ERR_TRX, "transceiver"),
    (CAN_ERR_ACK, "no ack"),
    (CAN_ERR_BUSOFF, "bus-off"),
    (CAN_ERR_BUSERROR, "bus error"),
    (CAN_ERR_RESTARTED, "controller restarted"),
)


def _expect(data: bytes | bytearray, length: int, what: str) -> None:
    if len(data) != length:
        raise DecodeError(f"{what}: {len(data)} bytes, expected {length}")


def encode_rpdo1(controlword: int, target_velocity: int) -> bytes:
    """RPDO1: controlword and target velocity (saturated to INT32)."""
    velocity = max(-0x8000_0000, min(0x7FFF_FFFF, target_velocity))
    return RPDO1.pack(controlword & 0xFFFF, velocity)


def decode_rpdo1(data: bytes | bytearray) -> tuple[int, int]:
    """(controlword, target velocity)."""
    _expect(data, RPDO1.size, "RPDO1")
    controlword, velocity = RPDO1.unpack(data)
    return controlword, velocity


def decode_tpdo1(data: bytes | bytearray) -> tuple[int, int]:
    """(statusword, velocity actual)."""
    _expect(data, TPDO1.size, "TPDO1")
    statusword, velocity = TPDO1.unpack(data)
    return statusword, velocity


def decode_tpdo2(data: bytes | bytearray) -> int:
    """Position actual."""
    _expect(data, TPDO2.size, "TPDO2")
    (position,) = TPDO2.unpack(data)
    return int(position)


def encode_sensor(values: tuple[int, int, int], counter: int) -> bytes:
    """A force or moment frame: three int16 counts (saturated) and a uint16 counter."""
    a, b, c = (max(-32768, min(32767, int(value))) for value in values)
    return SENSOR.pack(a, b, c, counter & 0xFFFF)


def decode_sensor(data: bytes | bytearray) -> tuple[int, int, int, int]:
    """(axis 1, axis 2, axis 3, counter) of a force or moment frame."""
    _expect(data, SENSOR.size, "sensor frame")
    a, b, c, counter = SENSOR.unpack(data)
    return a, b, c, counter


def decode_emcy(data: bytes | bytearray) -> tuple[int, int]:
    """(error code, error register); code 0 is an error reset."""
    _expect(data, EMCY.size, "EMCY")
    code, register, _ = EMCY.unpack(data)
    return code, register


def decode_heartbeat(data: bytes | bytearray) -> int:
    """The NMT state of a heartbeat (toggle bit removed)."""
    _expect(data, 1, "heartbeat")
    return data[0] & 0x7F


def decode_error_frame(error_class: int, data: bytes | bytearray) -> tuple[bool, str]:
    """(bus-off?, description) of an error frame; never raises."""
    names = [name for bit, name in _ERROR_CLASSES if error_class & bit]
    detail = bytes(data[:8]).hex()
    description = "error frame: " + (", ".join(names) if names else f"class {error_class:#x}")
    if detail:
        description += f" (data {detail})"
    return bool(error_class & CAN_ERR_BUSOFF), description
