"""The whole configuration, composed of each package's own section."""

from __future__ import annotations

from pydantic import ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from irb6_hil.composition import consistency
from irb6_hil.config.base import Section
from irb6_hil.control.config import ControllerConfig
from irb6_hil.drivers.config import DriversConfig
from irb6_hil.record.config import RecordConfig
from irb6_hil.robot.config import RobotConfig
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.safety.config import Box, SafetyConfig
from irb6_hil.sim.config import PlantConfig, StabilityConfig
from irb6_hil.sim.faults import FaultConfig
from irb6_hil.task.config import TaskConfig

# The default task is the paper's (a table at z = 0.70 m, config/paper-flat.yaml), so the
# composed default's workspace is the paper cell's too; SafetyConfig's own defaults describe a
# table at z = 0, which the default task never visits.
PAPER_CELL_SAFETY = SafetyConfig(
    workspace_measured=Box(min_m=(0.50, -0.30, 0.66), max_m=(1.00, 0.30, 1.10)),
    workspace_commanded=Box(min_m=(0.50, -0.30, 0.60), max_m=(1.00, 0.30, 1.10)),
)


class Irb6Config(Section):
    """Root of a configuration file. Sections other than ``controller`` have defaults."""

    controller: ControllerConfig
    plant: PlantConfig = PlantConfig()
    stability: StabilityConfig = StabilityConfig()
    task: TaskConfig = TaskConfig()
    robot: RobotConfig = RobotConfig()
    drivers: DriversConfig = DriversConfig()
    safety: SafetyConfig = PAPER_CELL_SAFETY
    runtime: RuntimeConfig = RuntimeConfig()
    record: RecordConfig = RecordConfig()
    # Scheduled faults for the simulated drivers and plant (times since the daemon started);
    # `irb6-hil run --fault SPEC` adds to them. Ignored by real hardware drivers.
    faults: tuple[FaultConfig, ...] = ()

    @model_validator(mode="after")
    def _consistent(self) -> Irb6Config:
        found = consistency.problems(self)
        if found:
            # a ValidationError keeps each problem's own key path (a ValueError would put every
            # one of them at the top level)
            raise ValidationError.from_exception_data(
                type(self).__name__,
                [
                    InitErrorDetails(
                        type=PydanticCustomError("inconsistent", "{why}", {"why": p.message}),
                        loc=p.loc,
                        input=p.value,
                    )
                    for p in found
                ],
            )
        return self
