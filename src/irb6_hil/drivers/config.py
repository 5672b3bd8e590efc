"""Drivers section of the configuration (issue 6 fills this in)."""

from __future__ import annotations

from irb6_hil.config.base import Section


class DriversConfig(Section):
    """Which force-sensor and actuation backends to open, and their settings."""
