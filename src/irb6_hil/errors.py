"""The project's exception tree.

Everything the project raises on purpose derives from :class:`Irb6Error`, so a caller at a boundary
(the CLI, the loop, the control socket) can catch the project's errors without catching bugs.
OS and bus errors are wrapped with ``raise ... from err`` where they cross into project code.
"""

from __future__ import annotations


class Irb6Error(Exception):
    """Base of every error the project raises deliberately."""


class ConfigError(Irb6Error):
    """A configuration file or override is invalid; the message names the key path and the file."""


class StabilityError(ConfigError):
    """A configuration is well-formed but fails a stability condition (eq 21 or the closed loop)."""


class ControlInputError(Irb6Error):
    """A controller received an input it must not act on (for example a non-finite force)."""


class DriverError(Irb6Error):
    """A driver failed; subclasses say at which stage."""


class DriverInitError(DriverError):
    """A driver could not be opened or configured."""


class DriverIOError(DriverError):
    """A read or a write on an open driver failed."""


class DriverTimeoutError(DriverError):
    """A driver did not answer in time."""


class DecodeError(DriverError):
    """Bytes from a bus or a memory map could not be decoded into a sample."""


class SafetyTrip(Irb6Error):  # noqa: N818 - a trip is an event, not an "error" in the usual sense
    """A safety limit tripped. Carries the reason code, the stop category and a human message."""

    def __init__(self, reason: str, category: int, message: str) -> None:
        super().__init__(f"{reason} (category {category}): {message}")
        self.reason = reason
        self.category = category
        self.message = message


class ControlSocketError(Irb6Error):
    """The daemon's control socket could not be reached or answered with an error."""
