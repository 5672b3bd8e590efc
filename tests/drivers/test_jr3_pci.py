"""The real JR3 backend against a fake sysfs device: PCI ids checked against the channel, BAR0
mapped whole, the firmware loaded into it, the start-up run, and clear errors when any of it is
wrong. The card behind the fake ``resource0`` is the emulated one, on a mapping of the same file."""

from __future__ import annotations

import mmap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from irb6_hil.drivers.config import SensorConfig
from irb6_hil.drivers.jr3 import EmulatedCard, Jr3PciForceSensor, VirtualClock, layout
from irb6_hil.drivers.jr3.card import RESET_IDLE
from irb6_hil.errors import DriverInitError
from tests.drivers.fakes import config_with
from tests.drivers.jr3_bench import FAKE_IDM, PERIOD, QUIET

ADDRESS = "0000:03:00.0"


def make_device(root: Path, device: str = "0x3111", size: int = layout.CHANNEL_BYTES) -> Path:
    """A sysfs PCI device folder: vendor, device and a resource0 of ``size`` zero bytes."""
    folder = root / ADDRESS
    folder.mkdir(parents=True)
    (folder / "vendor").write_text("0x1762\n")
    (folder / "device").write_text(f"{device}\n")
    (folder / "resource0").write_bytes(bytes(size))
    return folder


def jr3_config(firmware: Path | None, **jr3: Any) -> Any:
    section = {"firmware_path": str(firmware) if firmware else None, **jr3}
    return config_with({"force_sensor": "jr3", "actuator": "sim-daq", "jr3": section}).drivers


@pytest.fixture
def firmware(tmp_path: Path) -> Path:
    """A fake .idm file (no JR3 code)."""
    path = tmp_path / "fake.idm"
    path.write_bytes(FAKE_IDM)
    return path


@pytest.fixture
def card(tmp_path: Path) -> Iterator[tuple[Path, EmulatedCard, VirtualClock]]:
    """An emulated one-channel card serving the fake resource0 through its own mapping."""
    folder = make_device(tmp_path / "devices")
    handle = (folder / "resource0").open("r+b")
    mapped = mmap.mmap(handle.fileno(), 0)
    clock = VirtualClock()
    config = jr3_config(None)
    emulated = EmulatedCard(
        mapped, 1, config.jr3, SensorConfig(), QUIET, period_s=PERIOD, now_s=clock.monotonic
    )
    clock.on_sleep = emulated.service
    yield tmp_path / "devices", emulated, clock
    emulated.release()
    mapped.close()
    handle.close()


def test_pci_backend_loads_the_firmware_and_starts(
    card: tuple[Path, EmulatedCard, VirtualClock], firmware: Path
) -> None:
    """resource0 mapped whole: reset written, the fake program downloaded and verified into the
    file (program_lo at byte 0), the emulated DSP boots from it and the start-up completes."""
    devices, emulated, clock = card
    sensor = Jr3PciForceSensor(jr3_config(firmware), devices=devices, startup_clock=clock)
    with sensor:
        assert emulated.dsps[0].running
        assert list(sensor.full_scale) == [100, 100, 200, 5, 5, 5]
        data = (devices / ADDRESS / "resource0").read_bytes()
        assert int.from_bytes(data[0:4], "little") == 0x0A1B  # program_lo[0]
        offset = layout.PROGRAM_HI_BYTES
        assert int.from_bytes(data[offset : offset + 4], "little") == 0x2C  # program_hi[0]
    sensor.close()


def test_missing_firmware_fails_before_the_card_is_touched(
    card: tuple[Path, EmulatedCard, VirtualClock], tmp_path: Path
) -> None:
    """A missing .idm: one error naming drivers.jr3.firmware_path and the path; the DSP was not
    reset (its reset word still holds the emulation's idle value)."""
    devices, _, clock = card
    missing = tmp_path / "nowhere" / "jr3pci.idm"
    sensor = Jr3PciForceSensor(jr3_config(missing), devices=devices, startup_clock=clock)
    with pytest.raises(DriverInitError) as caught:
        sensor.open()
    assert "drivers.jr3.firmware_path" in str(caught.value) and str(missing) in str(caught.value)
    data = (devices / ADDRESS / "resource0").read_bytes()
    reset = layout.RESET_BYTES
    assert int.from_bytes(data[reset : reset + 4], "little") == RESET_IDLE
    sensor.close()


@pytest.mark.parametrize(
    ("ids", "channel", "text"),
    [
        (("0x1762", "0x3111"), 1, r"sensor_channel = 1, but .* \(device 3111\) has 1 channel"),
        (("0x1762", "0x3112"), 2, r"has 2 channel\(s\): 0..1"),
        (("0x8086", "0x3111"), 0, r"8086:3111, not a JR3"),
        (("0x1762", "0x9999"), 0, r"device id 9999 .* not one the driver knows"),
    ],
)
def test_pci_ids_are_checked_against_the_channel(
    tmp_path: Path, firmware: Path, ids: tuple[str, str], channel: int, text: str
) -> None:
    """Vendor and device id from sysfs, channel count from jr3_pci.c's id table: a channel the
    card lacks fails at once with the numbers, not later at mmap."""
    vendor, device = ids
    folder = make_device(tmp_path, device)
    (folder / "vendor").write_text(vendor)
    config = jr3_config(firmware, pci={"sensor_channel": channel})
    sensor = Jr3PciForceSensor(config, devices=tmp_path, startup_clock=VirtualClock())
    with pytest.raises(DriverInitError, match=text):
        sensor.open()


def test_no_device_at_the_address_names_lspci(tmp_path: Path, firmware: Path) -> None:
    """No such PCI address: the error names the key and how to find the card."""
    sensor = Jr3PciForceSensor(jr3_config(firmware), devices=tmp_path)
    with pytest.raises(DriverInitError, match=r"pci_address = 0000:03:00.0.*lspci -D -d 1762:"):
        sensor.open()
    sensor.close()
    sensor.close()


def test_a_bar_too_small_for_the_card_is_refused(tmp_path: Path, firmware: Path) -> None:
    """A two-channel card (0x3112) needs 0x100000 bytes of BAR0; a smaller resource0 is not it."""
    make_device(tmp_path, "0x3112", layout.CHANNEL_BYTES)
    sensor = Jr3PciForceSensor(jr3_config(firmware), devices=tmp_path)
    with pytest.raises(DriverInitError, match=r"0x80000 bytes; a card with 2 channel\(s\)"):
        sensor.open()
