"""The hardware enable (drivers.hardware_enable): raised only when `start` enables the drives,
dropped first on a stop that removes power (IEC 60204-1 9.2.2: category 0 at once, category 1
after the ramp), on close and after a failed enable; a failed write is a category 0 trip.

The policy is checked on its own with a fake line, then in the daemon's data path
(DataPathCycle on the simulated backends, stepped offline) with the fake line in place of the
GPIO character device."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import structlog

from irb6_hil.composition import load_config
from irb6_hil.drivers.hardware_enable import HardwareEnable, HardwareEnableConfig
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverIOError, Irb6Error
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.sim.faults import parse_fault_spec
from tests.drivers.fakes import FakeEnableLine

ENABLE = ["drivers.hardware_enable.chip=/dev/gpiochip0", "drivers.hardware_enable.line=17"]


# The policy.
def test_raise_and_drop_write_only_on_a_change() -> None:
    """raise_ sets the line active; the first drop sets it inactive, later drops write nothing
    (the loop calls drop every cycle of a stop)."""
    line = FakeEnableLine()
    enable = HardwareEnable(line, "chip line")
    enable.raise_()
    assert [enable.drop() for _ in range(3)] == ["", "", ""]
    assert line.journal == ["line up", "line down"]
    assert not enable.raised


def test_a_failed_drop_is_reported_and_retried() -> None:
    """A drop that fails returns why (the daemon trips on it) and is tried again on the next
    call until it works; close() after a failed drop logs an error and releases the line."""
    line = FakeEnableLine()
    enable = HardwareEnable(line, "/dev/gpiochip0 line 17")
    enable.raise_()
    line.fail_when = {False}
    failures = [enable.drop(), enable.drop()]
    assert enable.raised and line.active
    assert all("/dev/gpiochip0 line 17: dropping failed" in f for f in failures), failures
    line.fail_when = set()
    assert enable.drop() == "" and not line.active and not enable.raised
    line.fail_when = {False}
    with structlog.testing.capture_logs() as logs:
        enable.close()
    assert line.closed
    assert [e["event"] for e in logs if e["log_level"] == "error"] == [
        "hardware_enable.drop_failed"
    ]


def test_a_failed_raise_raises_and_drops() -> None:
    """raise_ that fails raises DriverIOError naming the line, after trying to drop it."""
    line = FakeEnableLine()
    line.fail_when = {True}
    enable = HardwareEnable(line, "/dev/gpiochip0 line 17")
    with pytest.raises(DriverIOError, match="line 17: raising failed"):
        enable.raise_()
    assert line.journal == ["line up failed", "line down"]


def test_close_drops_then_releases_and_may_be_called_twice() -> None:
    """close() sets the line inactive before releasing it, whatever the last write was."""
    line = FakeEnableLine()
    enable = HardwareEnable(line)
    enable.raise_()
    enable.close()
    enable.close()
    assert line.journal == ["line up", "line down", "line closed"]


def test_none_configured_does_nothing() -> None:
    """Without a configured line every call is a no-op."""
    enable = HardwareEnable(None)
    enable.raise_()
    assert enable.drop() == ""
    enable.close()
    assert not enable.configured and not enable.raised


def test_config_names_what_is_wrong(config_dir: Path) -> None:
    """A chip that is no GPIO character device, a negative line, an unknown key: errors naming
    the key path."""
    flat = config_dir / "paper-flat.yaml"
    for sets, message in [
        (["drivers.hardware_enable.chip=/dev/sda", ENABLE[1]], "chip: must be a GPIO"),
        ([ENABLE[0], "drivers.hardware_enable.line=-1"], "hardware_enable.line"),
        ([*ENABLE, "drivers.hardware_enable.pin=3"], "hardware_enable.pin: unknown key"),
    ]:
        with pytest.raises(Irb6Error, match=message):
            load_config(flat, sets)
    assert load_config(flat).drivers.hardware_enable is None
    assert load_config(flat, ENABLE).drivers.hardware_enable == HardwareEnableConfig(
        chip="/dev/gpiochip0", line=17
    )


# In the data path.
class Rig:
    """The paper task's data path on sim-daq with a fake enable line; ``journal`` holds the
    line's writes and the actuator's enable/disable calls in order."""

    def __init__(self, config_dir: Path, tmp_path: Path, faults: tuple[str, ...] = ()) -> None:
        config = load_config(
            config_dir / "paper-flat.yaml", [*ENABLE, f"record.directory={tmp_path}"]
        )
        config = config.model_copy(update={"faults": tuple(parse_fault_spec(f) for f in faults)})
        self.journal: list[str] = []
        self.line = FakeEnableLine(self.journal)
        self.cycle, self.stepper = offline_cycle(config, drivers_factory=self._drivers)
        self.cycle.open()
        self.stepper.step()

    def _drivers(self, config: Any) -> Drivers:
        drivers = open_drivers(config, enable_line_factory=lambda _: self.line)
        actuator = drivers.actuator
        for name in ("enable", "disable"):
            original = getattr(actuator, name)

            def noted(original: Any = original, name: str = name) -> None:
                self.journal.append(f"actuator {name}")
                original()

            setattr(actuator, name, noted)
        return drivers

    def run(self, cycles: int) -> None:
        self.stepper.run_until(lambda: False, cycles)

    def since(self, mark: int) -> list[str]:
        """The journal from ``mark`` on, repeats of the same entry collapsed."""
        out: list[str] = []
        for entry in self.journal[mark:]:
            if not out or out[-1] != entry:
                out.append(entry)
        return out


@pytest.fixture
def rig(config_dir: Path, tmp_path: Path) -> Iterator[Rig]:
    made = Rig(config_dir, tmp_path)
    yield made
    made.cycle.close()


def test_the_line_is_raised_only_by_start(rig: Rig) -> None:
    """Opened and idle, the line stays inactive; `start` raises it before the bus enable;
    `status` shows which."""
    rig.run(30)
    assert not rig.line.active and rig.journal == []
    assert rig.cycle.snapshot()["hardware_enable"] == {"raised": False}
    rig.cycle.command("start", {})
    assert rig.line.active
    assert rig.journal[:2] == ["line up", "actuator enable"]
    rig.run(1)  # the status detail follows a state change on the next cycle
    assert rig.cycle.snapshot()["hardware_enable"] == {"raised": True}


def test_category_0_drops_the_line_then_disables_on_the_bus(
    config_dir: Path, tmp_path: Path
) -> None:
    """A drive fault (driver_fault, category 0) drops the line in the cycle that sees it, before
    the bus disable: two channels."""
    rig = Rig(config_dir, tmp_path, faults=("1.0:drive_fault:1",))
    try:
        rig.cycle.command("start", {})
        mark = len(rig.journal)
        rig.stepper.run_until(lambda: rig.cycle.state == "FAULT", 400)
        last = rig.cycle.supervisor.last_trip
        assert last is not None and last.reason == "driver_fault" and last.category == 0
        assert rig.since(mark)[:2] == ["line down", "actuator disable"]
        assert not rig.line.active
    finally:
        rig.cycle.close()


def test_category_1_keeps_the_line_through_the_ramp(rig: Rig) -> None:
    """The operator stop (category 1) ramps with the line up, then drops it with the bus
    disable at the end of the ramp."""
    rig.cycle.command("start", {})
    rig.run(120)
    mark = len(rig.journal)
    rig.cycle.command("stop", {})
    ramp = 0
    while rig.cycle.state == "STOPPING":
        assert rig.line.active
        rig.run(1)
        ramp += 1
    assert ramp >= 5 and rig.cycle.state == "IDLE"
    assert rig.since(mark) == ["line down", "actuator disable"]


def test_a_failed_drop_trips_category_0(rig: Rig) -> None:
    """The line cannot be dropped when a stop removes power: that is itself a trip (driver_error,
    category 0, latched even though the stop had already ended in IDLE) naming the line, and
    the drop is retried every cycle."""
    rig.cycle.command("start", {})
    rig.run(60)
    rig.line.fail_when = {False}
    rig.cycle.command("stop", {"category": 0})
    attempts = rig.line.attempts
    rig.run(5)
    assert rig.cycle.state == "FAULT"
    last = rig.cycle.supervisor.last_trip
    assert last is not None and (last.reason, last.category) == ("driver_error", 0)
    assert "/dev/gpiochip0 line 17: dropping failed" in last.message
    assert rig.line.attempts - attempts >= 5


def test_a_failed_raise_refuses_start(rig: Rig) -> None:
    """A line that cannot be raised refuses `start`, the drives stay (or are put back) off."""
    rig.line.fail_when = {True}
    with pytest.raises(Irb6Error, match=r"start refused: the drives would not enable.*raising"):
        rig.cycle.command("start", {})
    assert not rig.line.active and "actuator enable" not in rig.journal
    assert not rig.cycle.supervisor.drives_enabled


def test_close_drops_and_releases(rig: Rig) -> None:
    """Closing the data path with the drives enabled drops the line and releases it."""
    rig.cycle.command("start", {})
    rig.run(10)
    rig.cycle.close()
    assert rig.line.closed and not rig.line.active
    assert rig.journal[-2:] == ["line down", "line closed"]
