"""The soak's trip classifier: a contact_lost after a false contact in a force-noise burst.

Seen in a one-hour soak: a noise burst during the approach looked like the surface, the controller
found no surface below it during the settle phase, and contact_lost stopped the slide 3.0 s after
the burst ended, past the classifier's grace time. The trip is the injected fault's own consequence.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from benchmarks import soak

from irb6_hil.analysis.loader import LogEvent, RunLog
from irb6_hil.record.signals import LOG_ERROR, SUPERVISOR
from irb6_hil.sim.faults import FaultSchedule, parse_fault_spec

PERIOD_S = 1 / 120
TRIP_S = 4.6  # a contact_lost during the slide, 3.3 s after the burst below ends


def _run(contact_at_s: float) -> RunLog:
    """A task whose approach ends in contact at ``contact_at_s``, then settle, slide and a trip."""
    t = np.arange(0.0, 5.0, PERIOD_S)
    phase = np.select(
        [t < 0.5, t < contact_at_s, t < contact_at_s + 2.4, t < TRIP_S],
        ["move", "approach", "settle", "slide"],
        "idle",
    )
    trip = LogEvent(TRIP_S, 0, LOG_ERROR, "contact_lost (category 2): no contact after moving "
                    "30.0 mm (limit 30.0 mm)", "safety")  # fmt: skip
    return RunLog(files=[Path("x.mcap")], channels={SUPERVISOR: {"t": t, "phase": phase}},
                  events=[trip])  # fmt: skip


def _verdict(run: RunLog, *specs: str) -> soak.Trip:
    schedule = FaultSchedule([parse_fault_spec(s) for s in specs])
    (trip,) = soak.classify(run, schedule, soak.Tally(), PERIOD_S)
    return trip


def test_contact_detected_inside_a_noise_burst_makes_contact_lost_injected() -> None:
    """The burst ends 3.3 s before the trip (past GRACE_S), but the contact came from it."""
    trip = _verdict(_run(contact_at_s=1.2), "1.1+0.2:force_noise_burst:z=8")
    assert trip.verdict == "injected"
    assert "false contact" in trip.cause and "force_noise_burst" in trip.cause


def test_a_burst_that_missed_the_contact_leaves_contact_lost_unexpected() -> None:
    """The same trip with the burst over before the approach ended, or during the slide only."""
    assert _verdict(_run(contact_at_s=1.2), "0.6+0.2:force_noise_burst:z=8").verdict == "unexpected"
    assert _verdict(_run(contact_at_s=1.2), "3.7+0.2:force_noise_burst:z=8").verdict == "unexpected"
