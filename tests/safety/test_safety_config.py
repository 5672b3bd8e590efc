"""SafetyConfig: defaults, validation at load, one stop category per reason."""

from __future__ import annotations

import pytest
from safety_helpers import safety_config

from irb6_hil.errors import ConfigError
from irb6_hil.safety import SafetyConfig, StopCategories, reasons


def test_defaults_are_valid_and_use_the_iso_reduced_speed() -> None:
    """The defaults load, the speed limit is 250 mm/s and the stop ramp 0.5 s at most."""
    config = SafetyConfig()
    assert config.cartesian_speed_limit_m_per_s == 0.25
    assert config.stop_ramp_s <= 0.5
    assert config.stale_sensor_cycles == 3
    assert config.contact_lost_speed_m_per_s <= config.cartesian_speed_limit_m_per_s


def test_every_stop_reason_has_a_category_and_nothing_else_does() -> None:
    """The categories section has exactly one key per reason code, each 0, 1 or 2."""
    fields = set(StopCategories.model_fields)
    assert fields == set(reasons.STOP_REASONS)
    categories = StopCategories()
    assert all(getattr(categories, reason) in (0, 1, 2) for reason in reasons.STOP_REASONS)
    assert categories.force_ceiling == 0  # no controlled stop that keeps pushing


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"stop_ramp_s": 0.6}, "stop_ramp_s"),
        ({"stop_ramp_s": 0.0}, "stop_ramp_s"),
        ({"cartesian_speed_limit_m_per_s": -0.1}, "cartesian_speed_limit_m_per_s"),
        ({"contact_lost_speed_m_per_s": 0.3}, "contact_lost_speed_m_per_s must not exceed"),
        ({"force_ceiling_n": [80.0, 0.0, 150.0]}, "every axis must be > 0"),
        ({"force_ceiling_n": [80.0, 150.0]}, "force_ceiling_n"),
        ({"workspace_measured": {"min_m": [0, 0, 1], "max_m": [1, 1, 0]}}, "z: min_m"),
        ({"stale_sensor_cycles": 0}, "stale_sensor_cycles"),
        ({"deadline_miss_trip_count": 2.5}, "deadline_miss_trip_count"),
        ({"categories": {"force_ceiling": 3}}, "categories.force_ceiling"),
        ({"categories": {"melted": 0}}, "categories.melted: unknown key"),
        ({"speed_limit": 0.25}, "speed_limit: unknown key"),
        ({"stop_ramp_s": "0.5"}, "stop_ramp_s"),
    ],
)
def test_invalid_thresholds_are_refused_at_load(overrides: dict[str, object], message: str) -> None:
    """Out-of-range, inconsistent, mistyped or unknown keys are ConfigErrors naming the key."""
    with pytest.raises(ConfigError) as err:
        safety_config(**overrides)
    assert message in str(err.value)


def test_a_yaml_style_override_loads() -> None:
    """Nested sections and lists load from plain data, as from YAML."""
    config = safety_config(
        cartesian_speed_limit_m_per_s=0.1,
        contact_lost_speed_m_per_s=0.01,
        workspace_measured={"min_m": [0, -1, -0.1], "max_m": [1, 1, 1]},
        categories={"contact_lost": 1},
    )
    assert config.workspace_measured.min_m == (0.0, -1.0, -0.1)
    assert config.categories.contact_lost == 1
    assert config.categories.force_ceiling == 0
