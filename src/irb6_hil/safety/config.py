"""Safety section of the configuration (issue 7 fills this in)."""

from __future__ import annotations

from irb6_hil.config.base import Section


class SafetyConfig(Section):
    """Thresholds of the limit pipeline and the supervisor."""
