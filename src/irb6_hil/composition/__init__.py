"""The whole configuration: every package's section composed into :class:`Irb6Config`, the checks
that need several sections (``consistency``, the closed-loop ``stability`` against the plant), and
loading a file into it.

It sits at the top of the layers, beside the commands, because it imports every package's section;
each package below takes only its own section (or a protocol naming the few it reads), so a
section can be validated and tested alone. ``irb6_hil.config`` below keeps what every layer may
use: reading YAML safely, the base section class, validation with key paths in the errors.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from irb6_hil.composition.schema import Irb6Config
from irb6_hil.config.loader import load_model, validate
from irb6_hil.errors import ConfigError, StabilityError

if TYPE_CHECKING:
    from irb6_hil.composition.stability import ConfigStability


class RecordedRun(Protocol):
    """A loaded run log (``analysis.loader.RunLog``): its recorded configuration, if any."""

    def config(self) -> dict[str, Any] | None: ...


def load_config(
    path: Path | str, overrides: Iterable[str] = (), check_stability: bool = True
) -> Irb6Config:
    """Load and validate a configuration file, applying ``key.path=value`` overrides.

    With ``check_stability`` (the default) the eq (21) condition and the discrete closed-loop
    stability over the configured environment-stiffness range, and on the simulated surface when
    the plant is simulated, are checked too (``composition.stability``); a failure raises
    StabilityError (a ConfigError) naming the condition.
    """
    config = load_model(Irb6Config, Path(path), overrides)
    if check_stability:
        from irb6_hil.composition.stability import require_stable

        require_stable(stability_report(config, str(path)), str(path))
    return config


def stability_report(
    config: Irb6Config, source: str, bound_margin: bool = False
) -> ConfigStability:
    """The closed-loop stability analysis of ``config``; a numerical failure (gains or
    stiffnesses so large that the loop matrices overflow) is a StabilityError naming ``source``.
    """
    # Imported here: the analysis brings numba and its kernels (seconds on a loaded machine),
    # which a command that only reads the configuration (status, sim-peer) never needs.
    from irb6_hil.composition.stability import analyse_config

    try:
        with np.errstate(all="ignore"):  # an overflow is reported once, below, not as warnings
            return analyse_config(config, bound_margin=bound_margin)
    except (np.linalg.LinAlgError, ArithmeticError, ValueError) as err:
        raise StabilityError(
            f"{source}: the closed-loop stability analysis failed ({err}): a gain, mass or"
            " stiffness of controller, plant or stability is too large to analyse"
        ) from err


def logged_config(run: RecordedRun, source: str) -> Irb6Config:
    """The resolved configuration a run recorded (what ``replay`` runs with by default)."""
    data = run.config()
    if not data:
        raise ConfigError(f"{source}: the log holds no resolved configuration")
    return validate(Irb6Config, data, f"{source} (recorded config)")


__all__ = [
    "Irb6Config",
    "load_config",
    "logged_config",
    "stability_report",
]
