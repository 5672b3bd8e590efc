"""Recorder section of the configuration."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from irb6_hil.config.base import Section


class LiveConfig(Section):
    """``record.live``: the Foxglove WebSocket live view."""

    enabled: bool = Field(default=False, description="serve the live view")
    port: int = Field(
        default=8765, ge=0, le=65535, description="TCP port on 127.0.0.1 (0: any free port)"
    )
    rate_hz: float = Field(
        default=30.0, gt=0.0, le=120.0, description="messages per second per channel at most"
    )
    startup_timeout_s: float = Field(
        default=20.0, gt=0.0, le=300.0, description="how long the server may take to listen"
    )


class RecordConfig(Section):
    """Where and how the MCAP flight recorder writes.

    Files go to ``directory/<run>/<file_prefix>-0001.mcap``, ``-0002`` ... where ``<run>`` is the
    start time (UTC, ``YYYYmmdd-HHMMSS``, with ``-2``, ``-3`` ... for further runs started in the
    same second: each run creates its own directory) unless ``per_run_directory`` is false.
    """

    enabled: bool = Field(default=True, description="false: no MCAP log at all (warned at start)")
    directory: str = Field(default="logs", min_length=1, description="base directory of the logs")
    per_run_directory: bool = True
    file_prefix: str = Field(default="run", min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    queue_cycles: int = Field(
        default=7200,
        ge=1,
        le=1_000_000,
        description="cycles the log writer may fall behind (a slow disk, a control-plane process "
        "being replaced): at least 10 s of the loop rate; the default is 60 s at 120 Hz, 1 kB a "
        "cycle",
    )
    flush_interval_s: float = Field(
        default=0.5,
        gt=0.0,
        le=0.5,
        description="close the current chunk and flush this often: a killed daemon loses at "
        "most this much log time (and the cycles still queued)",
    )
    fsync: bool = Field(default=True, description="fsync the file after every flush")
    max_file_mb: float = Field(default=512.0, gt=0.0, le=1e6, description="rotate past this size")
    max_file_s: float = Field(
        default=3600.0, gt=0.0, le=7 * 86400.0, description="rotate past this log duration"
    )
    on_loss: Literal["continue", "stop"] = Field(
        default="continue",
        description="when cycles are lost (full queue, disk error): keep controlling, or request "
        "a category 2 stop through Recorder.loss_trip_requested",
    )
    live: LiveConfig = LiveConfig()
    retry_interval_s: float = Field(
        default=1.0, gt=0.0, le=60.0, description="after a write error, try a new file this often"
    )
