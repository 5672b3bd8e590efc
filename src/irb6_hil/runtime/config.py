"""Runtime section of the configuration (issue 4 extends this)."""

from __future__ import annotations

from pydantic import Field

from irb6_hil.config.base import Section


class RuntimeConfig(Section):
    """Loop rate, real-time set-up, control socket."""

    rate_hz: float = Field(default=120.0, gt=0.0, le=10000.0, description="control loop rate")
