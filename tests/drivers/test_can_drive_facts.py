"""Drive facts the CAN backend reads at start-up: the velocity unit and factor group,
the mode display, the interpolation period. Pure functions with fake SDO and fake clocks first,
then the backend against the strict peer in this process."""

from __future__ import annotations

import math
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from irb6_hil.drivers.can import drive_facts, drive_units, mode
from irb6_hil.drivers.can.drive_units import DriveFactors
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.strict_drive import StrictOptions
from irb6_hil.sim.strict_peer import StrictBusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory

RPM = 0x00B44700
COUNTS = 0x00000300
V = np.array([0.0, 2.0, 0.0, 0.0, 0.0])


def _factors(unit: int | None = COUNTS, **ratios: Any) -> DriveFactors:
    values = {
        "position_resolution": (4000, 1),
        "velocity_resolution": (4000, 1),
        "gear_ratio": (1, 1),
        "feed_constant": (1, 1),
    }
    values.update(ratios)
    return DriveFactors(unit=unit, **values)


# Units (pure).
def test_units_that_agree_give_the_scale() -> None:
    """counts/s with 0x6090 = 4000/1 is 4000/2pi per rad/s; rpm with a 1:1 gear is 60/2pi."""
    assert drive_units.check_units(1, _factors(), "counts_per_s", 4000) == pytest.approx(
        4000 / (2 * math.pi)
    )
    assert drive_units.check_units(1, _factors(RPM), "rpm", 4000) == pytest.approx(
        60 / (2 * math.pi)
    )


@pytest.mark.parametrize(
    ("factors", "unit", "words"),
    [
        (_factors(RPM), "counts_per_s", ["node 3", "rpm", "counts/s", "0x00b44700"]),
        (_factors(COUNTS), "rpm", ["node 3", "counts/s", "rpm"]),
        (_factors(0xFDB44700), "rpm", ["node 3", "1e-3 rpm", "velocity_unit is rpm"]),
        (_factors(RPM, gear_ratio=(10, 1)), "rpm", ["node 3", "gear ratio 0x6091 = 10/1"]),
        (_factors(velocity_resolution=(4096, 1)), "counts_per_s", ["0x6090 = 4096/1"]),
        (_factors(position_resolution=(4096, 1)), "counts_per_s", ["0x608F = 4096/1", "4000"]),
        (_factors(None), "counts_per_s", ["node 3", "no SI unit velocity 0x60A9"]),
        (_factors(0x00010300), "counts_per_s", ["0x00010300", "not supported"]),
        (_factors(RPM, gear_ratio=(0, 1)), "rpm", ["0x6091 = 0/1: not a ratio"]),
    ],
)
def test_units_that_disagree_are_refused_naming_both(
    factors: DriveFactors, unit: str, words: list[str]
) -> None:
    """CiA 402-2 factor group: a drive whose unit or factors differ from the config (or cannot be
    known) refuses start-up with a message naming the node, the drive's value and the config's."""
    with pytest.raises(DriverInitError) as caught:
        drive_units.check_units(3, factors, unit, 4000)
    for word in words:
        assert word in str(caught.value), str(caught.value)


def test_read_factors_takes_absent_objects_as_none() -> None:
    """Objects a drive does not have (SDO abort 0x06020000) are None; another abort is raised."""
    store = {(0x60A9, 0): RPM, (0x6091, 1): 3, (0x6091, 2): 1}

    def upload(index: int, subindex: int) -> bytes:
        if (index, subindex) not in store:
            raise SdoAbortedError(0x06020000)
        return store[index, subindex].to_bytes(4, "little")

    factors = drive_units.read_factors(upload)
    assert factors == DriveFactors(RPM, None, None, (3, 1), None)

    def denied(index: int, subindex: int) -> bytes:
        raise SdoAbortedError(0x08000020)

    with pytest.raises(SdoAbortedError):
        drive_units.read_factors(denied)


def test_describe_unit() -> None:
    """0x60A9 codes as a person reads them (CiA 303-2: prefix, numerator, denominator)."""
    assert drive_units.describe_unit(RPM) == "rpm"
    assert drive_units.describe_unit(COUNTS) == "counts/s"
    assert drive_units.describe_unit(0x00B40300) == "rev/s"
    assert drive_units.describe_unit(0xFDB44700) == "1e-3 rpm"


# Mode display and 0x60C2 (pure, fake clock).
class FakeTime:
    """A clock that only ``sleep`` advances."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_wait_for_mode_polls_until_the_display_follows() -> None:
    """CiA 402-2 0x6061: start-up waits (bounded) for the display to show the mode written."""
    clock = FakeTime()
    waited = mode.wait_for_mode(
        1, lambda: 9 if clock.now >= 0.05 else 0, 9, 0.5, clock=clock, sleep=clock.sleep
    )
    assert 0.05 <= waited < 0.06


def test_wait_for_mode_times_out_naming_node_and_modes() -> None:
    """A display that never follows: DriverInitError naming node, mode shown, mode wanted."""
    clock = FakeTime()
    with pytest.raises(DriverInitError) as caught:
        mode.wait_for_mode(4, lambda: 3, 9, 0.2, clock=clock, sleep=clock.sleep)
    text = str(caught.value)
    assert "node 4" in text and "3 (profile velocity)" in text
    assert "9 (cyclic synchronous velocity)" in text and "mode_display_timeout_s" in text
    assert clock.now == pytest.approx(0.2)


def test_interpolation_period_encoding() -> None:
    """0x60C2: value (1..255) x 10^index s, the closest to the loop period, or at a fixed index."""
    assert mode.interpolation_period(1 / 120) == (83, -4)
    assert mode.interpolation_period(0.004) == (4, -3)
    assert mode.interpolation_period(1 / 120, -3) == (8, -3)
    with pytest.raises(ValueError, match="10\\^-6"):
        mode.interpolation_period(1 / 120, -6)


# The backend against the strict peer.
class Bench:
    """A strict peer with ``options``; ``open`` starts the CAN backend on it."""

    def __init__(self, options: StrictOptions) -> None:
        self.settings = can_settings(in_process_peer=False)
        config = config_with({"force_sensor": "can", "actuator": "can", "can": self.settings})
        world = SimWorld(FakePlant(1 / 120), 1 / 120)
        self.world = world
        self.peer = StrictBusPeer(config, world, options=options).open()

    def open(self, **can_overrides: Any) -> Drivers:
        settings = {**self.settings, **can_overrides}
        config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
        return open_drivers(config, plant_factory=fake_plant_factory)

    def run(self, drivers: Drivers, cycles: int) -> None:
        drivers.actuator.enable()
        for _ in range(cycles):
            drivers.actuator.read()
            drivers.force_sensor.read()
            drivers.actuator.write(V, 0.03)


@pytest.fixture
def bench(request: pytest.FixtureRequest) -> Iterator[Bench]:
    made = Bench(getattr(request, "param", StrictOptions()))
    yield made
    made.peer.close()


@pytest.mark.parametrize(
    "bench", [StrictOptions(velocity_unit="rpm", gear_ratio=(10, 1))], indirect=True
)
def test_geared_rpm_drive_is_refused(bench: Bench) -> None:
    """A drive in rpm behind a 10:1 gear counts shaft rpm: refused when the config says motor
    rpm, naming the gear ratio."""
    with pytest.raises(DriverInitError, match="gear ratio 0x6091 = 10/1"):
        bench.open(velocity_unit="rpm").close()


@pytest.mark.parametrize("bench", [StrictOptions(encoder_counts_per_rev=4096)], indirect=True)
def test_other_encoder_is_refused(bench: Bench) -> None:
    """0x608F = 4096 increments per revolution, the config 4000: refused, naming both."""
    with pytest.raises(DriverInitError, match=r"0x608F = 4096/1 .* says 4000"):
        bench.open().close()


@pytest.mark.parametrize("bench", [StrictOptions(velocity_unit="rpm")], indirect=True)
def test_explicit_velocity_factors_are_taken_as_given(bench: Bench) -> None:
    """``velocity_factors`` (drive units per motor rad/s) replace 0x60A9: an rpm drive with the
    factor 60/2pi runs at the commanded velocity."""
    factor = 60 / (2 * math.pi)
    with bench.open(velocity_factors=[factor] * 5) as drivers:
        bench.run(drivers, 3)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason
        assert bench.peer.report()[1]["target_velocity"] == round(2.0 * factor) == 19
        state = drivers.actuator.read()
        plant = bench.world.plant
        assert isinstance(plant, FakePlant)
        assert plant.commands[-1][1] == pytest.approx(19 / factor)
        actual = round(float(plant.motor_velocity_rad_s[1]) * factor)  # what the drive reported
        assert state.velocity_rad_s[1] == pytest.approx(actual / factor)


@pytest.mark.parametrize("bench", [StrictOptions(mode_display_delay_s=60.0)], indirect=True)
def test_mode_display_that_never_follows_is_refused(bench: Bench) -> None:
    """A drive whose 0x6061 never shows 9: start-up fails after mode_display_timeout_s, naming
    the node, the mode shown and the mode wanted."""
    with pytest.raises(DriverInitError) as caught:
        bench.open(mode_display_timeout_s=0.05).close()
    text = str(caught.value)
    assert "node 1" in text and "0 (no mode)" in text and "9 (cyclic synchronous velocity)" in text


def test_interpolation_period_written_and_read_back(bench: Bench) -> None:
    """0x60C2 carries the loop period (83 x 10^-4 s at 120 Hz) on every drive after start-up."""
    with bench.open() as drivers:
        bench.run(drivers, 2)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason
    for drive in bench.peer.strict_drives:
        assert drive.interpolation_period_s == pytest.approx(0.0083)


def test_interpolation_index_that_cannot_hold_the_period(bench: Bench) -> None:
    """An interpolation_time_index at which no UNSIGNED8 value comes near the loop period fails
    start-up naming the node and the index."""
    with pytest.raises(DriverInitError, match=r"node 1: no 0x60C2 value 1..255 x 10\^-7"):
        bench.open(interpolation_time_index=-7).close()


# 0x60C2 and other PDOs on a fake drive (SDO as a dictionary).
class FakeSdo:
    """SDO uploads and downloads on a dictionary; absent entries abort 0x06020000."""

    def __init__(self, store: dict[tuple[int, int], bytes], sticky: tuple[int, ...] = ()):
        self.store = store
        self.sticky = sticky  # indexes whose writes the drive ignores
        self.refuse: dict[int, int] = {}  # index -> abort code on download

    def upload(self, index: int, subindex: int) -> bytes:
        if (index, subindex) not in self.store:
            raise SdoAbortedError(0x06020000)
        return self.store[index, subindex]

    def download(self, index: int, subindex: int, data: bytes) -> None:
        if index in self.refuse:
            raise SdoAbortedError(self.refuse[index])
        if (index, subindex) not in self.store:
            raise SdoAbortedError(0x06020000)
        if index not in self.sticky:
            self.store[index, subindex] = data


class FakeNode:
    """What drive_facts uses of a canopen RemoteNode: id, sdo, and the EDS's PDO maps."""

    def __init__(self, sdo: FakeSdo) -> None:
        self.id = 7
        self.sdo = sdo
        self.rpdo = SimpleNamespace(map={})
        self.tpdo = SimpleNamespace(map={})


def _u32(value: int) -> bytes:
    return value.to_bytes(4, "little")


def test_other_pdos_are_marked_not_valid() -> None:
    """CiA 301 PDO COB-ID bit 31: every valid PDO of the pre-defined set that the backend does not
    map is marked not valid and read back; its own (RPDO1, TPDO1, TPDO2) and absent ones stay."""
    store = {
        (0x1400, 1): _u32(0x207),
        (0x1401, 1): _u32(0x307),
        (0x1800, 1): _u32(0x187),
        (0x1801, 1): _u32(0x287),
        (0x1802, 1): _u32(0x387),
        (0x1803, 1): _u32(0x8000_0487),
    }
    node = FakeNode(FakeSdo(store))
    assert drive_facts.disable_other_pdos(node) == [0x1401, 0x1802]
    assert store[0x1401, 1] == _u32(0x8000_0307) and store[0x1802, 1] == _u32(0x8000_0387)
    assert store[0x1400, 1] == _u32(0x207) and store[0x1801, 1] == _u32(0x287)


def test_a_pdo_that_stays_valid_is_refused() -> None:
    """A drive that keeps a PDO valid after bit 31 was written fails start-up naming it."""
    node = FakeNode(FakeSdo({(0x1802, 1): _u32(0x387)}, sticky=(0x1802,)))
    with pytest.raises(DriverInitError, match=r"node 7 keeps 0x1802:01 = 0x00000387 valid"):
        drive_facts.disable_other_pdos(node)


def test_interpolation_period_read_back_and_absent() -> None:
    """0x60C2 written index first, then value, and read back; a drive without the object is told
    nothing; another abort is an error."""
    store = {(0x60C2, 1): bytes([1]), (0x60C2, 2): (-3).to_bytes(1, "little", signed=True)}
    drive_facts.write_interpolation_period(FakeNode(FakeSdo(store)), 1 / 120, None)
    assert store[0x60C2, 1] == bytes([83]) and store[0x60C2, 2] == b"\xfc"
    drive_facts.write_interpolation_period(FakeNode(FakeSdo({})), 1 / 120, None)
    sticky = FakeNode(FakeSdo(dict(store), sticky=(0x60C2,)))
    with pytest.raises(DriverInitError, match=r"reads 0x60C2 = 83 x 10\^-4 s after writing 8 x"):
        drive_facts.write_interpolation_period(sticky, 1 / 120, -3)
    refusing = FakeSdo(dict(store))
    refusing.refuse[0x60C2] = 0x06090030
    with pytest.raises(SdoAbortedError):
        drive_facts.write_interpolation_period(FakeNode(refusing), 1 / 120, None)
