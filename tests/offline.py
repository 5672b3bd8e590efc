"""Shared set-up for tests that run the daemon's data path offline (DataPathCycle, stepped)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from irb6_hil.composition import load_config
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.runtime.offline import OfflineStepper
from irb6_hil.sim.faults import parse_fault_spec

# The CAN backend on python-can's virtual bus with the bus peer in this process, clocked by SYNC.
CAN_VIRTUAL_BUS: tuple[str, ...] = (
    "drivers.force_sensor=can",
    "drivers.actuator=can",
    "drivers.can.interface=virtual",
    "drivers.can.in_process_peer=true",
    "drivers.can.clock=sync",
    # Offline stepping has no deadline, but the in-process peer answers each SYNC from canopen's
    # listener thread, which a busy machine may not schedule for tens of milliseconds. Waiting up to
    # 0.5 s keeps a loaded host from reading as missing TPDOs; a cycle that really lacks them
    # (an injected fault) costs the test that much.
    "drivers.can.feedback_timeout_s=0.5",
)


def open_offline_cycle(
    config_file: Path, overrides: Sequence[str] = (), faults: Sequence[str] = ()
) -> tuple[DataPathCycle, OfflineStepper]:
    """The data path of ``config_file`` with ``overrides`` (``--set`` strings) and the fault
    ``faults`` specs, opened; the caller closes it (``cycle.close()``)."""
    config = load_config(config_file, list(overrides))
    if faults:
        config = config.model_copy(update={"faults": tuple(parse_fault_spec(f) for f in faults)})
    cycle, stepper = offline_cycle(config)
    cycle.open()
    return cycle, stepper
