"""Shared fixtures and hypothesis settings for the whole suite."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog
from hypothesis import HealthCheck, settings

REPO = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "config"

# Deterministic property tests: the same examples on every run and every machine.
settings.register_profile(
    "irb6",
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("irb6")


@pytest.fixture(scope="session")
def config_dir() -> Path:
    """The repository's config/ folder."""
    return CONFIG_DIR


@pytest.fixture(autouse=True)
def _structlog_isolated(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Each test starts and ends with structlog's defaults, and keeps loggers uncached.

    Whatever one test configures (a command run in-process, a quiet fixture) must not reach the
    next test of the same xdist worker: a filtering wrapper left at WARNING made
    ``structlog.testing.capture_logs`` miss every info event of later tests, and a
    logger cached on first use ignores capture_logs for good."""
    configure = structlog.configure

    def uncached(**settings_: object) -> None:
        configure(**{**settings_, "cache_logger_on_first_use": False})  # type: ignore[arg-type]

    _baseline()
    monkeypatch.setattr(structlog, "configure", uncached)
    yield
    _baseline()


def _baseline() -> None:
    """structlog's defaults, except that events go to stderr (as the daemon's do), looked up at
    each event so that pytest's capture of the moment gets them, and stdout stays for the CLI's
    answers."""
    structlog.reset_defaults()
    structlog.configure(logger_factory=lambda *_: structlog.PrintLogger(sys.stderr))
