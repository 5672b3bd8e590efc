"""Shared fixtures and hypothesis settings for the whole suite."""

from __future__ import annotations

from pathlib import Path

import pytest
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
