"""The bus-load benchmark's frame-length arithmetic against known CAN facts."""

from __future__ import annotations

from benchmarks.bench_drivers import crc15, frame_bits, worst_case_bits
from hypothesis import given
from hypothesis import strategies as st


def test_worst_case_lengths() -> None:
    """The longest standard data frames: 135 bits with 8 bytes, 55 with none (with 3 bits IFS)."""
    assert worst_case_bits(8) == 135
    assert worst_case_bits(0) == 55


def test_crc_of_a_message_with_its_crc_is_zero() -> None:
    """CRC-15 appended to its message leaves a zero remainder."""
    bits = [1, 0, 1, 1, 0, 0, 1, 0, 1, 1, 1, 0, 0, 0, 1]
    crc = crc15(bits)
    assert crc15(bits + [(crc >> (14 - i)) & 1 for i in range(15)]) == 0


@given(st.integers(0, 0x7FF), st.binary(max_size=8))
def test_stuffing_stays_within_the_bound(cob_id: int, data: bytes) -> None:
    """Every frame's exact length lies between the unstuffed and the worst-case length."""
    assert 47 + 8 * len(data) <= frame_bits(cob_id, data) <= worst_case_bits(len(data))
