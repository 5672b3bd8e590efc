"""The whole configuration, composed of each package's own section."""

from __future__ import annotations

from irb6_hil.config.base import Section
from irb6_hil.control.config import ControllerConfig
from irb6_hil.drivers.config import DriversConfig
from irb6_hil.record.config import RecordConfig
from irb6_hil.robot.config import RobotConfig
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.safety.config import SafetyConfig
from irb6_hil.sim.config import PlantConfig, StabilityConfig
from irb6_hil.sim.faults import FaultConfig
from irb6_hil.task.config import TaskConfig


class Irb6Config(Section):
    """Root of a configuration file. Sections other than ``controller`` have defaults."""

    controller: ControllerConfig
    plant: PlantConfig = PlantConfig()
    stability: StabilityConfig = StabilityConfig()
    task: TaskConfig = TaskConfig()
    robot: RobotConfig = RobotConfig()
    drivers: DriversConfig = DriversConfig()
    safety: SafetyConfig = SafetyConfig()
    runtime: RuntimeConfig = RuntimeConfig()
    record: RecordConfig = RecordConfig()
    # Scheduled faults for the simulated drivers and plant (times since the daemon started);
    # `irb6-hil run --fault SPEC` adds to them. Ignored by real hardware drivers.
    faults: tuple[FaultConfig, ...] = ()
