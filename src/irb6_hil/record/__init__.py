"""MCAP flight recorder: per-cycle records, fixed-width JSON channels, a writer half, rotation.

This package's namespace holds the light parts (the record, its layout, the channels, the
config), which the configuration imports; the recorder itself, with the MCAP writer and the
shared-memory ring, is ``irb6_hil.record.recorder``.

Use in the daemon (construction and ``open`` at start-up; the rest from the loop thread)::

    layout = RecordLayout(n_motors=5, n_joints=5, clamp_names=pipeline_clamp_names)
    recorder = Recorder(config.record, layout, rate_hz=config.runtime.rate_hz,
                        resolved_config_json=config.model_dump_json(), config_file=config_path)
    recorder.open()                      # run directory, first file, writer thread
    rec = recorder.new_record()          # the loop owns this one record
    ...
    # every cycle, after drivers.write(): fill rec IN PLACE, then hand it over
    rec.sensor_counts[:] = sample.counts; rec.ctl_kp[:] = ctl.kp; ...
    rec.cycle_index = slot.index; rec.log_time_ns = slot.deadline_ns; ...
    recorder.record(rec)                 # a few microseconds, never blocks, never raises
    if recorder.loss_trip_requested:     # only with record.on_loss: stop
        supervisor.trip(...)             # category 2 stop
    recorder.log_trip(reason, category, message)   # on a trip
    recorder.log_state(old, new)                    # on a supervisor state change
    ...
    recorder.close()                     # at shutdown: drains the queue, finishes the file

``record.config.enabled`` is for the daemon to decide whether to build a Recorder at all.
"""

from irb6_hil.record.codec import quantize
from irb6_hil.record.config import RecordConfig
from irb6_hil.record.cycle_record import CycleRecord, RecordLayout
from irb6_hil.record.signals import CHANNELS, CYCLE_TOPICS

__all__ = [
    "CHANNELS",
    "CYCLE_TOPICS",
    "CycleRecord",
    "RecordConfig",
    "RecordLayout",
    "quantize",
]
