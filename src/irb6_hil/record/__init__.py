"""MCAP flight recorder: per-cycle records, fixed-width JSON channels, a writer thread, rotation.

Typical use in the daemon (start-up, then every cycle from the loop thread)::

    recorder = Recorder(config.record, RecordLayout(n_motors=5, n_joints=5, clamp_names=...),
                        rate_hz=config.runtime.rate_hz,
                        resolved_config_json=config.model_dump_json(), config_file=path)
    recorder.open()
    rec = recorder.new_record()
    ...  # every cycle: fill rec in place (rec.ctl_f[:] = ...; rec.cycle_index = ...), then
    recorder.record(rec)
    if recorder.loss_trip_requested: ...  # on_loss: stop -> category 2 stop
    ...
    recorder.close()
"""

# The config package imports record.config through its schema; loading it first keeps
# `import irb6_hil.record` free of a circular import whichever package is imported first.
import irb6_hil.config  # noqa: F401
from irb6_hil.record.config import RecordConfig
from irb6_hil.record.cycle_record import CycleRecord, RecordLayout
from irb6_hil.record.recorder import Recorder, RecorderError, run_directory
from irb6_hil.record.signals import CHANNELS, CYCLE_TOPICS

__all__ = [
    "CHANNELS",
    "CYCLE_TOPICS",
    "CycleRecord",
    "RecordConfig",
    "RecordLayout",
    "Recorder",
    "RecorderError",
    "run_directory",
]
