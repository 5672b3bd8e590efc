"""JR3 start-up in the order the card needs (comedi jr3_pci.c's poll states, the jr3_pci.h
notes on watchdogs, calibration CRC and offsets), against the emulated card on a virtual clock.

Without firmware start-up fails naming the firmware; with a fake firmware it waits through the
calibration phase, tares after it, and reads forces."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from structlog.testing import capture_logs

from irb6_hil.drivers.config import SensorConfig
from irb6_hil.drivers.jr3 import ErrorBits, Jr3MockForceSensor, layout
from irb6_hil.drivers.registry import open_drivers
from irb6_hil.errors import DriverInitError, DriverIOError, DriverTimeoutError
from tests.drivers.fakes import config_with, fake_plant_factory
from tests.drivers.jr3_bench import FAKE_IDM, Bench

STEPS = ["DSP running", "sensor link", "sensor identified", "calibration valid", "offsets settle"]


def _mock(tmp_path: Path, **jr3: Any) -> dict[str, Any]:
    return {"force_sensor": "jr3-mock", "actuator": "sim-daq", "jr3": jr3}


def test_mock_without_the_firmware_file_fails_naming_it(tmp_path: Path) -> None:
    """jr3-mock pointed at a firmware file that is not there: start-up fails with one error that
    names drivers.jr3.firmware_path and the path, and the emulated DSP never ran."""
    missing = tmp_path / "jr3pci.idm"
    config = config_with(_mock(tmp_path, firmware_path=str(missing)))
    with pytest.raises(DriverInitError) as caught:
        open_drivers(config, plant_factory=fake_plant_factory)
    text = str(caught.value)
    assert "firmware" in text and "drivers.jr3.firmware_path" in text and str(missing) in text


def test_card_whose_dsp_was_never_loaded_names_the_firmware() -> None:
    """firmware_loader: kernel but nothing loaded the DSP: start-up gives up at the first step,
    saying the DSP runs no program and which key loads its firmware (not 'no sensor')."""
    bench = Bench(firmware_loader="kernel", startup_timeout_s=2.0, offset_settle_s=1.0)
    with pytest.raises(DriverTimeoutError) as caught:
        bench.reader.start()
    text = str(caught.value)
    assert "'DSP running'" in text and "runs no program" in text
    assert "drivers.jr3.firmware_path" in text
    assert not bench.dsp.running


def test_fake_firmware_waits_through_calibration_then_tares_and_reads_forces(
    tmp_path: Path,
) -> None:
    """With a fake .idm file, through the registry as the daemon opens drivers: the steps come in
    the card's order with progress lines, the tare (0x0800) comes after the DSP has set its own
    offsets and after offset_settle_s, and an applied load then reads in newtons."""
    firmware = tmp_path / "fake.idm"
    firmware.write_bytes(FAKE_IDM)
    config = config_with(_mock(tmp_path, firmware_path=str(firmware), filter=0))
    with capture_logs() as logs:
        drivers = open_drivers(config, plant_factory=fake_plant_factory)
    try:
        sensor = drivers.force_sensor
        assert isinstance(sensor, Jr3MockForceSensor)
        done = [e["step"] for e in logs if e["event"] == "jr3.startup.step"]
        assert done == STEPS
        loaded = [e for e in logs if e["event"] == "jr3.firmware_loaded"]
        assert loaded[0]["path"] == str(firmware) and loaded[0]["words_per_channel"] == 10
        waiting = {e["step"] for e in logs if e["event"] == "jr3.startup.waiting"}
        assert "offsets settle" in waiting
        jr3, dsp = config.drivers.jr3, sensor.emulator
        calibrated_at = jr3.mock_boot_s + jr3.mock_link_s + jr3.mock_calibration_s
        tare_times = [t for t, code in dsp.command_log if code == layout.CMD_RESET_OFFSETS]
        assert len(tare_times) == 1 and dsp.offsets_set_at is not None
        assert tare_times[0] > dsp.offsets_set_at
        assert tare_times[0] >= calibrated_at + jr3.offset_settle_s
        assert drivers.world is not None
        plant = drivers.world.plant
        plant.extra_wrench[:] = [0.0, 0.0, 30.0, 0.0, 0.0, 0.0]  # type: ignore[attr-defined]
        for _ in range(3):  # sim-daq steps the plant from its second read on
            drivers.actuator.read()
        sample = sensor.read()
        assert sample.ok and sample.fresh
        np.testing.assert_allclose(sample.wrench, [0, 0, 30, 0, 0, 0], atol=0.2)
    finally:
        drivers.close()


def test_without_the_settle_wait_the_tare_comes_before_the_dsp_offsets() -> None:
    """The order is the wait's doing: with offset_settle_s = 0 the tare lands before the DSP sets
    its offsets (which then overwrite it); with the default it lands after."""
    early = Bench(offset_settle_s=0.0)
    early.start()
    tare = next(t for t, code in early.dsp.command_log if code == layout.CMD_RESET_OFFSETS)
    early.clock.sleep(early.jr3.mock_offsets_s + 1.0)
    assert early.dsp.offsets_set_at is not None and tare < early.dsp.offsets_set_at
    waited = Bench()
    waited.start()
    tare = next(t for t, code in waited.dsp.command_log if code == layout.CMD_RESET_OFFSETS)
    assert waited.dsp.offsets_set_at is not None and tare > waited.dsp.offsets_set_at


def test_the_host_never_writes_the_errors_word() -> None:
    """Watchdog bits are the sensor link's: the DSP sets and clears them (jr3_pci.h); start-up
    waits for them to clear and writes nothing there (no reference does)."""
    bench = Bench()
    written: list[int] = []
    original = bench.host_memory.write

    def record(offset: int, value: int) -> None:
        written.append(offset)
        original(offset, value)

    bench.host_memory.write = record  # type: ignore[method-assign]
    bench.start()
    assert layout.ERRORS not in written
    assert not bench.memory.read(layout.ERRORS) & layout.WATCHDOG_MASK
    assert layout.COMMAND_WORD0 in written  # the recording works


def test_transform_0_is_written_as_the_identity_before_it_is_used() -> None:
    """Transform 0 holds whatever was in the DSP's RAM; start-up writes it as comedi does (every
    link zero: link type 0 ends the transform) before command 0x0500, and before 0x0a00. Using
    it unwritten is refused by the emulated DSP."""
    bench = Bench()
    bench.start()
    words = bench.memory.read_signed_block(layout.TRANSFORMS, layout.TRANSFORM_WORDS)
    assert words == [0] * layout.TRANSFORM_WORDS
    codes = [code for _, code in bench.dsp.command_log]
    assert codes.index(layout.CMD_USE_TRANSFORM) < codes.index(layout.CMD_SET_FULL_SCALES)
    careless = Bench()
    careless.load()
    careless.clock.sleep(5.0)
    with pytest.raises(DriverIOError, match="0x0500"):
        careless.reader.command(layout.CMD_USE_TRANSFORM)


def test_full_scale_is_what_was_written_with_a_warning_outside_the_recommendation() -> None:
    """The header lets the user set any full scale (min/max are recommendations): the DSP uses
    what was written, and start-up warns when it is outside the recommended range."""
    requested = SensorConfig(full_scale=(1000.0, 100.0, 60.0, 5.0, 5.0, 5.0))
    bench = Bench(SensorConfig(), requested)  # recommended 50..200 N, 50..200 N, 100..400 N
    with capture_logs() as logs:
        bench.start()
    np.testing.assert_allclose(bench.reader.full_scale, [1000, 100, 60, 5, 5, 5])
    warning = [e for e in logs if e["event"] == "jr3.full_scale_outside_recommended"]
    assert warning and warning[0]["axes"] == ["fx", "fz"]


@pytest.mark.parametrize(
    ("setting", "step", "text"),
    [
        ({"mock_link_s": 1e6}, "sensor link", "watchdog bits stay set"),
        ({"mock_calibration_s": 1e6}, "calibration valid", "calibration CRC stays bad"),
    ],
)
def test_a_step_that_never_completes_names_itself(
    setting: dict[str, float], step: str, text: str
) -> None:
    """Bounded waits: the start-up deadline (startup_timeout_s) names the step and the cause."""
    bench = Bench(startup_timeout_s=12.0, **setting)  # type: ignore[arg-type]
    with pytest.raises(DriverTimeoutError, match=f"'{step}'.*{text}"):
        bench.start()
    assert bench.clock.now_s == pytest.approx(12.0, abs=0.1)


def test_a_read_torn_every_time_is_not_fresh() -> None:
    """If the counter moves during every attempt, the sample is not called fresh (and stale
    after stale_after_reads) instead of passing a torn six-axis set as new."""
    bench = Bench(tare_at_start=False, filter=0)
    bench.start()
    bench.step()
    memory = bench.host_memory
    original = memory.read_signed_block

    def read_block(offset: int, count: int) -> list[int]:
        bench.step()  # the DSP writes new data and advances the counter mid-read, every time
        return original(offset, count)

    memory.read_signed_block = read_block  # type: ignore[method-assign]
    assert not bench.reader.sample().fresh
    memory.read_signed_block = original  # type: ignore[method-assign]
    bench.step()
    assert bench.reader.sample().fresh


def test_a_sensor_lost_while_the_offsets_settle_stops_the_start_up() -> None:
    """A watchdog bit that comes back during the settle wait (cable pulled) fails start-up with
    the errors word instead of taring a sensor that is not there."""
    bench = Bench(offset_settle_s=3.0, startup_timeout_s=20.0)
    pull_at = bench.jr3.mock_boot_s + bench.jr3.mock_link_s + bench.jr3.mock_calibration_s + 1.0

    def service_and_pull_the_cable() -> None:
        if bench.clock.now_s >= pull_at:
            bench.dsp.set_error_bits(int(ErrorBits.WATCHDOG))
        bench.card.service()

    bench.clock.on_sleep = service_and_pull_the_cable
    bench.load()
    with pytest.raises(DriverInitError, match=r"lost while the offsets settled \(errors 0x8000"):
        bench.reader.start()
    assert layout.CMD_RESET_OFFSETS not in [code for _, code in bench.dsp.command_log]
