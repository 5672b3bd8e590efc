"""Recorder section of the configuration (issue 5 fills this in)."""

from __future__ import annotations

from irb6_hil.config.base import Section


class RecordConfig(Section):
    """Where and how the MCAP flight recorder writes."""
